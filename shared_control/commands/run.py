"""Run one peg-in-hole trial of a scenario and print its metrics (JSON to logs/runs/).

SCENARIO is a scenario TOML file (see shared_control/scenario.py) or the name of one in
scenarios/ (e.g. lab_6dof). --gains overrides the guidance mode, --operator the operator profile
file, --seed the seed. Everything is checked before the trial starts: a malformed scenario or
operator file is reported in one paragraph (file, key, value, what is allowed) with exit code 2
and nothing is written. The trial's status is "success", "timeout", "gave_up" or "failed"
(the physics blew up; the reason is printed); the exit code is 0 for every completed trial.

--record PATH writes the trial's Rerun recording there (default
logs/runs/<scenario>-<gains>-<operator>-seed<N>.rrd under --out, beside the JSON of the same name;
``--record none``: no recording; open it with ``rerun FILE``); --no-images leaves the camera images out
(about 30-50 ms each to render with software OpenGL).
The JSON record then names the recording under ``"recording"``.

--export-replay FILE writes the master's trajectory as a replay CSV (shared_control/operator/replay.py,
sampled at --export-rate, held for one more second at the end), so a trial can be replayed by a
profile with ``strategy = "replay"``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

COMMAND = "run"
GAINS = ("none", "fixed", "precision", "thesis", "p_within", "arbitration", "poe")  # guidance.policies.POLICIES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario TOML file, or a name in scenarios/")
    parser.add_argument("--gains", metavar="POLICY", help=f"guidance policy NAME[@G][~F], NAME one of {', '.join(GAINS)} "
                        "(G a gain scale, F a covariance inflation; default: the scenario's)")
    parser.add_argument("--operator", metavar="FILE|NAME",
                        help="operator profile TOML, or a name in operators/ (default: the scenario's)")
    parser.add_argument("--seed", type=int, help="seed (default: the scenario's)")
    parser.add_argument("--out", default="logs/runs", help="folder for the JSON record (default: %(default)s)")
    parser.add_argument("--json", action="store_true", help="print the record as JSON instead of a table")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    parser.add_argument("--record", metavar="none|PATH", default=None,
                        help="Rerun recording (.rrd) of the trial (default: <out>/<scenario>-<gains>-<operator>-seed<N>.rrd; "
                        "none: off)")
    parser.add_argument("--no-images", action="store_true", help="record without camera images")
    parser.add_argument("--export-replay", metavar="FILE", help="write the master trajectory as a replay CSV")
    parser.add_argument("--export-rate", type=float, default=100.0, metavar="HZ",
                        help="sampling rate of --export-replay [Hz] (default: %(default)s)")


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return "-" if v is None else str(v)


def scenario_from_args(args: argparse.Namespace):
    """SCENARIO resolved by name or path, with ``--gains`` and ``--seed`` applied (``run``, ``live``);
    a ScenarioError for a negative seed."""
    from shared_control.errors import ScenarioError
    from shared_control.scenario import load_scenario

    sc = load_scenario(args.scenario)
    if args.gains is not None:
        sc = sc.with_gains(args.gains)
    if args.seed is not None:
        if args.seed < 0:
            raise ScenarioError(f"--seed {args.seed}: expected a whole number >= 0")
        sc = sc.with_seed(args.seed)
    return sc


def prepare(args: argparse.Namespace):
    """The resolved scenario and the checked operator file, or a ScenarioError (before any trial)."""
    from shared_control.clock import whole_ticks
    from shared_control.errors import InputError, ScenarioError
    from shared_control.operator.profile import draw_operator

    sc = scenario_from_args(args)
    if args.operator is not None:
        from shared_control.paths import resolve_operator

        p = resolve_operator(args.operator)
        if not p.is_file():
            raise ScenarioError(f"--operator {args.operator}: operator file not found")
        sc = sc.with_operator(p)
    if args.export_replay is not None:
        try:
            whole_ticks("--export-rate", args.export_rate, sc.tick_s, unit="Hz")
        except InputError as exc:
            raise ScenarioError(str(exc)) from None
    record = getattr(args, "record", None)
    if record is not None and record != "none" and not str(record).endswith(".rrd"):
        raise ScenarioError(f"--record {record}: expected 'none' or a path ending in .rrd")
    import numpy as np

    draw_operator(sc.operator_profile, np.random.default_rng(0))  # validates the profile (throwaway draw)
    from shared_control.checks import check_writable_file, check_writable_folder

    check_writable_folder("--out", args.out)  # before the trial: its record goes there
    rrd = recording_path(args, sc)
    if rrd is not None:
        check_writable_file("--record", rrd)
    if args.export_replay is not None:
        check_writable_file("--export-replay", args.export_replay)
    return sc


def run_stem(sc) -> str:
    """``<scenario>-<gains>-<operator>-seed<N>``: the name of a run's JSON record and recording."""
    return f"{sc.name}-{sc.guidance.mode}-{Path(sc.operator_profile).stem}-seed{sc.seed}"


def recording_path(args: argparse.Namespace, sc) -> Path | None:
    """Where ``run`` records the trial: ``--record PATH``, or ``<out>/<run_stem>.rrd``; None for ``none``."""
    record = getattr(args, "record", None)
    if record == "none":
        return None
    if record is not None:
        return Path(record)
    return Path(args.out) / f"{run_stem(sc)}.rrd"


def main(args: argparse.Namespace) -> int:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo is first imported: headless camera images
    from shared_control.trial import run_trial

    sc = prepare(args)
    show = not args.quiet and not args.json
    if show:
        from shared_control.paths import describe

        print(f"scenario {describe(sc.source)}\noperator {describe(sc.operator_profile)}", file=sys.stderr, flush=True)
        from shared_control import _numba_cache
        from shared_control.study.runner import kernel_kinds, prepare_kernels

        if not _numba_cache.is_warm(list(kernel_kinds([sc]))):  # compile first, saying so and how long
            prepare_kernels([sc], lambda m: print(m, file=sys.stderr, flush=True))

    def progress(f: float) -> None:
        if show:
            print(f"\r{sc.name}: {f * sc.time_limit_s:6.1f} / {sc.time_limit_s:g} s simulated", end="", file=sys.stderr,
                  flush=True)

    rrd = recording_path(args, sc)
    recorder = None
    if rrd is not None:
        from shared_control.recording import RecordSettings, TrialRecorder

        recorder = TrialRecorder(rrd, RecordSettings(images=not getattr(args, "no_images", False)))
    res = run_trial(sc, progress=progress, recorder=recorder)
    if show:
        print(file=sys.stderr)
    rec = res.to_dict()
    if rrd is not None:
        rec["recording"] = str(rrd)
    from shared_control.checks import write_text_or_keep

    path = Path(args.out) / f"{run_stem(sc)}.json"
    path, kept = write_text_or_keep(path, json.dumps(rec, indent=1, sort_keys=False), "--out")
    if kept:
        print(f"shared-control: warning: {kept}", file=sys.stderr)
    if args.json:
        print(json.dumps(rec, indent=1))
        return 0
    print(f"trial {sc.name}: gains {sc.guidance.mode}, operator {Path(sc.operator_profile).stem}, seed {sc.seed}, "
          f"scenario {res.scenario_digest[:12]}")
    print(f"status: {res.status} ({res.reason})")
    width = max(len(k) for k in res.metrics)
    for k, v in res.metrics.items():
        if k == "status":
            continue
        print(f"  {k:<{width}}  {_fmt(v)}")
    sim = res.ticks * sc.tick_s
    print(f"wall time {res.wall_time_s:.2f} s for {sim:.2f} s simulated ({sim / res.wall_time_s:.2f}x real time)")
    print(f"record: {path}")
    if rrd is not None and recorder is not None:
        note = f"; no images: {recorder.camera.gl_error}" if recorder.camera.gl_error else ""
        print(f"recording: {rrd} (open it with: rerun {rrd}){note}")
        for r in recorder.recovered:  # staging files of killed runs in the same folder
            print(f"recovered an interrupted run's recording: {r.path} ({r.note})" if r.path else
                  f"an interrupted run's recording could not be recovered: {r.source} ({r.note})")
    if args.export_replay is not None:
        print(f"replay trajectory: {export_replay(res, sc, Path(args.export_replay), args.export_rate)}")
    return 0


def export_replay(res, sc, file: Path, rate_hz: float) -> Path:
    """The master's trajectory of a finished trial as a replay CSV (held one second at the end)."""
    import numpy as np

    from shared_control.clock import whole_ticks
    from shared_control.operator.replay import write_trajectory

    every = whole_ticks("--export-rate", rate_hz, sc.tick_s, unit="Hz")
    sig = res.signals
    rows = np.arange(0, sig.used, every)
    if sc.master.kind == "1dof":
        pose = sig["p_master"][rows, :1]
    else:
        pose = np.concatenate([sig["p_master"][rows], sig["r_master"][rows]], axis=1)
    t = rows * sc.tick_s
    t = np.append(t, t[-1] + 1.0)
    pose = np.vstack([pose, pose[-1:]])
    comment = (f"shared-control replay trajectory, {'1-DoF joystick' if sc.master.kind == '1dof' else '6-DoF master'} "
               f"(see shared_control/operator/replay.py).\n"
               f"Exported by `shared-control run {sc.name} --gains {sc.guidance.mode} --operator "
               f"{Path(sc.operator_profile).name} --seed {sc.seed} --export-replay ...`: status {res.status}, "
               f"{sig.used * sc.tick_s:.3f} s,\nsampled at {rate_hz:g} Hz, the last pose held for 1 s. Columns: t_s time "
               f"[s]; the master's encoder position [mm]" + ("" if sc.master.kind == "1dof" else
                                                            " and rotation vector log(R) in its base frame [deg]") + ".")
    return write_trajectory(file, t, pose, comment)
