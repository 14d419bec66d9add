"""Cost of the perception block per tick, its covariance along a camera approach, and its NEES.

Three parts, on the default world (the camera holding at 0.9 m, or approaching 0.9 -> 0.35 m, the
longest approach the world's reach allows along its default view direction; the thesis's 1.5 m of
Fig. 4.9 is out of it):

- **costs**: median time of one camera frame (ray-cast score, vision covariance, error draw,
  deliveries), one slave-feedback delivery, one estimator output (each a ``Perception.tick`` at a
  tick where only it is due), one idle tick (nothing due), in ``--repeats`` interleaved blocks;
  and a run of ``--ticks`` ticks of ``World.step`` alone against ``World.step`` +
  ``Perception.tick`` on the approaching world, from which the average cost per 1 kHz tick and the
  real-time factors follow.
- **calls**: every ``Perception.tick`` call of a trial-like run timed alone (``--call-ticks`` ticks
  of the lab trial's camera path, 0.9 -> 0.45 m in 6 s then held, at the default rates): the ticks
  with a camera frame (the frame, arm 2's feedback and an estimator output fall due together) and
  the ticks with an estimator output and no frame; median, 99th percentile and maximum per call.
  These are the burst a 1 kHz tick has to absorb, where the average per tick hides it.
- **approach**: at every camera frame of the approach, the distance, the matching score, the
  camera link's translational standard deviations and the estimate's (peg frame, hole axes).
- **nees**: ``--seeds`` perceptions (calibration and camera errors drawn per seed) at the held
  camera; mean NEES with its two-sided 99 % chi-square bounds (Bar-Shalom 5.4.2).

Timings on a shared machine vary with its load; ``--cpu-time`` counts only this process's CPU time.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from shared_control.checks import check_writable_folder, write_result

COMMAND = "bench perception"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--repeats", type=int, default=15, help="timed blocks per part (default: %(default)s)")
    parser.add_argument("--ticks", type=int, default=4000, help="ticks of the loop comparison (default: %(default)s)")
    parser.add_argument("--call-ticks", type=int, default=8000,
                        help="ticks of the per-call timing run (default: %(default)s)")
    parser.add_argument("--seeds", type=int, default=200, help="seeds of the NEES check (default: %(default)s)")
    parser.add_argument("--cpu-time", action="store_true", help="time with the process's CPU clock")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--out", default="logs/bench", help="folder for perception.json (default: %(default)s)")


def _median(xs):
    import numpy as np

    return float(np.median(np.asarray(xs)))


def _costs(repeats: int, ticks: int, clock) -> dict[str, float]:
    import numpy as np

    from shared_control.sim.params import CameraPath, Scene
    from shared_control.sim.world import World
    from shared_control.vision import Perception, PerceptionConfig

    w = World()
    p = Perception(w, PerceptionConfig(), np.random.default_rng(0))
    p.tick(0)  # compiles / loads the kernels
    # each part alone: Perception.tick at a tick where only it is due, with periods that give such ticks
    # (camera 8 ticks, arm feedback 10, estimator 25: tick 8 a frame, 10 a feedback, 25 an output)
    q = Perception(w, PerceptionConfig(vision_rate_hz=125.0, robot_rate_hz=100.0, estimator_rate_hz=40.0),
                   np.random.default_rng(0))
    q.tick(0)  # everything due: the first frame, so that the estimator has every link
    parts = {"vision_frame_us": (lambda: q.tick(8), 50), "robot_feedback_us": (lambda: q.tick(10), 500),
             "estimator_tick_us": (lambda: q.tick(25), 500), "idle_tick_us": (lambda: p.tick(7), 20000),
             "score_raycast_us": (lambda: p.visibility.score(w.T_world_camera_true()), 50)}
    res: dict[str, list[float]] = {k: [] for k in parts}
    for _ in range(repeats):
        for k, (f, n) in parts.items():
            t = clock()
            for _ in range(n):
                f()
            res[k].append((clock() - t) / n * 1e6)
    out = {k: _median(v) for k, v in res.items()}
    cfg = PerceptionConfig()
    out["average_per_tick_us_from_parts"] = (out["vision_frame_us"] / cfg.vision_period
                                             + out["robot_feedback_us"] / cfg.robot_period
                                             + out["estimator_tick_us"] / cfg.estimator_period + out["idle_tick_us"])
    # the loop: the same approach stepped with and without perception, interleaved blocks
    path = CameraPath(kind="approach", start_distance_m=0.9, end_distance_m=0.35, start_s=0.0, duration_s=ticks / 1000.0)
    bare, both = [], []
    block = max(80, ticks // max(1, repeats))
    wa, wb = World(Scene(camera_path=path)), World(Scene(camera_path=path))
    pb = Perception(wb, cfg, np.random.default_rng(0))
    pb.tick(0)
    done = 0
    while done < ticks:
        n = min(block, ticks - done)
        t = clock()
        for _ in range(n):
            wa.step()
        bare.append((clock() - t) / n)
        t = clock()
        tick = pb.tick
        for _ in range(n):
            wb.step()
            tick(wb.tick)
        both.append((clock() - t) / n)
        done += n
    out["loop_world_step_us"] = _median(bare) * 1e6
    out["loop_world_step_plus_perception_us"] = _median(both) * 1e6
    out["loop_perception_per_tick_us"] = out["loop_world_step_plus_perception_us"] - out["loop_world_step_us"]
    out["rtf_world"] = 1e-3 / _median(bare)
    out["rtf_world_plus_perception"] = 1e-3 / _median(both)
    out["frames_found"] = pb.frames["found"]
    return out


def _calls(ticks: int, clock_ns) -> dict[str, dict[str, float]]:
    """Each due ``Perception.tick`` of ``ticks`` ticks on the lab trial's camera path, timed alone and
    sorted by what was due: ``frame_tick`` (a camera frame) and ``output_tick`` (an estimator output
    or arm 2's feedback, no frame); per kind the count and the median, p99 and max [us]."""
    import numpy as np

    from shared_control.sim.params import CameraPath, Scene
    from shared_control.sim.world import World
    from shared_control.vision import Perception, PerceptionConfig

    path = CameraPath(kind="approach", start_distance_m=0.9, end_distance_m=0.45, start_s=0.0, duration_s=6.0)
    w = World(Scene(camera_path=path))
    p = Perception(w, PerceptionConfig(), np.random.default_rng(0))
    p.tick(0)
    vp = p.config.vision_period
    times: dict[str, list[int]] = {"frame_tick": [], "output_tick": []}
    for _ in range(ticks):
        w.step()
        k = w.tick
        if k < p.next_due:
            continue
        t = clock_ns()
        p.tick(k)
        dt = clock_ns() - t
        times["frame_tick" if k % vp == 0 else "output_tick"].append(dt)
    out: dict[str, dict[str, float]] = {}
    for key, v in times.items():
        a = np.asarray(v, dtype=float) / 1e3
        out[key] = ({"n": a.size, "median_us": float(np.median(a)), "p99_us": float(np.percentile(a, 99)),
                     "max_us": float(a.max())} if a.size else {"n": 0})
    return out


def _approach() -> list[dict[str, Any]]:
    import numpy as np

    from shared_control.sim.params import CameraPath, Scene
    from shared_control.sim.world import World
    from shared_control.vision import Perception, PerceptionConfig

    path = CameraPath(kind="approach", start_distance_m=0.9, end_distance_m=0.35, start_s=0.0, duration_s=6.0)
    w = World(Scene(camera_path=path))
    p = Perception(w, PerceptionConfig(), np.random.default_rng(1))
    p.tick(0)
    rows = []
    period = p.config.vision_period
    while w.tick <= 6400:
        if (w.tick % (5 * period) == 0 and p.last_vision is not None and p.last_vision.found
                and p.estimate is not None):
            cam = np.sqrt(np.diag(p.estimator.sources["camera"].cov)) * 1e3
            cov_hole = p.estimate.cov_hole
            assert cov_hole is not None  # an estimate with a pose
            est = np.sqrt(np.diag(cov_hole)) * 1e3
            rows.append({"t_s": w.tick / 1000.0, "distance_m": p.last_vision.distance_m, "score": p.last_vision.score,
                         "camera_sd_mm": cam[:3].round(4).tolist(), "estimate_sd_mm": est[:3].round(3).tolist(),
                         "estimate_sd_mrad": est[3:].round(3).tolist()})
        w.step()
        p.tick(w.tick)
    return rows


def _nees(seeds: int) -> dict[str, dict[str, Any]]:
    import numpy as np

    from shared_control.sim.world import World
    from shared_control.uncertainty import se3
    from shared_control.uncertainty.consistency import nees_bounds
    from shared_control.vision import Perception, PerceptionConfig, estimate_error

    w = World()
    T_true = se3.inv(w.T_hole_peg_true())
    out = {}
    for method in ("first_order", "fourth_order"):
        vals = []
        for s in range(seeds):
            p = Perception(w, PerceptionConfig(propagation=method), np.random.default_rng(10_000 + s))
            p.tick(0)
            assert p.estimate is not None  # the first tick takes a frame
            vals.append(estimate_error(p.estimate, T_true)[1])
        lo, hi = nees_bounds(6, seeds, 0.99)
        out[method] = {"mean_nees": float(np.mean(vals)), "bounds_99": [lo, hi], "seeds": seeds}
    return out


def main(args: argparse.Namespace) -> int:
    check_writable_folder("--out", args.out)  # before any work: the results go there
    import os

    from shared_control.errors import InputError

    if args.call_ticks < 100:
        raise InputError(f"--call-ticks: expected a whole number >= 100, got {args.call_ticks}")
    clock = time.process_time if args.cpu_time else time.perf_counter
    clock_ns = time.thread_time_ns if args.cpu_time else time.perf_counter_ns
    res: dict[str, Any] = {"clock": "cpu" if args.cpu_time else "wall",
                           "costs": _costs(args.repeats, args.ticks, clock),
                           "calls": _calls(args.call_ticks, clock_ns),
                           "approach": _approach(), "nees": _nees(args.seeds),
                           "load_average": list(os.getloadavg())}
    out = Path(args.out)
    write_result(out, "perception.json", json.dumps(res, indent=2) + "\n")
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    c = res["costs"]
    print(f"perception costs ({res['clock']} clock, medians of {args.repeats} blocks)")
    for k in ("vision_frame_us", "score_raycast_us", "robot_feedback_us", "estimator_tick_us", "idle_tick_us",
              "average_per_tick_us_from_parts"):
        print(f"  {k:34s} {c[k]:9.2f}")
    print(f"  loop over {args.ticks} ticks: World.step {c['loop_world_step_us']:.1f} us/tick (x{c['rtf_world']:.0f} real time), "
          f"+ perception {c['loop_world_step_plus_perception_us']:.1f} us/tick (x{c['rtf_world_plus_perception']:.0f}); "
          f"perception {c['loop_perception_per_tick_us']:.2f} us/tick")
    print(f"\nper call over {args.call_ticks} ticks of the lab camera path (0.9 -> 0.45 m in 6 s, then held)")
    for k, v in res["calls"].items():
        if v["n"]:
            print(f"  {k:12s} {v['n']:6d} calls  median {v['median_us']:8.1f} us  p99 {v['p99_us']:8.1f} us  "
                  f"max {v['max_us']:8.1f} us")
    print(f"  load average {res['load_average'][0]:.2f}")
    print("\ncovariance along the approach 0.9 -> 0.35 m (6 s), every 5th frame")
    print(f"  {'t [s]':>6} {'dist [m]':>8} {'score':>6}  {'camera sd xyz [mm]':>24}  {'estimate sd xyz [mm]':>24}  "
          f"{'estimate sd rot [mrad]':>24}")
    for r in res["approach"]:
        f = lambda v: " ".join(f"{x:7.3f}" for x in v)  # noqa: E731
        print(f"  {r['t_s']:6.2f} {r['distance_m']:8.3f} {r['score']:6.3f}  {f(r['camera_sd_mm']):>24}  "
              f"{f(r['estimate_sd_mm']):>24}  {f(r['estimate_sd_mrad']):>24}")
    print("\nNEES at the held camera (0.9 m), one calibration and one frame per seed")
    for k, v in res["nees"].items():
        print(f"  {k:12s} mean {v['mean_nees']:.3f}  (99 % bounds {v['bounds_99'][0]:.3f} .. {v['bounds_99'][1]:.3f}, "
              f"{v['seeds']} seeds)")
    print(f"\nwritten: {out / 'perception.json'}")
    return 0
