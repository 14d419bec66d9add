"""The default layout of a trial recording (Rerun blueprint), saved into every ``.rrd``.

Left: the 3D scene (tabs "Scene", the remote site under ``/world``, and "Master", the handle under
``/master``), below it the camera view (``/world/camera/image``) and the event log (``/events``).
Right: the time-series panels, one per ``/signals/<panel>`` (:mod:`~shared_control.recording.series`):
motion, forces, hidden force, guidance gains, covariance and precision, vision, passivity energy.
:data:`PANELS` names them; the README's description follows this list.
"""

from __future__ import annotations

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
