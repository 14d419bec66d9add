"""Speed-up of a study on local worker processes: the same small study with --jobs 1 and --jobs N.

The study (default: lab_6dof, gains none, fixed, precision, operator careful_expert, 4 seeds = 12
trials) runs twice into two fresh stores under --out (jobs1.sqlite, jobsN.sqlite), after one
warm-up in this process so neither run pays numba's compile (both fork their workers from the
warmed parent). Reported: each run's wall time, the sum of its trials' wall and CPU times (CPU
time barely moves with the machine's load; wall time stretches), the speed-up (target >= 1.7x
with 2 jobs on 2 cores), the load average before and after (other processes on the machine slow the parallel run
most), the CPU time the hypervisor gave to other guests ("steal", :class:`shared_control.bench.StealMeter`:
on a shared virtual machine two busy workers may get much less than two cores), and whether the two
stores hold the same trials with identical statuses and metrics (compared as their stored JSON text,
so NaN equals NaN and 0.1 must be bit for bit 0.1).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

from shared_control.checks import check_writable_folder

COMMAND = "bench study"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="lab_6dof", help="scenario (default: %(default)s)")
    parser.add_argument("--gains", default="none,fixed,precision", help="gain modes (default: %(default)s)")
    parser.add_argument("--operators", nargs="*", default=["careful_expert"], help="profiles (default: %(default)s)")
    parser.add_argument("--trials", type=int, default=4, help="seeds per condition (default: %(default)s)")
    parser.add_argument("--jobs", type=int, default=2, help="workers of the parallel run (default: %(default)s)")
    parser.add_argument("--out", default="logs/bench/study", help="folder of the two stores (default: %(default)s)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")


def _same(a: list[dict], b: list[dict]) -> tuple[bool, str]:
    if [r["trial_id"] for r in a] != [r["trial_id"] for r in b]:
        return False, "the stores hold different trials"
    for x, y in zip(a, b):
        if x["status"] != y["status"] or json.dumps(x["metrics"]) != json.dumps(y["metrics"]):
            return False, f"trial {x['trial_id']} ({x['gains']}, {x['operator']}, seed {x['seed']}) differs"
    return True, f"{len(a)} trials, statuses and metrics identical"


def main(args: argparse.Namespace) -> int:
    check_writable_folder("--out", args.out)  # before any work: the results go there
    from shared_control.bench import StealMeter
    from shared_control.errors import InputError
    from shared_control.study.design import build_design, parse_gains
    from shared_control.study.runner import run_local, warm_up
    from shared_control.study.store import ResultsStore

    if args.jobs < 2:
        raise InputError(f"--jobs {args.jobs}: expected a whole number >= 2 (the parallel run)")
    design = build_design(args.scenario, gains=parse_gains(args.gains), operators=args.operators, trials=args.trials,
                          study="bench")
    specs = list(design.trials)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    warm_up(specs)
    warm_s = time.perf_counter() - t
    runs: dict[int, dict[str, Any]] = {}
    records: dict[int, list[dict[str, Any]]] = {}
    for jobs in (1, args.jobs):
        db = out / f"jobs{jobs}.sqlite"
        for suffix in ("", "-wal", "-shm"):
            Path(f"{db}{suffix}").unlink(missing_ok=True)
        load0 = os.getloadavg()[0]
        with ResultsStore(db) as store, StealMeter() as steal:
            t = time.perf_counter()
            s = run_local(specs, store, jobs=jobs, warm=False)
            wall = time.perf_counter() - t
            records[jobs] = store.records()
            cpu = sum(r["cpu_time_s"] or 0.0 for r in store.rows())
        runs[jobs] = {"wall_s": wall, "trials": s.ran, "failures": s.failures, "load_before": load0,
                      "load_after": os.getloadavg()[0], "db": str(db), "steal_fraction": steal.fraction,
                      "trial_wall_sum_s": sum(r["wall_time_s"] for r in records[jobs]), "trial_cpu_sum_s": cpu}
    same, why = _same(records[1], records[args.jobs])
    speedup = runs[1]["wall_s"] / runs[args.jobs]["wall_s"]
    res = {"scenario": design.scenario_name, "trials": len(specs), "warm_up_s": warm_s, "cpu_count": os.cpu_count(),
           "runs": {str(k): v for k, v in runs.items()}, "speedup": speedup, "identical": same, "detail": why}
    (out / "study.json").write_text(json.dumps(res, indent=1))
    if args.json:
        print(json.dumps(res, indent=1))
        return 0 if same else 1
    print(f"bench study: {design.scenario_name}, {len(specs)} trials ({', '.join(design.gains)} x "
          f"{', '.join(Path(o).stem for o in design.operators)} x {len(design.seeds)} seeds), {os.cpu_count()} cores, "
          f"warm-up {warm_s:.1f} s")
    for jobs, r in runs.items():
        print(f"  --jobs {jobs}: {r['wall_s']:7.1f} s wall ({r['trial_wall_sum_s']:.1f} s wall, {r['trial_cpu_sum_s']:.1f} s "
              f"CPU in the trials), "
              f"load average {r['load_before']:.2f} -> {r['load_after']:.2f}"
              + ("" if r["steal_fraction"] is None else f", steal {100 * r['steal_fraction']:.0f} % of the CPU time"))
    print(f"  speed-up {speedup:.2f}x with {args.jobs} jobs (target >= 1.7x on 2 cores, quiet machine)")
    print(f"  results: {'identical' if same else 'DIFFERENT'} ({why})")
    return 0 if same else 1
