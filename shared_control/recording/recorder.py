"""One trial's Rerun recording, streamed in blocks while the trial runs: :class:`TrialRecorder`.

Use: ``run_trial(scenario, recorder=TrialRecorder(path, RecordSettings()))``. The trial calls
:meth:`TrialRecorder.start` before its loop (the file is opened, the blueprint, the static scene,
the resolved parameters as recording properties are written) and :meth:`TrialRecorder.finish` after
it (the last rows, the end-of-trial events, the metrics and the JSON record as properties, the file
closed with its footer). In between the loop's once-per-simulated-second progress callback hands
the recorder the finished rows; every ``RecordSettings.block_s`` simulated seconds (8 by default)
:meth:`TrialLoop.fill_rows` fills their derived signals and the recorder sends them in columns
(one chunk per entity and block, built from numpy and handed to the stream's native layer,
:mod:`~shared_control.recording.columns`; no Rerun call per tick) and hands them to Rerun's
writer thread without waiting for it (the loop goes on while they are encoded and written; with
``on_flush`` each block is waited for, then reported), so a trial killed mid-way leaves a file
readable up to the last block written (``RrdReader(path).stream()``).
The file is written under a staging name (:func:`~shared_control.recording.salvage.partial_path`,
``<name>.rrd.partial<pid>``) and renamed to ``<name>.rrd`` when :meth:`TrialRecorder.finish` has closed
it, so a final name never holds a file without its footer; :meth:`TrialRecorder.start` first recovers
the staging files that killed trials left in the same folder
(:func:`~shared_control.recording.salvage.recover`: repaired, moved to their final names, listed in
:attr:`TrialRecorder.recovered`).

Contents (entity paths; time line ``sim_time``, the trial's time, tick 0 = 0 s):

- ``/world/bodies/<body>/<kind>``: the geoms of the fixed bodies (deck, arm bases, taskboard; static),
  ``/world/moving/<arm base>/<kind>``: both arms' links, the peg and the camera mount, posed at the
  pose rate (:mod:`~shared_control.recording.scene`); ``/world/camera``: the camera's optical frame;
- ``/world/hole_true`` (static) and ``/world/hole_est`` (the estimate in the world) with
  ``ellipsoids`` (the position ellipsoids, one instance per probability in increasing order, chi-square
  3 dof) and ``cone`` (the axis at the largest probability, 2 dof), coloured by precision
  (:mod:`~shared_control.recording.uncertainty`);
- ``/world/forces``: four arrows at the peg tip (world, :data:`PEG_ARROW_M_PER_N`), in this order
  and labelled so: ``environment`` (taskboard sensor), ``wrist_ft`` (the measured contact force fed
  back), ``guidance`` (the guidance force computed at the remote site) and ``operator`` (the hand's
  force divided by the force scale, task axes);
- ``/master/handle`` (pose) and ``/master/forces`` (four arrows in the master base frame, whose axes
  are the task axes, :data:`MASTER_ARROW_M_PER_N`): ``felt`` (the motor's force on the hand),
  ``feedback`` and ``guidance`` (its two parts), ``operator`` (the hand's force on the handle);
- ``/world/camera/image``: pinhole, images, overlays (:mod:`~shared_control.recording.camera`);
- ``/signals/...`` time series (:mod:`~shared_control.recording.series`), ``/events`` text log
  (:mod:`~shared_control.recording.events`).

Recording properties (``/__properties/<name>``): ``trial`` (scenario name, gains, seed, digest,
operator profile, recording id), ``scenario`` (the resolved scenario flattened to dotted keys, and
its JSON under ``json``), ``settings``; at the end ``result`` (status, reason, ticks, wall time),
``metrics`` (every defined metric; ``None`` ones listed in ``metrics_undefined``) and ``record``
(``TrialResult.to_dict()`` as JSON).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shared_control.clock import whole_ticks
from shared_control.errors import InputTypeError
from shared_control.recording.columns import send_property, take
from shared_control.recording.settings import RecordSettings, sigma_scale

if TYPE_CHECKING:
    import rerun as rr

APPLICATION_ID = "shared-control"
#: Arrow length per newton at the peg [m/N] and at the master handle [m/N].
PEG_ARROW_M_PER_N = 0.004
MASTER_ARROW_M_PER_N = 0.01
#: Length of the axis cone drawn out of the hole [m].
CONE_LENGTH_M = 0.06
_PEG_ARROWS = (("environment", (230, 60, 60)), ("wrist_ft", (240, 150, 40)), ("guidance", (60, 120, 240)),
               ("operator", (60, 200, 90)))
_MASTER_ARROWS = (("felt", (200, 80, 200)), ("feedback", (240, 150, 40)), ("guidance", (60, 120, 240)),
                  ("operator", (60, 200, 90)))


def default_recording_id(scenario, digest: str | None = None) -> str:
    """``<digest[:16]>-<gains>-<seed>`` of a resolved scenario (the ``run`` command's trial id)."""
    return f"{(digest or scenario.digest())[:16]}-{scenario.guidance.mode}-{scenario.seed}"


def _flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        elif isinstance(v, (list, tuple)) and not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            out[key] = json.dumps(v)
        elif isinstance(v, (list, tuple)) and not v:
            continue
        elif v is not None:
            out[key] = v
    return out


def _num(v: Any) -> Any:
    """Numbers as float (booleans and strings as they are): ``AnyValues`` fixes a field's type per process."""
    if isinstance(v, (bool, str)):
        return v
    if isinstance(v, (int, float)):
        return float(v)
    if isinstance(v, (list, tuple)):
        return [_num(x) for x in v]
    return v


def _values(d: dict[str, Any]) -> list:
    """``rerun.AnyValues`` of ``d`` with numbers as floats (:func:`~shared_control.recording.columns.any_values`)."""
    from shared_control.recording.columns import any_values

    return any_values({k: _num(v) for k, v in d.items()})


def _rows(k0: int, k1: int, every: int) -> np.ndarray:
    return np.arange(-(-k0 // every) * every, k1, every, dtype=np.int64)


class TrialRecorder:
    """Streams one trial into a ``.rrd`` file (module docstring).

    Parameters
    ----------
    path : the ``.rrd`` file to write (its folder is created).
    settings : what to record and how often (default :class:`RecordSettings`).
    recording_id : the trial's id (default :func:`default_recording_id` of the scenario).
    on_flush : optional ``callable(rows_flushed: int)`` called after each block is on disk (the loop
        then waits for the writer at each block).
    staging : write under :func:`~shared_control.recording.salvage.partial_path` and rename on
        completion, recovering a killed trial's staging files in the folder first (default); ``False``
        writes ``path`` directly (for callers that stage the file themselves, as a study's
        :class:`~shared_control.study.recordings.RecordPlan` does).
    """

    def __init__(self, path: str | Path, settings: RecordSettings | None = None, *, recording_id: str | None = None,
                 on_flush=None, staging: bool = True) -> None:
        if settings is None:
            settings = RecordSettings()
        if not isinstance(settings, RecordSettings):
            raise InputTypeError(f"settings: expected a RecordSettings, got {type(settings).__name__}")
        if recording_id is not None and (not isinstance(recording_id, str) or not recording_id):
            raise InputTypeError(f"recording_id: expected a non-empty string, got {recording_id!r}")
        self.path = Path(path)
        self.settings = settings
        self.recording_id = recording_id
        self.on_flush = on_flush
        self.staging = bool(staging)
        #: The file being written (the staging name until :meth:`finish` renames it to :attr:`path`).
        self.writing = self.path
        #: Staging files of killed trials recovered by :meth:`start` (:class:`~.salvage.Recovered`).
        self.recovered: list = []
        self.blocks = 0
        self.images = 0
        self._rec: rr.RecordingStream | None = None

    # ------------------------------------------------------------------ start
    def start(self, loop, progress=None):
        """Open the file and write the static part; returns the progress callable for the loop."""
        import rerun as rr
        import rerun_bindings

        from shared_control.recording import series
        from shared_control.recording.blueprint import default_blueprint_storage
        from shared_control.recording.camera import CameraView
        from shared_control.recording.events import EventFinder
        from shared_control.recording.scene import SceneModel

        sc, st = loop.scenario, self.settings
        self._periods = st.periods(loop.tick_s)  # refuses a rate that is not a whole number of ticks, before writing
        once = getattr(loop, "scenario_record", None)  # computed once per trial (the result carries them too)
        d, digest = once() if once is not None else (sc.to_dict(), sc.digest())
        self.recording_id = self.recording_id or default_recording_id(sc, digest)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.staging:
            from shared_control.recording.salvage import partial_path, recover

            self.recovered = recover(self.path.parent)
            self.writing = partial_path(self.path)
        rec = self._rec = rr.RecordingStream(APPLICATION_ID, recording_id=self.recording_id)
        rerun_bindings.save(str(self.writing), default_blueprint=default_blueprint_storage(APPLICATION_ID),
                            recording=rec.to_native(), write_footer=True)  # RecordingStream.save's own call
        rec.send_recording_name(f"{sc.name}-{sc.guidance.mode}-{sc.seed}")
        self._properties(rec, loop, d, digest)
        self.tick_s, self.n = loop.tick_s, loop.signals.n
        tol = np.asarray(sc.guidance.tolerance[:3], dtype=float)
        guided = np.asarray(sc.guidance.stiffness[:3], dtype=float) > 0.0
        if guided.any():  # free directions (no guidance stiffness) do not count, as the gains marginalise them
            tol = np.where(guided, tol, np.inf)
        self.ctx = series.Context(force_scale=float(sc.coupling.force_scale), one_dof=loop.one_dof, tolerance=tol,
                                  tdpa=bool(loop.tdpa))
        self.scene = SceneModel(loop.world.model)
        self.scene.log_static(rec)
        self.camera = CameraView(self.scene, sc.scene.camera, st.image_width_px, st.images, st.jpeg_quality)
        self.camera.log_static(rec)
        self.scales3 = {p: sigma_scale(p, 3) for p in st.probabilities}
        self.scales2 = {p: sigma_scale(p, 2) for p in st.probabilities}
        self.T_world_hole_true = loop.T_world_hole_true.copy()
        self.hole_half_side = 0.5 * sc.scene.taskboard.peg_side_m + sc.scene.taskboard.clearance_m
        self._log_static_estimate(rec)
        series.log_styles(rec, self.ctx)
        self.events = EventFinder(loop.tick_s, bool(loop.tdpa))
        self._k = 0
        self._gl_noted = False
        rec.flush(timeout_sec=0.0)  # the static part to the writer thread, not waited for
        n = loop.signals.n
        every = whole_ticks("RecordSettings.block_s", st.block_s, loop.tick_s, exact=False)

        def on_progress(frac: float) -> None:
            k = int(round(frac * n))
            if k % every == 0:
                self.block(loop, k)
            if progress is not None:
                progress(frac)

        return on_progress

    def _properties(self, rec, loop, d: dict, digest: str) -> None:
        """The recording properties known at the start: ``trial``, ``scenario``, ``settings``."""
        sc = loop.scenario
        send_property(rec, "trial", _values({"scenario": sc.name, "gains": sc.guidance.mode, "seed": int(sc.seed),
                                            "scenario_digest": digest, "operator_profile": str(sc.operator_profile),
                                            "recording_id": self.recording_id, "tick_s": float(loop.tick_s)}))
        from shared_control.recording.columns import static_items

        # the resolved scenario is the same for every trial of its digest: converted once per process and digest
        for name, comps in static_items(("scenario property", digest),
                                        lambda: [("scenario", _values({**_flatten(d), "json": json.dumps(d)}))]):
            send_property(rec, name, comps)
        send_property(rec, "settings", _values(self.settings.to_dict()))

    def _log_static_estimate(self, rec) -> None:
        import rerun as rr

        from shared_control.recording.columns import log_static, static_items
        from shared_control.recording.scene import xyzw
        from shared_control.recording.uncertainty import unit_cone_strips
        from shared_control.uncertainty import se3

        T = self.T_world_hole_true

        def hole_true() -> list[tuple[str, Any]]:  # as rec.log(entity, transform, axes, static=True) logs them
            q = rr.Quaternion(xyzw=xyzw(se3.rotation_to_quaternion(T[:3, :3])))
            return [("world/hole_true", [*rr.Transform3D(translation=T[:3, 3], quaternion=q).as_component_batches(),
                                         *rr.TransformAxes3D(axis_length=0.03).as_component_batches()])]

        for entity, comps in static_items(("hole_true", T.tobytes()), hole_true):  # the same for a scene's trials
            log_static(rec, entity, comps)
        probs = self.settings.probabilities

        def build() -> list[tuple[str, Any]]:
            arrows = [(entity, rr.Arrows3D.from_fields(labels=[a[0] for a in arr], colors=[a[1] for a in arr],
                                                       show_labels=False))
                      for entity, arr in (("world/forces", _PEG_ARROWS), ("master/forces", _MASTER_ARROWS))]
            return [("world/hole_est", rr.TransformAxes3D(axis_length=0.04)),
                    ("world/hole_est/ellipsoids", rr.Ellipsoids3D.from_fields(
                        fill_mode="majorwireframe", labels=[f"position {100 * p:g} %" for p in probs])),
                    ("world/hole_est/cone", rr.LineStrips3D(unit_cone_strips(), radii=0.0004,
                                                            labels=[f"axis {100 * probs[-1]:g} %"])),
                    *arrows,
                    ("master", rr.TransformAxes3D(axis_length=0.05)),
                    ("master/handle", rr.Boxes3D(half_sizes=[0.008, 0.008, 0.03], colors=[(90, 90, 100)],
                                                 fill_mode="solid"))]

        for entity, comps in static_items(("estimate", probs), build):  # the same for every trial
            log_static(rec, entity, comps)

    # ------------------------------------------------------------------ blocks
    def block(self, loop, k1: int) -> None:
        """Send rows ``[last flushed, k1)`` (finished by the loop) and flush."""
        k0 = self._k
        if k1 <= k0:
            return
        from shared_control.recording import series
        from shared_control.recording.events import send_events

        rec, A, dt, P = self._rec, loop.signals.arrays, self.tick_s, self._periods
        assert rec is not None, "block() after start()"
        loop.fill_rows(k0, k1)
        vis = k0 + np.flatnonzero(A["vision"][k0:k1, 0] > 0.5)
        pr = _rows(k0, k1, P["pose"])
        series.send_block(rec, A, {"signal": _rows(k0, k1, P["signal"]), "pose": pr, "vision": vis}, dt, self.ctx)
        T_wc_pose = None
        if len(pr):
            from shared_control.recording.columns import timeline

            tp = timeline(pr * dt)  # the pose rows' times, for the scene and the arrows
            T_wc_pose = self.scene.send_poses(rec, tp, take(A["qpos"], pr))
            self._send_estimate(rec, A, pr, dt)
            self._send_forces(rec, A, pr, tp)
        ir = _rows(k0, k1, P["image"])
        if len(ir):
            at = np.searchsorted(pr, ir)
            if T_wc_pose is not None and np.array_equal(pr[np.minimum(at, len(pr) - 1)], ir):  # image rows among the poses'
                T_wc = T_wc_pose[at]  # the same kinematics of the same joint positions
            else:
                T_wc = self.scene.poses(take(A["qpos"], ir))[1]
            self.images += self.camera.send(rec, ir * dt, take(A["qpos"], ir), T_wc, take(A["T_world_hole_est"], ir),
                                            take(A["cov"], ir), self.T_world_hole_true, self.hole_half_side,
                                            self.scales3, self.ctx.tolerance)
            if self.camera.gl_error and not self._gl_noted:
                from shared_control.recording.events import Event

                self._gl_noted = True
                note = Event(int(ir[0]), "WARN", f"no camera images: no OpenGL backend ({self.camera.gl_error}); "
                                                 "the camera view shows the projected geometry only")
                self.events.events.append(note)
                send_events(rec, [note], dt)
        send_events(rec, self.events.block(A, k0, k1), dt)
        # the block is handed to the writer thread; waited for only when on_flush is to say it is on disk
        if self.on_flush is None:
            rec.flush(timeout_sec=0.0)
        else:
            rec.flush()
        self._k = k1
        self.blocks += 1
        if self.on_flush is not None:
            self.on_flush(k1)

    def _send_estimate(self, rec, A: dict, pr: np.ndarray, dt: float) -> None:
        import rerun as rr

        from shared_control.recording.columns import column, columns, send, timeline
        from shared_control.recording.scene import quat_xyzw
        from shared_control.recording.uncertainty import (
            axis_cone,
            position_ellipsoids,
            precision_colors,
            precision_fraction,
        )

        H, C = take(A["T_world_hole_est"], pr), take(A["cov"], pr)
        ok = np.isfinite(H).all(axis=(1, 2)) & np.isfinite(C).all(axis=(1, 2))
        if not ok.any():
            return
        r, H, C = pr[ok], H[ok], C[ok]
        t = timeline(r * dt)  # one time column for the three entities
        send(rec, "world/hole_est", t, columns(rr.Transform3D, translation=H[:, :3, 3], quaternion=quat_xyzw(H[:, :3, :3])))
        colors = precision_colors(precision_fraction(C, self.ctx.tolerance))
        probs, n = self.settings.probabilities, len(r)
        half, quat = position_ellipsoids(C, np.array([self.scales3[p] for p in probs]))  # one per probability
        half, quat = half.reshape(-1, 3), np.repeat(quat, len(probs), axis=0)
        send(rec, "world/hole_est/ellipsoids", t, columns(
            rr.Ellipsoids3D, len(probs), half_sizes=half, quaternions=quat,
            colors=np.repeat(colors, len(probs), axis=0)))
        ang, roll = axis_cone(C, self.scales2[probs[-1]])
        L = CONE_LENGTH_M
        scale = np.stack([L * np.tan(ang[:, 0]), L * np.tan(ang[:, 1]), np.full(n, L)], axis=1)
        qz = np.stack([np.zeros(n), np.zeros(n), np.sin(roll / 2), np.cos(roll / 2)], axis=1)
        send(rec, "world/hole_est/cone", t, [*columns(rr.Transform3D, quaternion=qz, scale=scale),
                                              column(rr.LineStrips3D, "colors", colors)])

    def _send_forces(self, rec, A: dict, pr: np.ndarray, t) -> None:
        """The arrows and the handle at pose rows ``pr``, sent at ``t`` (their :func:`~.columns.timeline`)."""
        import rerun as rr

        from shared_control.recording.columns import columns, send
        from shared_control.recording.scene import rotvec_xyzw

        n = len(pr)
        sf = self.ctx.force_scale
        f_hand = take(A["f_hand"], pr)
        p_m = take(A["p_master"], pr)
        if self.ctx.one_dof:  # the joystick: its coordinate and force along its axis (task frame)
            f_hand = f_hand[:, :1] * take(A["axis"], pr)
            p_m[:, 1:] = 0.0
        op_slave = f_hand / sf if sf > 0 else np.zeros_like(f_hand)
        peg = (take(A["f_env"], pr), take(A["f_ft"], pr), take(A["f_guid_slave"], pr)[:, :3], op_slave)
        mas = (take(A["f_felt"], pr), take(A["f_fb"], pr), take(A["f_guid"], pr), f_hand)
        for entity, vecs, origin, k in (("world/forces", peg, take(A["p_peg"], pr), PEG_ARROW_M_PER_N),
                                        ("master/forces", mas, p_m, MASTER_ARROW_M_PER_N)):
            v = k * np.stack(vecs, axis=1).reshape(4 * n, 3)  # row i: its four arrows
            o = np.repeat(origin, 4, axis=0)
            send(rec, entity, t, columns(rr.Arrows3D, 4, vectors=v, origins=o))
        q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)) if self.ctx.one_dof else rotvec_xyzw(take(A["r_master"], pr))
        send(rec, "master/handle", t, columns(rr.Transform3D, translation=p_m, quaternion=q))

    # ------------------------------------------------------------------ finish
    def finish(self, loop, result) -> None:
        """The last rows, the end-of-trial events, the metrics and the record as properties; close the file."""
        from shared_control.recording.events import send_events

        rec = self._rec
        assert rec is not None, "finish() after start()"
        self.block(loop, loop.signals.used)
        A = loop.signals.arrays
        send_events(rec, self.events.finish(A, loop.signals.used, loop.success_tick, result.status, result.reason),
                    self.tick_s)
        metrics = result.metrics
        defined = {k: v for k, v in metrics.items() if v is not None}
        for k, v in defined.items():
            if isinstance(v, float) and not math.isfinite(v):  # pragma: no cover - compute_metrics maps these to None
                defined[k] = str(v)
        send_property(rec, "metrics", _values(defined))
        send_property(rec, "metrics_undefined", _values({"names": [k for k, v in metrics.items() if v is None] or [""]}))
        send_property(rec, "result", _values({"status": result.status, "reason": result.reason, "ticks": int(result.ticks),
                                             "wall_time_s": float(result.wall_time_s), "images_sent": int(self.images),
                                             "success_tick": -1 if loop.success_tick is None else int(loop.success_tick)}))
        send_property(rec, "record", _values({"json": json.dumps(result.to_dict())}))
        rec.disconnect()  # flushes what is pending, writes the footer and closes the file
        self._rec = None
        self.scene.release()
        if self.writing != self.path:
            import os

            os.replace(self.writing, self.path)
            self.writing = self.path
