"""Real-time factor of the remote site: the slave arm with its controller against bare mj_step.

For two situations, free motion (the peg tip moving to a setpoint 5.8 cm away in the air) and
contact (the peg pressed on the hole floor with 15 N, four contact points), the same model and state are
stepped alternately by bare ``mj_step`` (the controls held) and by :meth:`World.step` (``mj_step1``,
arm 2's Cartesian impedance law, ``mj_step2``; arm 1's servo runs inside MuJoCo in both), in
``--repeats`` blocks of ``--ticks`` ticks each; the medians give the time per tick, the real-time
factor (simulated time over wall time) and the ratio controlled / bare. The "+loop I/O" columns
add what a teleoperation loop does each tick besides (a new setpoint, the environment wrench read
back).

``--insertion-grid`` also runs the full insertion check: clearances 1.0, 0.5, 0.2, 0.15 mm x
lateral offsets 0, 0.3, 1, 2 mm x no chamfer / 1 mm chamfer, and 1, 2, 3 deg of tilt at 0.2 mm,
against what geometry says (inserted within side gap + chamfer, on the wall top otherwise, wedged
when tilted), with the diagnostics (penetration, impact peak, steady-state force noise).

Timings on a shared machine vary with its load; ``--cpu-time`` counts only this process's CPU time
(no waiting for a core), which is steadier there; run it alone for wall-clock figures to quote.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from shared_control.checks import check_writable_folder, write_result

COMMAND = "bench world"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ticks", type=int, default=500, help="ticks per timed block (default: %(default)s)")
    parser.add_argument("--repeats", type=int, default=20, help="timed blocks per variant, interleaved (default: %(default)s)")
    parser.add_argument("--cpu-time", action="store_true",
                        help="time with the process's CPU clock instead of the wall clock (steadier on a busy machine)")
    parser.add_argument("--insertion-grid", action="store_true", help="also run the full 32-case insertion grid and the tilt cases")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--out", default="logs/bench", help="folder for world.json (default: %(default)s)")


def _time_blocks(world, T_set, ticks: int, repeats: int, cpu: bool) -> dict[str, float]:
    """Median time per tick of bare mj_step, World.step and World.step + loop I/O from one state."""
    import mujoco
    import numpy as np

    m, d = world.model, world.data
    kind = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(m, kind))
    mujoco.mj_getState(m, d, state, kind)
    P0 = world.controller.P.copy()

    def restore():
        mujoco.mj_setState(m, d, state, kind)
        mujoco.mj_forward(m, d)
        world.controller.P[:] = P0
        world.set_setpoint(T_set)

    clock = time.process_time if cpu else time.perf_counter
    bare, ctrl, loop, ncon = [], [], [], []
    for _ in range(repeats):
        restore()
        world.step()  # the controls of this state, then held
        t0 = clock()
        for _ in range(ticks):
            mujoco.mj_step(m, d)
        bare.append((clock() - t0) / ticks)
        restore()
        t0 = clock()
        world.step(ticks)
        ctrl.append((clock() - t0) / ticks)
        ncon.append(d.ncon)
        restore()
        t0 = clock()
        for _ in range(ticks):
            world.set_setpoint(T_set)
            world.step()
            world.environment_wrench()
        loop.append((clock() - t0) / ticks)
    out = {"bare_us": 1e6 * float(np.median(bare)), "controlled_us": 1e6 * float(np.median(ctrl)),
           "loop_us": 1e6 * float(np.median(loop)), "contacts": int(np.median(ncon))}
    dt = world.dt_s
    for key in ("bare", "controlled", "loop"):
        out[f"rtf_{key}"] = dt / (out[f"{key}_us"] * 1e-6)
    out["ratio"] = out["controlled_us"] / out["bare_us"]
    out["ratio_loop"] = out["loop_us"] / out["bare_us"]
    return out


def main(args: argparse.Namespace) -> int:
    check_writable_folder("--out", args.out)  # before any work: the results go there
    import mujoco
    import numpy as np

    from shared_control.sim.insertion import expected_outcome, run_insertion
    from shared_control.sim.params import Scene, Taskboard
    from shared_control.sim.world import World

    if args.ticks < 100 or args.repeats < 1:
        from shared_control.errors import InputError

        raise InputError(f"--ticks must be >= 100 and --repeats >= 1, got {args.ticks} and {args.repeats}")
    World().step(2)  # compile the kernels before timing
    results: dict = {"mujoco": mujoco.__version__, "ticks": args.ticks, "repeats": args.repeats,
                     "clock": "process CPU time" if args.cpu_time else "wall clock"}

    # free motion: from rest 2 cm above the entry, a setpoint 5 cm to the side and 3 cm up (the arm
    # moves throughout the block)
    free_world = World()
    T_free = free_world.T_world_peg_true()
    T_free[:3, 3] += [0.0, 0.05, 0.03]
    results["free"] = _time_blocks(free_world, T_free, args.ticks, args.repeats, args.cpu_time)

    # contact: the peg inserted at 0.15 mm clearance, pressed on the floor by a setpoint 5 mm below it
    scene = Scene(taskboard=Taskboard(clearance_m=0.00015), start_height_m=0.005)
    contact_world = World(scene)
    run_insertion(scene, 0.0, world=contact_world, settle_s=0.2, window_s=0.05)
    ctl = contact_world.controller
    T_press = np.eye(4)
    T_press[:3, :3] = ctl.xmat_d.reshape(3, 3)
    T_press[:3, 3] = ctl.x_d
    results["contact"] = _time_blocks(contact_world, T_press, args.ticks, args.repeats, args.cpu_time)
    results["contact"]["force_N"] = float(-contact_world.environment_wrench()[:3] @ contact_world.T_world_hole_true()[:3, 2])

    if args.insertion_grid:
        grid = []
        for chamfer in (0.0, 0.001):
            for clearance in (0.001, 0.0005, 0.0002, 0.00015):
                sc = Scene(taskboard=Taskboard(clearance_m=clearance, chamfer_m=chamfer), start_height_m=0.005)
                for offset in (0.0, 0.0003, 0.001, 0.002):
                    r = run_insertion(sc, offset)
                    grid.append(_row(r, clearance, chamfer, expected_outcome(sc, offset)))
        sc = Scene(taskboard=Taskboard(clearance_m=0.0002), start_height_m=0.005)
        for deg in (1.0, 2.0, 3.0):
            r = run_insertion(sc, 0.0, np.radians(deg), settle_s=2.0)
            grid.append(_row(r, 0.0002, 0.0, "jammed"))
        results["insertion_grid"] = grid
        results["insertion_grid_all_as_expected"] = all(g["as_expected"] for g in grid)

    out = Path(args.out)
    write_result(out, "world.json", json.dumps(results, indent=2))
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        _print_table(results)
    return 0


def _row(r, clearance, chamfer, expected) -> dict:
    return {
        "clearance_mm": clearance * 1e3, "chamfer_mm": chamfer * 1e3, "offset_mm": r.offset_m * 1e3,
        "tilt_deg": float(r.tilt_rad * 180 / 3.141592653589793), "outcome": r.outcome, "expected": expected,
        "as_expected": r.outcome == expected, "final_depth_mm": r.final_depth_m * 1e3,
        "axial_force_N": r.axial_force_N, "max_penetration_um": r.max_penetration_m * 1e6,
        "peak_force_N": r.peak_force_N, "force_noise_N": r.force_noise_N, "force_drift_N_s": r.force_drift_N_s,
    }


def _print_table(res: dict) -> None:
    print(f"bench world (mujoco {res['mujoco']}, {res['repeats']} x {res['ticks']} ticks interleaved, medians, "
          f"{res['clock']}; one core)")
    print(f"{'case':<8} {'contacts':>8} {'bare mj_step':>14} {'world.step':>12} {'ratio':>6} {'RTF':>7}"
          f" {'+loop I/O':>10} {'ratio':>6} {'RTF':>7}")
    for case in ("free", "contact"):
        r = res[case]
        print(f"{case:<8} {r['contacts']:>8d} {r['bare_us']:>11.1f} us {r['controlled_us']:>9.1f} us {r['ratio']:>6.2f}"
              f" {r['rtf_controlled']:>6.1f}x {r['loop_us']:>7.1f} us {r['ratio_loop']:>6.2f} {r['rtf_loop']:>6.1f}x")
    print(f"(contact case: {res['contact']['force_N']:.3f} N on the hole floor; bare mj_step real-time factor "
          f"{res['contact']['rtf_bare']:.1f}x)")
    if "insertion_grid" in res:
        print("\ninsertion grid (20 mm square peg, 40 mm deep, 3000 N/m, 20 mm/s)")
        print(f"{'clear mm':>8} {'chamf mm':>8} {'off mm':>6} {'tilt':>5} {'outcome':>9} {'expected':>9} {'depth mm':>9}"
              f" {'axial N':>8} {'pen um':>7} {'peak N':>7} {'noise N':>9} {'drift N/s':>9}")
        for g in res["insertion_grid"]:
            print(f"{g['clearance_mm']:>8.2f} {g['chamfer_mm']:>8.1f} {g['offset_mm']:>6.1f} {g['tilt_deg']:>5.1f}"
                  f" {g['outcome']:>9} {g['expected']:>9} {g['final_depth_mm']:>9.3f} {g['axial_force_N']:>8.2f}"
                  f" {g['max_penetration_um']:>7.1f} {g['peak_force_N']:>7.1f} {g['force_noise_N']:>9.2e}"
                  f" {g['force_drift_N_s']:>9.2e}")
        print("all as expected:", res["insertion_grid_all_as_expected"])
