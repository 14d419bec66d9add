"""Sweep an estimator that is wrong: how each guidance policy degrades, and whether tuned inflation recovers.

The thesis measured the real system's spread at 2 to 3.7 times the sigma its model predicted (Table
4.1). ``[perception.mismatch] spread_ratio = r`` scales the world's true calibration errors and each
frame's noise by ``r`` while the estimator keeps predicting the unscaled covariance
(``shared_control/vision/perception.py``): the observed spread over the predicted sigma is ``r``. For
each ratio in ``--ratios`` (default 1, 2 and 3.5) this command runs, exactly as ``compare`` does (the
same checks, stores and resume):

1. **tuning** on the training seeds (``--train-seeds``, default 101-106): precision's covariance
   inflation ``precision~F`` for F in ``--tune-grid`` (default 0.5, 1, 2, 3.5), chosen by the tuning
   criterion (highest success, then lower 20 ms smoothed hidden force, then shorter task time;
   ``shared_control/study/tuning.py``) at that ratio, as a lab that knows its mismatch would tune it;
2. **evaluation** on the held-out seeds (``--seed``, ``--trials``; default 1-12): ``--gains`` (default
   none, fixed@0.1, fixed@0.3, fixed, precision, p_within, poe) and the tuned ``precision~F``, paired
   by seed, for the operators of ``--operators`` (default ``careful_expert``).

Each ratio's stores are ``DIR/spread_R/results.sqlite`` and ``DIR/spread_R/tuning/``. The report,
per ratio and policy: trials, successes (Wilson 95 % interval), the paired success difference
against none with its exact McNemar p, the mean hidden force in contact (``hidden_mean_N``, taskboard
sensor) with the paired difference against none and its permutation p, the task time of the
successes, the mean NEES (6 for a consistent estimator) and the measured spread ratio
``sqrt(NEES / 6)``, and the mean position error of the estimate. Written to ``DIR/mismatch.md``,
``DIR/mismatch.json`` and ``DIR/plots/mismatch.png`` (success and hidden force against the ratio,
one line per policy, the tuned inflation as its own line).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

COMMAND = "reproduce mismatch"
KEY = "perception.mismatch.spread_ratio"
GAINS = "none,fixed@0.1,fixed@0.3,fixed,precision,p_within,poe"
TUNED = "precision~tuned"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="lab_6dof", help="scenario (default: %(default)s)")
    parser.add_argument("--ratios", default="1,2,3.5", help="spread ratios (default: %(default)s)")
    parser.add_argument("--gains", default=GAINS, help="policies evaluated besides the tuned one (default: %(default)s)")
    parser.add_argument("--operators", default="careful_expert", help="operator profiles (default: %(default)s)")
    parser.add_argument("--trials", type=int, default=12, help="evaluation seeds per cell (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=1, help="first evaluation seed (default: %(default)s)")
    parser.add_argument("--train-seeds", default="101-106", help="tuning seeds (default: %(default)s)")
    parser.add_argument("--tune", default="precision:inflation", help="what is tuned per ratio (default: %(default)s)")
    parser.add_argument("--tune-grid", default="0.5,1,2,3.5", help="its candidates (default: %(default)s)")
    parser.add_argument("--jobs", type=int, default=None, help="worker processes (default: all cores)")
    parser.add_argument("--out", default="logs/reproduce/mismatch", help="folder (default: %(default)s)")
    parser.add_argument("--quiet", action="store_true", help="no progress line")


def parse_ratios(text: str) -> tuple[float, ...]:
    """``"1,2,3.5"`` -> (1.0, 2.0, 3.5); each a finite number > 0, distinct."""
    from shared_control.errors import InputError

    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if not vals or not all(math.isfinite(v) and v > 0 for v in vals) or len(set(vals)) != len(vals):
        raise InputError(f"--ratios {text!r}: expected distinct numbers > 0 separated by commas (e.g. 1,2,3.5)")
    return vals


def compare_args(args: argparse.Namespace, ratio: float) -> argparse.Namespace:
    """``compare``'s parsed arguments for one ratio (module docstring)."""
    from shared_control.commands import compare

    p = argparse.ArgumentParser()
    compare.add_arguments(p)
    argv = [args.scenario, "--gains", args.gains, "--operators", args.operators, "--trials", str(args.trials),
            "--seed", str(args.seed), "--sweep", f"{KEY}={ratio:g}", "--tune", args.tune, "--tune-grid",
            args.tune_grid, "--train-seeds", args.train_seeds, "--record", "none",
            "--out", str(Path(args.out) / f"spread_{ratio:g}")]
    if args.jobs is not None:
        argv += ["--jobs", str(args.jobs)]
    if args.quiet:
        argv.append("--quiet")
    return p.parse_args(argv)


def _mean(xs: list[float]) -> float | None:
    return sum(xs) / len(xs) if xs else None


def summarise(ratio: float, records: list[dict[str, Any]], tuned: str,
              order: tuple[str, ...] = ()) -> list[dict[str, Any]]:
    """One row per policy at one ratio (module docstring); ``tuned`` is the tuned spec; rows in ``order``
    (the ``--gains`` order), then the tuned spec, then any other policy in the records."""
    from shared_control.study.inference import wilson_interval
    from shared_control.study.stats import POOLED, analyze, gain_key

    recs = [r for r in records if r["status"] != "error"]
    found = {r["gains"] for r in recs}
    first = [g for g in (*order, tuned) if g in found]
    modes = list(dict.fromkeys(first + sorted(found - set(first), key=gain_key)))
    have = {k for r in recs for k, v in r["metrics"].items() if isinstance(v, (int, float))}
    ops = {r["operator"] for r in recs}
    st = analyze(recs, baseline="none", metrics=[m for m in ("task_time_s", "hidden_mean_N") if m in have],
                 n_boot=200) if "none" in modes and len(modes) > 1 else None
    op = POOLED if len(ops) > 1 else next(iter(ops))
    rows = []
    for g in modes:
        rs = [r for r in recs if r["gains"] == g]
        ok = [r for r in rs if r["status"] == "success"]

        def vals(key: str, src: list[dict[str, Any]]) -> list[float]:
            return [float(r["metrics"][key]) for r in src if isinstance(r["metrics"].get(key), (int, float))]

        nees = _mean(vals("nees_mean", rs))
        lo, hi = wilson_interval(len(ok), len(rs))
        row: dict[str, Any] = {"ratio": ratio, "gains": g, "tuned": g == tuned, "n": len(rs), "successes": len(ok),
                               "success_ci": [lo, hi], "hidden_mean_N": _mean(vals("hidden_mean_N", rs)),
                               "task_time_s": _mean(vals("task_time_s", ok)), "nees_mean": nees,
                               "spread_measured": math.sqrt(nees / 6.0) if nees is not None and nees > 0 else None,
                               "est_err_mm": (lambda v: None if v is None else 1e3 * v)(
                                   _mean(vals("est_err_translation_mean_m", rs)))}
        cs = [] if st is None else [c for c in st.comparisons if c.gains == g and c.operator == op]
        if cs:  # one sweep value in these records
            c = cs[0]
            for m in ("success", "hidden_mean_N"):
                if any(d.metric == m for d in c.diffs):
                    d = c.diff(m)
                    row[f"{m}_vs_none"] = {"mean": d.mean, "p": d.p, "pairs": d.n}
        rows.append(row)
    return rows


def _f(v: float | None, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def table(rows: list[dict[str, Any]]) -> str:
    """The Markdown table of every ratio's rows."""
    out = ["| ratio | policy | success | vs none (p) | hidden force [N] | vs none [N] (p) | task time [s] | "
           "NEES | measured ratio | estimate error [mm] |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        sv, hv = r.get("success_vs_none"), r.get("hidden_mean_N_vs_none")
        s_vs = "-" if sv is None or sv["mean"] is None else f"{sv['mean']:+.2f} ({_f(sv['p'], '.2g')})"
        h_vs = "-" if hv is None or hv["mean"] is None else f"{hv['mean']:+.3f} ({_f(hv['p'], '.2g')})"
        name = f"{r['gains']} (tuned)" if r["tuned"] else r["gains"]
        out.append(f"| {r['ratio']:g} | {name} | {r['successes']}/{r['n']} | {s_vs} | {_f(r['hidden_mean_N'], '.3f')} | "
                   f"{h_vs} | {_f(r['task_time_s'], '.1f')} | {_f(r['nees_mean'], '.1f')} | "
                   f"{_f(r['spread_measured'], '.2f')} | {_f(r['est_err_mm'], '.2f')} |")
    return "\n".join(out)


def plot(rows: list[dict[str, Any]], path: Path) -> Path:
    """``mismatch.png``: success rate and mean hidden force against the spread ratio, a line per policy."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 3.6))
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    names = list(dict.fromkeys(TUNED if r["tuned"] else r["gains"] for r in rows))
    for name in names:
        rs = sorted((r for r in rows if (TUNED if r["tuned"] else r["gains"]) == name), key=lambda r: r["ratio"])
        x = [r["ratio"] for r in rs]
        lw, ls = (2.2, "--") if name == TUNED else (1.2, "-")
        ax1.plot(x, [r["successes"] / r["n"] if r["n"] else math.nan for r in rs], label=name, marker="o", lw=lw, ls=ls)
        ax2.plot(x, [math.nan if r["hidden_mean_N"] is None else r["hidden_mean_N"] for r in rs], label=name,
                 marker="o", lw=lw, ls=ls)
    ax1.set_xlabel("spread ratio (observed / predicted sigma)")
    ax2.set_xlabel("spread ratio (observed / predicted sigma)")
    ax1.set_ylabel("success rate")
    ax2.set_ylabel("hidden force, mean in contact [N]")
    ax1.set_ylim(-0.03, 1.03)
    n = max(r["n"] for r in rows)
    ax1.set_title(f"success ({n} held-out trials a point)", fontsize=9)
    ax2.set_title("hidden force (taskboard F/T sensor)", fontsize=9)
    ax2.legend(fontsize=7, loc="best")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def main(args: argparse.Namespace) -> int:
    from shared_control.checks import check_writable_folder
    from shared_control.commands.compare import prepare, run_prepared
    from shared_control.study import tuning
    from shared_control.study.design import parse_gains
    from shared_control.study.store import ResultsStore

    ratios = parse_ratios(args.ratios)
    out = Path(args.out)
    check_writable_folder("--out", out)
    per_ratio = [compare_args(args, r) for r in ratios]
    for a in per_ratio:  # every design checked before the first trial
        t = copy_args(a)
        t.gains = tuning._with(a.gains, tuning.parse_tune(a.tune, a.tune_grid).specs[0])
        prepare(t)
    rows: list[dict[str, Any]] = []
    choices = {}
    for r, a in zip(ratios, per_ratio):
        tuned = tuning.tune(a, prepare, run_prepared, quiet=args.quiet)
        a.gains = tuning.gains_with_best(a.gains, tuned)
        p = prepare(a)
        summary, _ = run_prepared(p, quiet=args.quiet, label=f"mismatch {r:g}")
        if summary.interrupted:
            print(f"shared-control: interrupted; run the same command again to resume ({p.db})", file=sys.stderr)
            return 130
        ids = {t.trial_id for t in p.design.trials}
        with ResultsStore.open(p.db) as st:
            recs = [x for x in st.records() if x["trial_id"] in ids]
        rows += summarise(r, recs, tuned.best, parse_gains(args.gains))
        choices[f"{r:g}"] = tuned.as_dict()
        if not args.quiet:
            print(tuned.text(), flush=True)
    md = table(rows)
    png = plot(rows, out / "plots" / "mismatch.png")
    ops = args.operators
    head = (f"Mismatch sweep, scenario {args.scenario}, operators {ops}, held-out seeds {args.seed}-"
            f"{args.seed + args.trials - 1}, {KEY} = {', '.join(f'{r:g}' for r in ratios)}; {args.tune} tuned per "
            f"ratio on seeds {args.train_seeds} over {args.tune_grid}. Paired tests against none: exact McNemar "
            "(success), sign-flip permutation (hidden force), not corrected for multiplicity.")
    tuned_lines = [f"- ratio {k}: tuned {v['best']} (" + ", ".join(f"{c['spec']} {c['successes']}/{c['n']}, "
                   f"{_f(c['hidden_smoothed_mean_N'], '.3f')} N" for c in v["candidates"]) + ")"
                   for k, v in choices.items()]
    (out / "mismatch.md").write_text(head + "\n\n" + md + "\n\nTuning (training successes, smoothed hidden force):\n"
                                     + "\n".join(tuned_lines) + f"\n\n![mismatch](plots/{png.name})\n")
    (out / "mismatch.json").write_text(json.dumps({"ratios": list(ratios), "rows": rows, "tuning": choices,
                                                   "header": head}, indent=1) + "\n")
    print("\n" + head + "\n\n" + md + "\n\n" + "\n".join(tuned_lines))
    print(f"\nreport: {out / 'mismatch.md'}, {out / 'mismatch.json'}, {png}")
    return 0


def copy_args(a: argparse.Namespace) -> argparse.Namespace:
    import copy

    return copy.copy(a)
