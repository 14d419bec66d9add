"""Cost of recording a trial (Rerun): wall time with and without the recorder, with images, file size.

In one process, after a short warm-up (compiled kernels loaded, rerun imported): the default
scenario's trial (scenarios/lab_6dof.toml unless --scenario) run by ``run_trial`` without a
recorder and with one that records everything but images (``RecordSettings(images=False)``),
alternately (the order flipped each round), --repeats times each; the ratio of the median wall
times must stay at or below 1.08 (the CPU-time ratio, this process's threads included, is reported
too: less sensitive to other processes on a shared machine).
Then once with the default settings (camera images on; the rendering's cost is reported, not
bounded), and the file size of a 30 s trial with the default settings (the scenario with its
insertion depth set beyond reach, so the trial runs to its 30 s limit; must stay below 20 MB).
Every file written is checked with ``rerun rrd verify`` (analytics off: ``CI=1``). Files go to
--out (default logs/bench/recording/). Timings on a shared machine vary with its load.

``--breakdown`` also says where a recorded trial's extra time goes, measured inside the recorded
trials themselves (so less sensitive to the machine's load than the difference of two trials'
times): the main thread's CPU time and wall time in each part of the recorder (:data:`PARTS`,
exclusive of the parts they call; wrapped timers, which add their own cost), and the CPU time of
Rerun's own threads (the file writer: encoding, compression, the footer), taken as this process's
CPU time outside the main thread, recorded trial minus unrecorded one. Their sum over the
unrecorded trial's CPU time is the ratio the recorder's work alone would give on an idle machine
(with Rerun's threads on a core of their own, only the main thread's part counts).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

COMMAND = "bench recording"
#: The bounds: a trial's wall time recorded without images over unrecorded; a 30 s file's size [MB], defaults.
MAX_RATIO = 1.08
MAX_MB_30S = 20.0
#: The recorder's parts timed by --breakdown: (label, module or class path, attribute).
PARTS = (
    ("start: scenario record (loop)", "shared_control.trial.loop:TrialLoop", "scenario_record"),
    ("start: blueprint", "shared_control.recording.blueprint", "default_blueprint_storage"),
    ("start: file", "rerun_bindings", "save"),
    ("start: properties", "shared_control.recording.recorder:TrialRecorder", "_properties"),
    ("start: static scene", "shared_control.recording.scene:SceneModel", "log_static"),
    ("start: static estimate, arrows", "shared_control.recording.recorder:TrialRecorder", "_log_static_estimate"),
    ("start: series names", "shared_control.recording.series", "log_styles"),
    ("start: other", "shared_control.recording.recorder:TrialRecorder", "start"),
    ("block: derived signals (loop.fill_rows)", "shared_control.trial.loop:TrialLoop", "fill_rows"),
    ("block: time series", "shared_control.recording.series", "send_block"),
    ("block: scene poses", "shared_control.recording.scene:SceneModel", "send_poses"),
    ("block: estimate (pose, ellipsoids, cone)", "shared_control.recording.recorder:TrialRecorder", "_send_estimate"),
    ("block: force arrows, handle", "shared_control.recording.recorder:TrialRecorder", "_send_forces"),
    ("block: camera (overlays, images)", "shared_control.recording.camera:CameraView", "send"),
    ("block: events", "shared_control.recording.events", "send_events"),
    ("block: other", "shared_control.recording.recorder:TrialRecorder", "block"),
    ("finish: close, wait for the writer", "rerun:RecordingStream", "disconnect"),
    ("finish: other (metrics, record)", "shared_control.recording.recorder:TrialRecorder", "finish"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="lab_6dof", help="scenario file or name (default: %(default)s)")
    parser.add_argument("--repeats", type=int, default=3, help="trials timed with and without recording (default: %(default)s)")
    parser.add_argument("--no-30s", action="store_true", help="skip the 30 s file-size trial")
    parser.add_argument("--breakdown", action="store_true",
                        help="also say where a recorded trial's extra time goes (module docstring)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--out", default="logs/bench/recording", help="folder for the files and recording.json (default: %(default)s)")


def verify(path: Path) -> tuple[bool, str]:
    """``rerun rrd verify path`` (analytics off through ``CI``): (passed, its output)."""
    exe = Path(sys.executable).with_name("rerun")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "rerun_cli"]
    p = subprocess.run([*cmd, "rrd", "verify", str(path)], capture_output=True, text=True, env={**os.environ, "CI": "1"},
                       timeout=300)
    return p.returncode == 0, (p.stdout + p.stderr).strip()


class _Parts:
    """Exclusive main-thread CPU and wall time per part of :data:`PARTS` (a stack of open calls)."""

    def __init__(self) -> None:
        self.cpu: dict[str, float] = {label: 0.0 for label, *_ in PARTS}
        self.wall: dict[str, float] = dict(self.cpu)
        self._stack: list[list[float]] = []
        self._saved: list[tuple[object, str, object]] = []

    def _wrap(self, label: str, fn):
        def timed(*a, **kw):
            self._stack.append([0.0, 0.0])
            c, w = time.thread_time(), time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                dc, dw = time.thread_time() - c, time.perf_counter() - w
                inner = self._stack.pop()
                self.cpu[label] += dc - inner[0]
                self.wall[label] += dw - inner[1]
                if self._stack:
                    self._stack[-1][0] += dc
                    self._stack[-1][1] += dw

        return timed

    def __enter__(self) -> _Parts:
        import importlib

        for label, where, attr in PARTS:
            mod, _, cls = where.partition(":")
            obj = importlib.import_module(mod)
            obj = getattr(obj, cls) if cls else obj
            fn = getattr(obj, attr)
            self._saved.append((obj, attr, fn))
            setattr(obj, attr, self._wrap(label, fn))
        return self

    def __exit__(self, *exc) -> None:
        for obj, attr, fn in reversed(self._saved):
            setattr(obj, attr, fn)
        self._saved.clear()


def breakdown(scenario, out: Path, repeats: int) -> dict:
    """Where a recorded trial's extra time goes (module docstring): ms per trial, medians of ``repeats``."""
    from shared_control.recording import RecordSettings, TrialRecorder
    from shared_control.trial import run_trial

    def others() -> float:  # this process's CPU time outside the main thread so far
        return time.process_time() - time.thread_time()

    per: dict[str, list[float]] = {}
    cpu_plain: list[float] = []
    path = out / f"{scenario.name}-breakdown.rrd"
    for _ in range(max(1, repeats)):
        o, c = others(), time.thread_time()
        run_trial(scenario)
        cpu_plain.append(time.thread_time() - c)
        time.sleep(0.05)
        o_plain = others() - o
        o = others()
        with _Parts() as parts:
            run_trial(scenario, recorder=TrialRecorder(path, RecordSettings(images=False)))
        time.sleep(0.05)
        for label in parts.cpu:
            per.setdefault(f"cpu {label}", []).append(parts.cpu[label])
            per.setdefault(f"wall {label}", []).append(parts.wall[label])
        per.setdefault("cpu Rerun's threads", []).append(others() - o - o_plain)
    med = {k: 1e3 * statistics.median(v) for k, v in per.items()}
    # the unrecorded trial fills the derived signals and makes the scenario record at its end
    trials_own = ("cpu block: derived signals (loop.fill_rows)", "cpu start: scenario record (loop)")
    main = sum(v for k, v in med.items() if k.startswith("cpu ") and k != "cpu Rerun's threads" and k not in trials_own)
    plain = 1e3 * statistics.median(cpu_plain)
    return {"parts_ms": med, "main_thread_cpu_ms": main, "rerun_threads_cpu_ms": med["cpu Rerun's threads"],
            "plain_cpu_ms": plain, "ratio_main_thread": (plain + main) / plain,
            "ratio_all_threads": (plain + main + med["cpu Rerun's threads"]) / plain}


def measure(scenario, out: Path, repeats: int = 2, long_trial: bool = True) -> dict:
    """The figures of the module docstring as a dict."""
    import dataclasses

    import rerun  # noqa: F401 - imported before timing

    from shared_control.recording import RecordSettings, TrialRecorder
    from shared_control.trial import run_trial

    out.mkdir(parents=True, exist_ok=True)
    warm = dataclasses.replace(scenario, time_limit_s=1.2)
    run_trial(warm)
    run_trial(warm, recorder=TrialRecorder(out / "warmup.rrd", RecordSettings(images=False)))
    plain: list[float] = []
    recorded: list[float] = []
    cpu0: list[float] = []
    cpu1: list[float] = []
    rows: list[tuple[int, str]] = []
    path = out / f"{scenario.name}-noimages.rrd"
    for i in range(max(1, repeats)):
        for with_rec in ((False, True) if i % 2 == 0 else (True, False)):  # alternate the order (drifting load)
            rec = TrialRecorder(path, RecordSettings(images=False)) if with_rec else None
            t, c = time.perf_counter(), time.process_time()
            r = run_trial(scenario, recorder=rec)
            (recorded if with_rec else plain).append(time.perf_counter() - t)
            (cpu1 if with_rec else cpu0).append(time.process_time() - c)
            rows.append((r.ticks, json.dumps(r.metrics, sort_keys=True)))
    res: dict = {"scenario": scenario.name, "ticks": rows[0][0], "sim_s": rows[0][0] * scenario.tick_s,
                 "metrics_equal": len({m for _, m in rows}) == 1, "wall_plain_s": statistics.median(plain),
                 "wall_recorded_s": statistics.median(recorded), "walls_plain_s": plain, "walls_recorded_s": recorded,
                 "cpu_ratio": statistics.median(cpu1) / statistics.median(cpu0)}
    res["ratio"] = res["wall_recorded_s"] / res["wall_plain_s"]
    res["ratio_ok"] = res["ratio"] <= MAX_RATIO
    res["file_noimages_MB"] = path.stat().st_size / 1e6
    res["verify_noimages"] = verify(path)[0]
    ipath = out / f"{scenario.name}-default.rrd"
    rec = TrialRecorder(ipath, RecordSettings())
    t = time.perf_counter()
    run_trial(scenario, recorder=rec)
    res["wall_images_s"] = time.perf_counter() - t
    res["images"] = rec.images
    res["image_cost_s"] = res["wall_images_s"] - res["wall_recorded_s"]
    res["image_cost_ms_each"] = 1e3 * res["image_cost_s"] / rec.images if rec.images else None
    res["gl"] = rec.camera.gl_error or "ok"
    res["file_default_MB"] = ipath.stat().st_size / 1e6
    res["verify_default"] = verify(ipath)[0]
    if long_trial:
        long = dataclasses.replace(scenario, time_limit_s=30.0, insertion_depth_m=1.0)  # out of reach: runs to 30 s
        lpath = out / f"{scenario.name}-30s-default.rrd"
        t = time.perf_counter()
        r = run_trial(long, recorder=TrialRecorder(lpath, RecordSettings()))
        res["wall_30s_s"] = time.perf_counter() - t
        res["sim_30s_s"] = r.ticks * scenario.tick_s
        res["status_30s"] = r.status
        res["file_30s_MB"] = lpath.stat().st_size / 1e6
        res["file_30s_ok"] = res["file_30s_MB"] < MAX_MB_30S
        res["verify_30s"] = verify(lpath)[0]
    return res


def main(args: argparse.Namespace) -> int:
    from shared_control.checks import check_writable_folder

    check_writable_folder("--out", args.out)  # before any work: the results go there
    os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo is first imported: headless camera images
    from shared_control.errors import ScenarioError
    from shared_control.scenario import load_scenario

    if args.repeats < 1:
        raise ScenarioError(f"--repeats {args.repeats}: expected a whole number >= 1")
    sc = load_scenario(args.scenario)
    out = Path(args.out)
    res = measure(sc, out, args.repeats, not args.no_30s)
    if args.breakdown:
        res["breakdown"] = breakdown(sc, out, args.repeats)
    with contextlib.suppress(OSError):  # os.getloadavg is not on every platform
        res["load_average"] = list(os.getloadavg())
    (out / "recording.json").write_text(json.dumps(res, indent=1))
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    print(f"bench recording: {sc.name}, {res['ticks']} ticks ({res['sim_s']:.2f} s simulated), median of {args.repeats}, "
          f"wall clock, load average {', '.join(f'{x:.2f}' for x in res.get('load_average', []))}")
    print(f"  without recording      {res['wall_plain_s']:7.2f} s")
    print(f"  recorded, no images    {res['wall_recorded_s']:7.2f} s   ratio {res['ratio']:.3f} "
          f"({'ok' if res['ratio_ok'] else 'FAIL'}: <= {MAX_RATIO}; CPU time ratio {res['cpu_ratio']:.3f})   "
          f"metrics equal: {res['metrics_equal']}")
    cost = res["image_cost_ms_each"]
    print(f"  default (images)       {res['wall_images_s']:7.2f} s   {res['images']} images, "
          f"{'-' if cost is None else f'{cost:.0f} ms'} each (GL: {res['gl']})")
    print(f"  files: no images {res['file_noimages_MB']:.2f} MB, default {res['file_default_MB']:.2f} MB"
          f" (rerun rrd verify: {'ok' if res['verify_noimages'] and res['verify_default'] else 'FAIL'})")
    if "file_30s_MB" in res:
        print(f"  30 s trial, default    {res['file_30s_MB']:.2f} MB ({'ok' if res['file_30s_ok'] else 'FAIL'}: < {MAX_MB_30S:g} MB; "
              f"{res['sim_30s_s']:.1f} s simulated, {res['status_30s']}, {res['wall_30s_s']:.1f} s wall; "
              f"verify {'ok' if res['verify_30s'] else 'FAIL'})")
    if "breakdown" in res:
        b = res["breakdown"]
        print(f"  where a recorded trial's extra time goes (ms per trial, median of {args.repeats}; main thread "
              f"exclusive of the parts listed below it):")
        print(f"    {'part':44s} {'CPU':>7s} {'wall':>7s}")
        for label, *_ in PARTS:
            print(f"    {label:44s} {b['parts_ms'][f'cpu {label}']:7.1f} {b['parts_ms'][f'wall {label}']:7.1f}")
        print(f"    {'Rerun threads (file writer)':44s} {b['rerun_threads_cpu_ms']:7.1f}")
        print(f"    recorder main thread {b['main_thread_cpu_ms']:.1f} ms CPU (without the derived signals and the "
              f"scenario record) against "
              f"{b['plain_cpu_ms']:.0f} ms of unrecorded trial: ratio {b['ratio_main_thread']:.3f}, "
              f"{b['ratio_all_threads']:.3f} with Rerun's threads")
    return 0 if res["ratio_ok"] and res.get("file_30s_ok", True) else 1
