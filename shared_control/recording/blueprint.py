"""The default layout of a trial recording (Rerun blueprint), saved into every ``.rrd``.

Left: the 3D scene (tabs "Scene", the remote site under ``/world``, and "Master", the handle under
``/master``), below it the camera view (``/world/camera/image``) and the event log (``/events``).
Right: the time-series panels, one per ``/signals/<panel>`` (:mod:`~shared_control.recording.series`):
motion, forces, hidden force, guidance gains, covariance and precision, vision, passivity energy.
:data:`PANELS` names them; the README's description follows this list.
"""

from __future__ import annotations

from typing import Any

#: (origin, title) of the time-series panels, in the blueprint's order.
PANELS = (
    ("signals/motion", "Master and slave motion"),
    ("signals/forces", "Forces felt and applied"),
    ("signals/hidden", "Hidden force"),
    ("signals/guidance", "Guidance gains"),
    ("signals/estimate", "Covariance and precision"),
    ("signals/vision", "Matching score and vision dropouts"),
    ("signals/passivity", "Passivity energy (TDPA)"),
)


def default_blueprint(root: str = "", title: str | None = None):
    """The blueprint of one trial's recording; ``root`` prefixes every origin (e.g. ``"precision"``).

    Returns a ``rerun.blueprint.Blueprint`` (collapsed selection panel, time panel on ``sim_time``).
    """
    import rerun.blueprint as rrb

    p = f"/{root.strip('/')}/" if root.strip("/") else "/"
    name = f"{title} " if title else ""
    scene = rrb.Tabs(
        rrb.Spatial3DView(origin=f"{p}world", name=f"{name}Scene"),
        rrb.Spatial3DView(origin=f"{p}master", name=f"{name}Master handle"),
    )
    left = rrb.Vertical(
        scene,
        rrb.Horizontal(
            rrb.Spatial2DView(origin=f"{p}world/camera/image", name=f"{name}Camera"),
            rrb.TextLogView(origin=f"{p}events", name=f"{name}Events"),
        ),
        row_shares=[3, 2],
    )
    series = rrb.Grid(*[rrb.TimeSeriesView(origin=f"{p}{o}", name=f"{name}{t}") for o, t in PANELS], grid_columns=2)
    return rrb.Blueprint(rrb.Horizontal(left, series, column_shares=[1, 1]),
                         rrb.SelectionPanel(state="collapsed"), rrb.TimePanel(timeline="sim_time"),
                         collapse_panels=False)


class _Capture:
    """Stands in for the blueprint's stream while the blueprint logs itself: keeps what it logs, converted."""

    def __init__(self) -> None:
        self.items: list[tuple[str, dict, bool]] = []

    def log(self, entity_path: str, entity: Any, *extra: Any, static: bool = False) -> None:
        from shared_control.recording.columns import batches_of, components_of

        self.items.append((entity_path, components_of([b for e in (entity, *extra) for b in batches_of(e)]), static))


#: The default blueprint's messages as one-row columns, converted once per process (:func:`default_blueprint_storage`).
_MESSAGES: list[tuple[str, dict, bool]] | None = None


def default_blueprint_storage(application_id: str):
    """A new in-memory blueprint stream holding :func:`default_blueprint`, for ``save(default_blueprint=...)``.

    What ``rerun.blueprint.api.create_in_memory_blueprint`` makes of ``default_blueprint()`` (a
    blueprint stream at ``blueprint`` sequence 0 and what the blueprint logs into it), with the
    blueprint's messages converted once per process and replayed into each new stream (the layout's
    ids are then the same in every recording of the process), each as the one-row chunk the stream's
    batcher would make of it (static: no time column; else ``blueprint`` 0 and ``log_time`` now, the
    wall clock the stream stamps on a log call), sent directly. Returns its
    ``rerun_bindings.PyMemorySinkStorage``, which a file sink consumes.
    """
    global _MESSAGES
    import time

    import pyarrow as pa
    import rerun_bindings
    from rerun import RecordingStream

    from shared_control.recording.columns import one_row

    if _MESSAGES is None:
        cap = _Capture()
        default_blueprint()._log_to_stream(cap)
        _MESSAGES = [(path, one_row(comps), static) for path, comps, static in cap.items]
    stream = RecordingStream._from_native(rerun_bindings.new_blueprint(
        application_id=application_id, make_default=False, make_thread_default=False, default_enabled=True))
    native = stream.to_native()
    when = {"blueprint": pa.array([0], pa.int64()), "log_time": pa.array([time.time_ns()], pa.timestamp("ns"))}
    for path, rows, static in _MESSAGES:
        rerun_bindings.send_arrow_chunk(path, timelines={} if static else when, components=rows, recording=native)
    return stream.memory_recording().storage


def side_by_side_blueprint(labels: list[str]):
    """Blueprint of a merged recording: one column per label (its scene, camera and main panels), synced in time."""
    import rerun.blueprint as rrb

    cols = []
    for lab in labels:
        p = f"/{lab}/"
        cols.append(rrb.Vertical(
            rrb.Spatial3DView(origin=f"{p}world", name=f"{lab}: scene"),
            rrb.Spatial2DView(origin=f"{p}world/camera/image", name=f"{lab}: camera"),
            rrb.Tabs(*[rrb.TimeSeriesView(origin=f"{p}{o}", name=f"{lab}: {t}") for o, t in PANELS]),
            rrb.TextLogView(origin=f"{p}events", name=f"{lab}: events"),
            row_shares=[3, 2, 3, 1],
        ))
    return rrb.Blueprint(rrb.Horizontal(*cols), rrb.SelectionPanel(state="collapsed"),
                         rrb.TimePanel(timeline="sim_time"))
