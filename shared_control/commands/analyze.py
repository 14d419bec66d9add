"""Analyse a scenario's linearised teleoperation loop: stability, margins, passivity, transparency.

Reads the scenario's [master], [hand], [coupling], [channel], [slave] and [environment] sections
(see shared_control.scenario), builds the 1-DoF coupled loop with python-control and prints
its poles, the stability margins with the exact delay, the critical delay (continuous and
sampled), Colgate's passivity bound, Llewellyn's eta and Z_t against Z_e, and a verdict (stable,
marginal, unstable) naming the limiting parameter. A Bode plot goes to --out. With --simulate the
same loop is also run tick by tick (shared_control.analysis.simulate) and its behaviour reported.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

COMMAND = "analyze"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario TOML file")
    parser.add_argument("--out", default="logs/analyze", help="folder for the Bode plot (default: %(default)s)")
    parser.add_argument("--no-plot", action="store_true", help="skip the PNG")
    parser.add_argument("--simulate", action="store_true",
                        help="also simulate the scenario's 1-DoF loop tick by tick and report what it does")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, complex):
        return f"{v.real:.4g}{v.imag:+.4g}j"
    return str(v)


def main(args: argparse.Namespace) -> int:
    from shared_control.analysis.report import analyze, plot
    from shared_control.scenario import load_teleop_scenario

    sc = load_teleop_scenario(args.scenario)
    rep = analyze(sc)
    if args.simulate:
        from shared_control.analysis.simulate import simulate_scenario

        for k, v in simulate_scenario(sc).items():
            rep[f"sim_{k}"] = v
    if not args.no_plot:
        rep["plot"] = str(plot(sc, Path(args.out) / f"{Path(args.scenario).stem}-bode.png"))
    if args.json:
        def enc(o: object) -> object:
            if isinstance(o, complex):
                return [o.real, o.imag]
            raise TypeError(type(o).__name__)
        print(json.dumps(rep, default=enc, indent=1))
    else:
        print(f"analysis of {args.scenario}")
        width = max(len(k) for k in rep)
        for k, v in rep.items():
            if k in ("verdict", "limiting_parameter"):
                continue
            print(f"  {k:<{width}}  {_fmt(v)}")
        print(f"verdict: {rep['verdict']}; limiting parameter: {rep['limiting_parameter']}")
    return 0
