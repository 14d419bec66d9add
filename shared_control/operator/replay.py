"""The replay operator: drives the master from a recorded trajectory file (a real device's log).

File format (CSV; ``#`` lines are comments; the first other line names the columns, each with its
unit; one row per sample)::

    # any comment lines, e.g. the device, the date, the sampling rate
    t_s,x_m,fx_N
    0.000,0.0000,0.0
    0.010,0.0001,0.0

Columns (case-sensitive; the unit suffix is part of the name):

- time ``t_s`` or ``t_ms``: from the start of the recording, >= 0, strictly increasing;
- 1-DoF: ``x_m`` or ``x_mm`` the joystick coordinate, optional ``fx_N`` a feed-forward hand force;
- 6-DoF: ``x y z`` (``_m`` or ``_mm``) the handle position, ``rx ry rz`` (``_rad`` or ``_deg``) its
  rotation vector ``log(R)`` in the master base frame; optional ``fx fy fz`` (``_N``) and
  ``tx ty tz`` (``_Nm``) a feed-forward wrench, all three of a group or none.

The profile's ``[replay]`` table: ``file`` (relative to the profile), ``origin = "start"`` (the
recording is moved so its first pose is where the handle is at the first tick; the default) or
``"absolute"`` (the recorded coordinates are the master's). With ``"start"`` a 6-DoF recording's
positions are translated by ``p_handle0 - p_rec0`` and its orientations turned by
``R_handle0 R_rec0^T`` (left), so the first recorded pose is the handle's. The columns are interpolated linearly
onto the loop's ticks at :meth:`ReplayOperator.reset` (rotation vectors component-wise: exact for a
fixed axis, close for logs sampled at 100 Hz or more); the hand is the arm's spring-damper
(:mod:`shared_control.operator.arm`) about the recorded pose moving at its recorded rate, plus the
recorded force. After the last sample it holds the last pose and ``done`` is true
(``status = "replay_end"``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from shared_control.errors import InputError, ScenarioError
from shared_control.operator.protocol import OperatorContext, OperatorObservation
from shared_control.teleop.masters import Hand, Hand6
from shared_control.uncertainty import se3

ORIGINS = ("start", "absolute")
_SCALE = {"s": 1.0, "ms": 1e-3, "m": 1.0, "mm": 1e-3, "rad": 1.0, "deg": math.pi / 180.0, "N": 1.0, "Nm": 1.0}
_UNITS = {"t": ("s", "ms"), "x": ("m", "mm"), "y": ("m", "mm"), "z": ("m", "mm"), "rx": ("rad", "deg"),
          "ry": ("rad", "deg"), "rz": ("rad", "deg"), "fx": ("N",), "fy": ("N",), "fz": ("N",),
          "tx": ("Nm",), "ty": ("Nm",), "tz": ("Nm",)}
_LAYOUTS = {
    "1dof": [("t", "x"), ("t", "x", "fx")],
    "6dof": [("t", "x", "y", "z", "rx", "ry", "rz"), ("t", "x", "y", "z", "rx", "ry", "rz", "fx", "fy", "fz"),
             ("t", "x", "y", "z", "rx", "ry", "rz", "fx", "fy", "fz", "tx", "ty", "tz")],
}


def _allowed_columns() -> str:
    return "; ".join(f"{k}: " + " | ".join(",".join(c) for c in v) for k, v in _LAYOUTS.items())


def read_trajectory(file: Path) -> tuple[str, dict[str, np.ndarray]]:
    """``(kind, columns)`` of a replay CSV in SI (keys ``t x ... fx ...`` without unit suffixes)."""
    try:
        lines = file.read_text().splitlines()
    except FileNotFoundError:
        raise ScenarioError(f"{file}: replay file not found") from None
    except OSError as exc:
        raise ScenarioError(f"{file}: cannot read the replay file ({exc.strerror})") from None
    rows = [(i + 1, ln) for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        raise ScenarioError(f"{file}: no header line (columns, e.g. t_s,x_m); allowed layouts: {_allowed_columns()}")
    hdr_line, hdr = rows[0]
    names, scales = [], []
    for col in (c.strip() for c in hdr.split(",")):
        base, _, unit = col.rpartition("_")
        if base not in _UNITS or unit not in _UNITS[base]:
            allowed = ", ".join(f"{b}_{u}" for b, us in _UNITS.items() for u in us)
            raise ScenarioError(f"{file}: line {hdr_line}: column {col!r} is not known; allowed: {allowed}")
        if base in names:
            raise ScenarioError(f"{file}: line {hdr_line}: column {col!r} appears twice")
        names.append(base)
        scales.append(_SCALE[unit])
    kind = next((k for k, lays in _LAYOUTS.items() for lay in lays if sorted(lay) == sorted(names)), None)
    if kind is None:
        raise ScenarioError(f"{file}: line {hdr_line}: columns {','.join(names)} make no layout; allowed (any order, "
                            f"each with a unit suffix): {_allowed_columns()}")
    data = np.empty((len(rows) - 1, len(names)))
    for r, (ln_no, ln) in enumerate(rows[1:]):
        cells = ln.split(",")
        if len(cells) != len(names):
            raise ScenarioError(f"{file}: line {ln_no}: {len(cells)} values, expected {len(names)} ({','.join(names)})")
        for j, cell in enumerate(cells):
            try:
                v = float(cell)
            except ValueError:
                raise ScenarioError(f"{file}: line {ln_no}, column {names[j]!r}: {cell.strip()!r} is not a number") from None
            if not math.isfinite(v):
                raise ScenarioError(f"{file}: line {ln_no}, column {names[j]!r}: {cell.strip()!r} is not finite")
            data[r, j] = v * scales[j]
    if data.shape[0] < 2:
        raise ScenarioError(f"{file}: {data.shape[0]} samples; a trajectory needs at least 2")
    cols = {n: data[:, j].copy() for j, n in enumerate(names)}
    t = cols["t"]
    if t[0] < 0:
        raise ScenarioError(f"{file}: line {rows[1][0]}, column 't': {float(t[0])!r} s; times start at >= 0")
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if bad.size:
        i = int(bad[0]) + 1
        raise ScenarioError(f"{file}: line {rows[i + 1][0]}, column 't': {float(t[i])!r} s does not exceed the previous "
                            f"{float(t[i - 1])!r} s; times must strictly increase")
    return kind, cols


def write_trajectory(file: Path, t_s: np.ndarray, pose: np.ndarray, comment: str = "") -> Path:
    """Write a replay CSV that :func:`read_trajectory` reads back (mm and deg, 4 decimals).

    ``t_s`` (n,) strictly increasing times [s] from 0; ``pose`` (n, 1) the 1-DoF joystick coordinate
    [m] or (n, 6) the 6-DoF handle position [m] and rotation vector ``log(R)`` [rad] in the master
    base frame. ``comment``: lines written first, each as a ``#`` line.
    """
    t = np.asarray(t_s, dtype=float)
    x = np.asarray(pose, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise InputError(f"t_s: expected shape (n,) with n >= 2, got {t.shape}")
    if x.ndim != 2 or x.shape[0] != t.size or x.shape[1] not in (1, 6):
        raise InputError(f"pose: expected shape ({t.size}, 1) or ({t.size}, 6), got {x.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x))):
        raise InputError("t_s, pose: non-finite values")
    if t[0] < 0 or np.any(np.diff(t) <= 0):
        raise InputError("t_s: times must start at >= 0 and strictly increase")
    if x.shape[1] == 1:
        header, scale = "t_s,x_mm", np.array([1e3])
    else:
        header, scale = "t_s,x_mm,y_mm,z_mm,rx_deg,ry_deg,rz_deg", np.array([1e3] * 3 + [180.0 / math.pi] * 3)
    lines = [f"# {ln}" if ln else "#" for ln in comment.splitlines()]
    lines.append(header)
    vals = x * scale
    lines += [f"{ti:.4f}," + ",".join(f"{v:.4f}" for v in row) for ti, row in zip(t, vals)]
    file = Path(file)
    file.parent.mkdir(parents=True, exist_ok=True)
    file.write_text("\n".join(lines) + "\n")
    return file


def check_replay_section(file: Path, table: Any) -> dict[str, str]:
    """The profile's ``[replay]`` table checked: ``{"file": resolved path, "origin": ...}``."""
    if not isinstance(table, dict):
        raise ScenarioError(f"{file}: missing section [replay] (keys: file, origin)")
    for key in table:
        if key not in ("file", "origin"):
            raise ScenarioError(f"{file}: [replay] {key}: unknown key; allowed: file, origin")
    f = table.get("file")
    if not isinstance(f, str) or not f:
        raise ScenarioError(f"{file}: replay.file = {f!r}: expected the path of a CSV trajectory (relative to the profile)")
    origin = table.get("origin", "start")
    if origin not in ORIGINS:
        raise ScenarioError(f"{file}: replay.origin = {origin!r}; allowed: {', '.join(ORIGINS)}")
    path = (file.parent / f) if not Path(f).is_absolute() else Path(f)
    try:
        read_trajectory(path)  # fail at load time, not in the loop
    except ScenarioError as exc:
        raise ScenarioError(f"{file}: replay.file = {f!r}: {exc}") from None
    return {"file": str(path), "origin": origin}


class ReplayOperator:
    """Replays a recorded master trajectory through the human-arm model; see the module docstring."""

    def __init__(self, draw) -> None:
        self.draw = draw
        self.arm = draw.arm
        self.parameters = draw.as_dict()
        self.file = Path(draw.replay["file"])
        self.origin = draw.replay["origin"]
        self.kind, self.columns = read_trajectory(self.file)
        self.done = False
        self.status = "running"
        self.phase = "replay"
        self.ctx: OperatorContext | None = None

    def reset(self, context: OperatorContext) -> None:
        if not isinstance(context, OperatorContext):
            raise InputError(f"context: expected an OperatorContext, got {type(context).__name__}")
        if context.master_kind != self.kind:
            raise ScenarioError(f"{self.file}: a {self.kind} trajectory cannot drive a {context.master_kind} master "
                                f"(columns {','.join(self.columns)})")
        self.ctx = context
        dt = context.tick_s
        c = self.columns
        t = c["t"]
        n = int(math.floor(t[-1] / dt + 1e-9)) + 1
        tk = np.arange(n) * dt
        names = ["x"] if self.kind == "1dof" else ["x", "y", "z", "rx", "ry", "rz"]
        pos = np.stack([np.interp(tk, t, c[k]) for k in names], axis=1)
        vel = np.zeros_like(pos)
        if n > 1:
            vel[:-1] = np.diff(pos, axis=0) / dt
            vel[-1] = 0.0
        fnames = [k for k in ("fx", "fy", "fz", "tx", "ty", "tz") if k in c]
        force = np.zeros((n, 1 if self.kind == "1dof" else 6))
        for j, k in enumerate(fnames):
            force[:, j] = np.interp(tk, t, c[k])
        self._pos, self._vel, self._force, self.n_ticks = pos, vel, force, n
        self._R = se3.so3_exp(pos[:, 3:]) if self.kind == "6dof" else np.empty((0, 3, 3))  # 1-DoF: no rotation
        self._shift_p = np.zeros(3)
        self._shift_R = np.eye(3)
        self._shift_x = 0.0
        self._anchor, self._Ra = np.zeros(3), np.eye(3)
        self._hf, self._ht = np.zeros(3), np.zeros(3)
        self._started = False
        self.done, self.status = False, "running"

    def act(self, obs: OperatorObservation) -> Hand | Hand6:
        if self.ctx is None:
            raise InputError("act: call reset(context) first")
        k = obs.tick
        if not self._started:
            self._started = True
            if self.origin == "start":
                if self.kind == "1dof":
                    self._shift_x = obs.x_m - self._pos[0, 0]
                else:
                    # recorded pose g -> R_h0 R_g0^T g (rotation), p_h0 + (p - p_g0) (position)
                    self._shift_R[:] = obs.R_master @ self._R[0].T
                    self._shift_p[:] = obs.p_m - self._pos[0, :3]
        if k >= self.n_ticks - 1 and not self.done:
            self.done, self.status = True, "replay_end"
        elif k >= self.ctx.ticks and not self.done:
            self.done, self.status = True, "time_out"
        i = min(k, self.n_ticks - 1)
        moving = 0.0 if self.done else 1.0
        a = self.arm
        if self.kind == "1dof":
            ff = self._force[i, 0] + moving * a.damping_Ns_per_m * self._vel[i, 0]
            return Hand(ff, self._pos[i, 0] + self._shift_x, a.stiffness_N_per_m, a.damping_Ns_per_m)
        np.add(self._pos[i, :3], self._shift_p, out=self._anchor)
        np.matmul(self._shift_R, self._R[i], out=self._Ra)
        np.multiply(self._vel[i, :3], moving * a.damping_Ns_per_m, out=self._hf)
        self._hf += self._force[i, :3]
        self._ht[:] = self._force[i, 3:]
        return Hand6(self._hf, self._ht, self._anchor, self._Ra, a.stiffness_N_per_m, a.damping_Ns_per_m,
                     a.rot_stiffness_Nm_per_rad, a.rot_damping_Nms_per_rad)
