"""Cost of the bilateral loop (the trial's compiled tick) against the slave simulation it drives.

The trial loop is the bilateral loop: master step, mapping, the channel both ways with delay and
loss, the TDPA books and controller, the slave's setpoint, the world's reads, guidance. This bench
runs the default scenario (``lab_6dof``, sigma.7 class master; ``--scenario`` for another) with the
channel set by ``--delay-ms`` and ``--loss`` and the passivity by ``--passivity``, times every
component's calls in the trial (as ``bench trial --breakdown``) and reports what the loop itself
costs beyond ``World.step``, the operator and perception: ``loop / World.step`` (target: the loop
adds at most 30 % to its own ``World.step``). The trial steps its world inside its compiled runs,
where a step cannot be timed alone, so ``World.step`` is its time replayed on the trial's own states
(``us_per_step_world_replay`` of ``bench trial``). Timings on a shared machine vary with its load.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from shared_control.checks import check_writable_folder, write_result

COMMAND = "bench loop"
TARGET_OVERHEAD = 0.30


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="lab_6dof", help="scenario file or name (default: %(default)s)")
    parser.add_argument("--repeats", type=int, default=3, help="trials to time (default: %(default)s)")
    parser.add_argument("--delay-ms", type=int, default=5, help="one-way delay, whole ms (default: %(default)s)")
    parser.add_argument("--loss", type=float, default=0.01, help="packet loss each way (default: %(default)s)")
    parser.add_argument("--passivity", default="tdpa", choices=("none", "tdpa"), help="(default: %(default)s)")
    parser.add_argument("--cpu-time", action="store_true", help="time with process CPU time instead of the wall clock")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--out", default="logs/bench", help="folder for loop.json (default: %(default)s)")


def main(args: argparse.Namespace) -> int:
    check_writable_folder("--out", args.out)  # before any work: the results go there
    from shared_control.bench.trial import measure
    from shared_control.errors import InputError
    from shared_control.scenario import load_scenario

    if args.repeats < 1 or args.delay_ms < 0 or not 0.0 <= args.loss < 1.0:
        raise InputError(f"--repeats must be >= 1, --delay-ms >= 0, --loss in [0, 1); got {args.repeats}, "
                         f"{args.delay_ms}, {args.loss}")
    sc = load_scenario(args.scenario)
    c = sc.coupling
    ch = dict(delay_s=args.delay_ms * 1e-3, loss_good=args.loss)
    sc = dataclasses.replace(sc, coupling=dataclasses.replace(
        c, passivity=args.passivity, forward=dataclasses.replace(c.forward, **ch),
        backward=dataclasses.replace(c.backward, **ch)))
    res = measure(sc, args.repeats, args.cpu_time, breakdown=True)
    b = res["breakdown_us_per_tick"]
    world_us = res["us_per_step_world_replay"]  # the trial's steps run inside its compiled runs: replayed
    others = sum(v for k, v in b.items() if k != "physics")
    loop_us = res["us_per_tick_trial"] - others - res["timer_us_per_tick"]
    res.update(scenario=sc.name, passivity=args.passivity, delay_ms=args.delay_ms, loss=args.loss,
               loop_us_per_tick=loop_us, world_step_us_per_tick=world_us, overhead=loop_us / world_us,
               target_overhead=TARGET_OVERHEAD)
    res["meets_target"] = res["overhead"] <= TARGET_OVERHEAD
    out = Path(args.out)
    write_result(out, "loop.json", json.dumps(res, indent=1))
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    print(f"bench loop: {sc.name}, passivity {args.passivity}, {args.delay_ms} ms each way, {100 * args.loss:g} % loss "
          f"({res['clock']} clock, median of {args.repeats} trials)")
    print(f"  World.step on the trial's states        {world_us:8.1f} us/tick")
    print(f"  the loop beyond it, operator, perception {loop_us:8.1f} us/tick (timers' own cost removed)")
    print(f"  the loop adds {100 * res['overhead']:.1f} % to its own World.step "
          f"(target <= {100 * TARGET_OVERHEAD:.0f} %: {'met' if res['meets_target'] else 'NOT met'})")
    return 0
