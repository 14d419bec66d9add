"""The time-series entities of a trial recording: which signal goes where, under which names.

Each :data:`SERIES` entry is one entity under ``/signals/<panel>/`` (one panel per time-series view
of the default blueprint, :mod:`~shared_control.recording.blueprint`) holding several series, each
``Part(label, unit, values, width)``: ``values(A, rows, ctx)`` returns ``(len(rows), width)`` from
the trial's signal arrays ``A`` (:data:`shared_control.trial.signals.SIGNALS`) at the tick indices
``rows``. A few wide entities instead of one per signal: a ``send_columns`` call costs about the
same whatever its width, and there is one call per entity and block (no Rerun call per tick). The
series are named ``<label> <axis> [unit]`` in the legend. Time line ``sim_time`` (trial time).

Sampling: ``signal`` entities at every ``signal``-period tick; ``slow`` ones (the guidance gains,
rate-limited, and the estimate's validity) at the pose rate; ``estimate`` at the pose rate too (the
estimator's output, held between its 100 Hz updates, changes slowly) once the estimator has
produced its first output (the held covariance is finite); ``vision`` at the
camera frames only (``vision[:, 0] == 1``, drawn as points); ``passivity`` only when the coupling
runs TDPA. Master signals of a 1-DoF joystick keep their first column (the joystick coordinate);
its orientation part is absent.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shared_control.metrics import hidden_force
from shared_control.recording.columns import take

Array = NDArray[np.float64]
XYZ = ("x", "y", "z")
SIX = ("x", "y", "z", "rx", "ry", "rz")


@dataclass(frozen=True)
class Context:
    """Per-trial constants the values need: force scale, 1-DoF or 6-DoF, guidance tolerance, TDPA."""

    force_scale: float
    one_dof: bool
    tolerance: Array
    tdpa: bool


@dataclass(frozen=True)
class Part:
    """One signal of an entity: legend ``label`` per axis, ``unit``, the values' function."""

    label: str
    unit: str
    axes: tuple[str, ...]
    values: Callable[[dict, Array, Context], Array]
    master: bool = False    # a master signal: the 1-DoF joystick keeps its first column only
    six_dof: bool = False   # only with a 6-DoF master


@dataclass(frozen=True)
class Series:
    entity: str
    parts: tuple[Part, ...]
    sample: str = "signal"  # "signal", "slow", "estimate", "vision", "passivity"
    points: bool = False    # drawn as points (sparse samples) instead of lines

    def active(self, ctx: Context) -> list[Part]:
        return [p for p in self.parts if not (p.six_dof and ctx.one_dof)]

    def names(self, ctx: Context) -> list[str]:
        out = []
        for p in self.active(ctx):
            axes = p.axes[:1] if (p.master and ctx.one_dof) else p.axes
            out += [f"{p.label} {a} [{p.unit}]".replace("  ", " ") for a in axes]
        return out

    def values(self, A: dict, rows: Array, ctx: Context) -> Array:
        cols = []
        for p in self.active(ctx):
            v = p.values(A, rows, ctx)
            cols.append(v[:, :1] if (p.master and ctx.one_dof) else v)
        return np.concatenate(cols, axis=1)


def _col(key: str, sl: slice | None = None) -> Callable:
    def f(A: dict, rows: Array, ctx: Context) -> Array:
        a = take(A[key], rows).reshape(len(rows), -1)
        return a if sl is None else a[:, sl]
    return f


def _hidden(A: dict, rows: Array, ctx: Context) -> Array:
    fe = take(A["f_env"], rows)
    return hidden_force(fe, take(A["f_felt"], rows), take(A["contact"], rows), ctx.force_scale)[:, None]


def _scaled_env(A: dict, rows: Array, ctx: Context) -> Array:
    return ctx.force_scale * np.linalg.norm(take(A["f_env"], rows), axis=1)[:, None]


def _sd(sl: slice) -> Callable:
    def f(A: dict, rows: Array, ctx: Context) -> Array:
        return np.sqrt(np.maximum(np.diagonal(take(A["cov"], rows), axis1=1, axis2=2)[:, sl], 0.0))
    return f


def _precision(A: dict, rows: Array, ctx: Context) -> Array:
    from shared_control.recording.uncertainty import precision_fraction

    return precision_fraction(take(A["cov"], rows), ctx.tolerance)[:, None]


def _norm(sl: slice, key: str = "est_err") -> Callable:
    def f(A: dict, rows: Array, ctx: Context) -> Array:
        return np.linalg.norm(take(A[key], rows)[:, sl], axis=1)[:, None]
    return f


SERIES: tuple[Series, ...] = (
    Series("signals/motion/peg", (Part("peg tip", "m", XYZ, _col("p_peg")),
                                  Part("insertion depth", "m", ("",), _col("depth_m")))),
    Series("signals/motion/master", (Part("master position", "m", XYZ, _col("p_master"), master=True),
                                     Part("master velocity", "m/s", XYZ, _col("v_master"), master=True),
                                     Part("master log R", "rad", XYZ, _col("r_master"), six_dof=True))),
    Series("signals/forces/slave", (Part("environment", "N", XYZ, _col("f_env")),
                                    Part("wrist F/T", "N", XYZ, _col("f_ft")),
                                    Part("guidance at peg", "N", XYZ, _col("f_guid_slave", slice(0, 3))))),
    Series("signals/forces/master", (Part("felt", "N", XYZ, _col("f_felt")),
                                     Part("feedback", "N", XYZ, _col("f_fb")),
                                     Part("guidance", "N", XYZ, _col("f_guid")),
                                     Part("hand", "N", XYZ, _col("f_hand"), master=True))),
    Series("signals/hidden/force", (Part("hidden h", "N", ("",), _hidden),
                                    Part("|F_e| = s_f |F_env|", "N", ("",), _scaled_env),
                                    Part("contact", "0/1", ("",), _col("contact")))),
    Series("signals/guidance/gains", (Part("gain scale", "1", SIX, _col("gain_scale")),
                                      Part("gain", "N/m", XYZ, _col("gain_diag", slice(0, 3))),
                                      Part("gain", "Nm/rad", ("rx", "ry", "rz"), _col("gain_diag", slice(3, 6))),
                                      Part("slave stiffness", "N/m", XYZ, _col("stiffness", slice(0, 3)))), "slow"),
    Series("signals/estimate/uncertainty", (Part("sd", "m", XYZ, _sd(slice(0, 3))),
                                            Part("sd", "rad", ("rx", "ry", "rz"), _sd(slice(3, 6))),
                                            Part("precision 1/(1+lambda_max(W Sigma_p W))", "1", ("",), _precision),
                                            Part("|error| translation", "m", ("",), _norm(slice(0, 3))),
                                            Part("|error| rotation", "rad", ("",), _norm(slice(3, 6))),
                                            Part("NEES", "1", ("",), _col("nees"))), "estimate"),
    Series("signals/estimate/valid", (Part("estimate valid", "0/1", ("",), _col("est_valid")),), "slow"),
    Series("signals/vision/frames", (Part("matching score", "1", ("",), _col("vision", slice(3, 4))),
                                     Part("found", "0/1", ("",), _col("vision", slice(1, 2))),
                                     Part("dropped", "0/1", ("",), _col("vision", slice(2, 3)))), "vision", True),
    Series("signals/passivity/energy", (Part("master port in", "J", ("",), _col("energy", slice(0, 1))),
                                        Part("master port out", "J", ("",), _col("energy", slice(1, 2))),
                                        Part("master dissipated", "J", ("",), _col("energy", slice(2, 3))),
                                        Part("slave port in", "J", ("",), _col("energy", slice(3, 4))),
                                        Part("TDPA active", "0/1", ("",), _col("energy", slice(4, 5)))), "passivity"),
    Series("signals/passivity/slave", (Part("slave port out", "J", ("",), _col("energy_slave", slice(0, 1))),
                                       Part("slave dissipated", "J", ("",), _col("energy_slave", slice(1, 2))),
                                       Part("slave controller active", "0/1", ("",), _col("energy_slave", slice(2, 3)))),
           "passivity"),
    Series("signals/passivity/drift", (Part("|setpoint drift|", "m", ("",), _norm(slice(0, 3), "drift")),),
           "passivity"),
)


def series_for(ctx: Context) -> list[Series]:
    """The entries recorded for a trial (``passivity`` only with TDPA)."""
    return [s for s in SERIES if s.sample != "passivity" or ctx.tdpa]


def log_styles(rec, ctx: Context) -> None:
    """Static series names (with units) for every entity recorded."""
    import rerun as rr

    from shared_control.recording.columns import log_static, static_items

    def build() -> list[tuple[str, object]]:
        return [(s.entity, rr.SeriesPoints(names=s.names(ctx)) if s.points else rr.SeriesLines(names=s.names(ctx)))
                for s in series_for(ctx)]

    for entity, comps in static_items(("series", ctx.one_dof, ctx.tdpa), build):  # names depend on these only
        log_static(rec, entity, comps)


def send_block(rec, A: dict, rows: dict[str, Array], tick_s: float, ctx: Context) -> int:
    """Send every entity at its rows (``rows["signal"]``, ``rows["pose"]``, ``rows["vision"]``); returns the calls made."""
    import rerun as rr

    from shared_control.recording.columns import column, send, timeline

    calls = 0
    timelines: dict[str, object] = {}  # one per sampling (the passivity entities at the signals' rows)
    sig = rows["signal"]
    pose = rows["pose"]
    est = pose[np.isfinite(A["cov"][:, 0, 0][pose])] if len(pose) else pose
    chosen = {"signal": sig, "slow": pose, "estimate": est, "vision": rows["vision"], "passivity": sig}
    for s in series_for(ctx):
        r = chosen[s.sample]
        if not len(r):
            continue
        v = s.values(A, r, ctx)
        key = "signal" if s.sample == "passivity" else s.sample
        if key not in timelines:
            timelines[key] = timeline(r * tick_s)
        send(rec, s.entity, timelines[key], [column(rr.Scalars, "scalars", v, v.shape[1])])
        calls += 1
    return calls
