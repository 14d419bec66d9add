"""Per-tick cost of the scripted and replay operators (``act`` alone), on both masters.

Each shipped profile drives its master in the closed-loop harness
(:mod:`shared_control.operator.harness`: an ideal slave in free space, the operator inserting);
the time spent inside ``operator.act`` is summed with ``time.perf_counter`` (or the process's CPU
clock with ``--cpu-time``) and divided by the ticks. The harness's own cost (master, mapping) is
not counted. Timings on a shared machine vary with its load.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from shared_control.checks import check_writable_folder, write_result

COMMAND = "bench operator"
PROFILES = ("careful_expert", "fast_novice", "relaxed", "stiff", "replay_sample", "replay_sample_6dof")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=8.0, help="simulated seconds per run (default: %(default)s)")
    parser.add_argument("--cpu-time", action="store_true", help="time with the process's CPU clock")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--out", default="logs/bench", help="folder for operator.json (default: %(default)s)")


def _timed(op, clock):
    inner = op.act
    total = [0.0]

    def act(obs):
        t = clock()
        h = inner(obs)
        total[0] += clock() - t
        return h

    op.act = act
    return total


def main(args: argparse.Namespace) -> int:
    check_writable_folder("--out", args.out)  # before any work: the results go there
    import numpy as np

    from shared_control.operator import OPERATORS_DIR, load_operator
    from shared_control.operator.harness import run_1dof, run_6dof
    from shared_control.uncertainty import se3

    clock = time.process_time if args.cpu_time else time.perf_counter
    T_wh = np.eye(4)
    T_wh[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T0 = T_wh @ se3.exp(np.array([0.004, -0.003, -0.02, 0.03, -0.02, 0.04]))
    rows = []
    for name in PROFILES:
        for kind in ("1dof", "6dof"):
            if name.startswith("replay") and (kind == "6dof") != name.endswith("6dof"):
                continue
            op = load_operator(OPERATORS_DIR / f"{name}.toml", np.random.default_rng(0))
            total = _timed(op, clock)
            if kind == "1dof":
                ticks = run_1dof(op, args.seconds, goal_depth_m=0.03).ticks
            else:
                ticks = run_6dof(op, args.seconds, T_wh, T0, goal_depth_m=0.03).ticks
            rows.append({"profile": name, "master": kind, "ticks": ticks,
                         "us_per_tick": 1e6 * total[0] / ticks, "status": op.status})
    out = Path(args.out)
    write_result(out, "operator.json", json.dumps(rows, indent=2))
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'profile':<20} {'master':<6} {'ticks':>6} {'us/tick':>8}  status")
    for r in rows:
        print(f"{r['profile']:<20} {r['master']:<6} {r['ticks']:>6} {r['us_per_tick']:>8.1f}  {r['status']}")
    return 0
