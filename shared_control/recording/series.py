"""The time-series entities of a trial recording: which signal goes where, under which names.

Each :data:`SERIES` entry is ``(entity, unit, names, values)``: ``values(A, rows, ctx)`` returns
the ``(len(rows), len(names))`` array from the trial's signal arrays ``A``
(:data:`shared_control.trial_loop.SIGNALS`) at the tick indices ``rows``. Entities sit under
``/signals/<panel>/``, one panel per time-series view of the default blueprint
(:mod:`~shared_control.recording.blueprint`). All are sent with ``send_columns`` (one call per
entity and block) on the ``sim_time`` timeline (trial time, tick 0 = 0 s).

Sampling: the ``signal`` entries at every ``signal``-period tick; the ``estimate`` entries at the
same ticks once the estimator has produced its first output (the held covariance is finite); the
``vision`` entries at the camera frames only (``vision[:, 0] == 1``); the ``passivity`` entries only
when the scenario's coupling runs TDPA.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shared_control.metrics import hidden_force

Array = NDArray[np.float64]
XYZ = ("x", "y", "z")
SIX = ("x", "y", "z", "rx", "ry", "rz")


@dataclass(frozen=True)
class Context:
    """Per-trial constants the values need: force scale, 1-DoF or 6-DoF, guidance tolerance."""

    force_scale: float
    one_dof: bool
    tolerance: Array
    tdpa: bool


@dataclass(frozen=True)
class Series:
    entity: str
    unit: str
    names: tuple[str, ...]
    values: Callable[[dict, Array, Context], Array]
    sample: str = "signal"  # "signal", "estimate", "vision", "passivity", "six_dof"
    points: bool = False    # drawn as points (sparse events) instead of lines
    master: bool = False    # a master signal: the 1-DoF joystick has its first column only


def _col(key: str, sl: slice | None = None) -> Callable:
    def f(A: dict, rows: Array, ctx: Context) -> Array:
        a = A[key][rows]
        a = a.reshape(len(rows), -1)
        return a if sl is None else a[:, sl]
    return f


def _hidden(A: dict, rows: Array, ctx: Context) -> Array:
    fe = A["f_env"][rows]
    h = hidden_force(fe, A["f_felt"][rows], A["contact"][rows], ctx.force_scale)
    return np.stack([h, ctx.force_scale * np.linalg.norm(fe, axis=1)], axis=1)


def _sd(sl: slice) -> Callable:
    def f(A: dict, rows: Array, ctx: Context) -> Array:
        C = A["cov"][rows]
        return np.sqrt(np.maximum(np.diagonal(C, axis1=1, axis2=2)[:, sl], 0.0))
    return f


def _precision(A: dict, rows: Array, ctx: Context) -> Array:
    from shared_control.recording.uncertainty import precision_fraction

    return precision_fraction(A["cov"][rows], ctx.tolerance)[:, None]


def _norms(A: dict, rows: Array, ctx: Context) -> Array:
    e = A["est_err"][rows]
    return np.stack([np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)], axis=1)


SERIES: tuple[Series, ...] = (
    Series("signals/motion/peg_position", "m", XYZ, _col("p_peg")),
    Series("signals/motion/insertion_depth", "m", ("depth",), _col("depth_m")),
    Series("signals/motion/master_position", "m", XYZ, _col("p_master"), master=True),
    Series("signals/motion/master_velocity", "m/s", XYZ, _col("v_master"), master=True),
    Series("signals/motion/master_rotation", "rad", ("log R x", "log R y", "log R z"), _col("r_master"), "six_dof"),
    Series("signals/forces/environment", "N", XYZ, _col("f_env")),
    Series("signals/forces/wrist_ft", "N", XYZ, _col("f_ft")),
    Series("signals/forces/guidance_at_peg", "N", XYZ, _col("f_guid_slave", slice(0, 3))),
    Series("signals/forces/felt", "N", XYZ, _col("f_felt")),
    Series("signals/forces/feedback", "N", XYZ, _col("f_fb")),
    Series("signals/forces/guidance", "N", XYZ, _col("f_guid")),
    Series("signals/forces/hand", "N", XYZ, _col("f_hand"), master=True),
    Series("signals/hidden/hidden_force", "N", ("hidden h", "|F_e| = s_f |F_env|"), _hidden),
    Series("signals/hidden/contact", "1", ("contact",), _col("contact")),
    Series("signals/guidance/gain_scale", "1", SIX, _col("gain_scale")),
    Series("signals/guidance/gain_translation", "N/m", XYZ, _col("gain_diag", slice(0, 3))),
    Series("signals/guidance/gain_rotation", "Nm/rad", XYZ, _col("gain_diag", slice(3, 6))),
    Series("signals/guidance/slave_stiffness_translation", "N/m", XYZ, _col("stiffness", slice(0, 3))),
    Series("signals/estimate/sd_translation", "m", XYZ, _sd(slice(0, 3)), "estimate"),
    Series("signals/estimate/sd_rotation", "rad", XYZ, _sd(slice(3, 6)), "estimate"),
    Series("signals/estimate/precision_fraction", "1", ("1 / (1 + lambda_max(W Sigma_p W))",), _precision, "estimate"),
    Series("signals/estimate/error", "m, rad", ("|e translation| m", "|e rotation| rad"), _norms, "estimate"),
    Series("signals/estimate/nees", "1", ("NEES",), _col("nees"), "estimate"),
    Series("signals/estimate/valid", "1", ("valid",), _col("est_valid")),
    Series("signals/vision/matching_score", "1", ("score",), _col("vision", slice(3, 4)), "vision", True),
    Series("signals/vision/found", "1", ("found",), _col("vision", slice(1, 2)), "vision", True),
    Series("signals/vision/dropped", "1", ("dropped",), _col("vision", slice(2, 3)), "vision", True),
    Series("signals/passivity/energy", "J",
           ("master in", "master out", "master dissipated", "slave in"), _col("energy", slice(0, 4)), "passivity"),
    Series("signals/passivity/active", "1", ("TDPA active",), _col("energy", slice(4, 5)), "passivity"),
)


def log_styles(rec, ctx: Context) -> None:
    """Static series names (with units) for every entity of :data:`SERIES`."""
    import rerun as rr

    for s in SERIES:
        if (s.sample == "passivity" and not ctx.tdpa) or (s.sample == "six_dof" and ctx.one_dof):
            continue
        names = s.names[:1] if (ctx.one_dof and s.master) else s.names
        labels = [f"{n} [{s.unit}]" for n in names]
        arch = rr.SeriesPoints(names=labels) if s.points else rr.SeriesLines(names=labels)
        rec.log(s.entity, arch, static=True)


def send_block(rec, A: dict, rows: dict[str, Array], tick_s: float, ctx: Context) -> int:
    """Send every series at its rows (``rows["signal"]``, ``rows["vision"]``); returns the number of calls."""
    import rerun as rr

    calls = 0
    sig = rows["signal"]
    est = sig[np.isfinite(A["cov"][sig, 0, 0])] if len(sig) else sig
    chosen = {"signal": sig, "estimate": est, "vision": rows["vision"], "passivity": sig if ctx.tdpa else sig[:0],
              "six_dof": sig[:0] if ctx.one_dof else sig}
    for s in SERIES:
        r = chosen[s.sample]
        if not len(r):
            continue
        v = s.values(A, r, ctx)
        if s.master and ctx.one_dof:
            v = v[:, :1]
        rec.send_columns(s.entity, indexes=[rr.TimeColumn("sim_time", duration=r * tick_s)],
                         columns=rr.Scalars.columns(scalars=v))
        calls += 1
    return calls
