"""Mapping between the master's motion and the slave's setpoint, and the slave's wrench back.

6-DoF (:class:`Mapping6`): the master's displacement from where the clutch was last engaged,
rotated into the task frame by ``R_task_master`` (frame alignment) and scaled by
``position_scale``, is added to the slave's pose at that moment; rotations are mapped one to one
(rotated into the task frame, not scaled)::

    p_task = p_task0 + s_p R_tm (p_m - p_m0)
    R_task = (R_tm R_m R_m0^T R_tm^T) R_task0

Clutching (indexing): while the clutch is released the slave setpoint is frozen and the master
can move freely; on re-engagement the reference pair (master pose, slave pose) is taken anew, so
the operator re-centres the handle without moving the slave. The wrench sent back is
``F_m = s_f R_tm^T F_task``, ``tau_m = s_t R_tm^T tau_task`` (zero while declutched).

1-DoF (:class:`Mapping1`): the joystick's coordinate moves the slave along the insertion axis
``axis_task`` (unit, task frame) from a reference pose that another part (guidance) provides and
updates; the slave's controller holds the other five DoF around that reference::

    p_task = p_ref + s_p (x_m - x_m0) axis_task,  R_task = R_ref;   F_m = s_f axis_task . F_task
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared_control.checks import as_float_array, as_positive
from shared_control.errors import InputError
from shared_control.record import RecordBlock
from shared_control.teleop import _kernels as K

Array = NDArray[np.float64]


def _rotation(name: str, R: ArrayLike) -> Array:
    M = as_float_array(name, R, (3, 3))
    if np.abs(M.T @ M - np.eye(3)).max() > 1e-6 or abs(np.linalg.det(M) - 1) > 1e-6:
        raise InputError(f"{name}: expected a rotation matrix (orthonormal, det +1)")
    return M


class Mapping6(RecordBlock):
    """Master (6-DoF) to slave setpoint mapping with scaling, frame alignment and a clutch.

    State in one record (``MAP6`` of :mod:`shared_control.teleop._kernels`), so the haptic loop's
    compiled tick uses the same mapping.
    """

    DTYPE = K.MAP6

    def __init__(self, position_scale: float, force_scale: float, torque_scale: float | None = None,
                 R_task_master: ArrayLike | None = None) -> None:
        self.position_scale = as_positive("position_scale", position_scale)
        self.force_scale = as_positive("force_scale", force_scale, allow_zero=True)
        self.torque_scale = self.force_scale if torque_scale is None else as_positive("torque_scale", torque_scale, allow_zero=True)
        R_tm = np.eye(3) if R_task_master is None else _rotation("R_task_master", R_task_master)
        self._new_record()
        a = self.rec
        a["R_m0"] = a["R_t0"] = a["R_t"] = np.eye(3)
        a["R_tm"] = R_tm
        a["sp"], a["sf"], a["st"] = self.position_scale, self.force_scale, self.torque_scale

    @property
    def R_tm(self) -> Array:
        return self.rec["R_tm"].copy()

    @property
    def engaged(self) -> bool:
        return bool(self.rec["engaged"])

    def engage(self, p_master: ArrayLike, R_master: ArrayLike, p_task: ArrayLike, R_task: ArrayLike) -> None:
        """Clutch in: take the current master pose and slave setpoint as the new reference pair."""
        a = self.rec
        a["p_m0"] = as_float_array("p_master", p_master, (3,))
        a["R_m0"] = _rotation("R_master", R_master)
        a["p_t0"] = a["p_t"] = as_float_array("p_task", p_task, (3,))
        a["R_t0"] = a["R_t"] = _rotation("R_task", R_task)
        a["engaged"] = 1.0

    def release(self) -> None:
        """Clutch out: the setpoint stays where it is until :meth:`engage`."""
        self.rec["engaged"] = 0.0

    def setpoint(self, p_master: Array, R_master: Array) -> tuple[Array, Array]:
        """``(p_task, R_task)`` of the slave for the master pose (frozen while declutched)."""
        K.map6_setpoint(self.rec, np.asarray(p_master, dtype=float), np.asarray(R_master, dtype=float))
        return self.rec["p_t"].copy(), self.rec["R_t"].copy()

    def wrench_to_master(self, force_task: Array, torque_task: Array) -> tuple[Array, Array]:
        """Scaled force (3,) and torque (3,) to display on the master, in the master's base frame:
        ``s_f R_tm^T F_task``, ``s_t R_tm^T tau_task`` (zero while declutched)."""
        if not self.engaged:
            return np.zeros(3), np.zeros(3)
        R_mt = self.rec["R_tm"].T
        return self.force_scale * (R_mt @ force_task), self.torque_scale * (R_mt @ torque_task)


class Mapping1:
    """1-DoF joystick coordinate to the insertion axis, about a reference pose set by guidance."""

    def __init__(self, axis_task: ArrayLike, position_scale: float, force_scale: float, x_master0: float = 0.0) -> None:
        a = as_float_array("axis_task", axis_task, (3,))
        n = float(np.linalg.norm(a))
        if n < 1e-12:
            raise InputError("axis_task: expected a non-zero direction, got [0, 0, 0]")
        self.axis = a / n
        self.axis.setflags(write=False)
        self.position_scale = as_positive("position_scale", position_scale)
        self.force_scale = as_positive("force_scale", force_scale, allow_zero=True)
        self.x_master0 = float(x_master0)
        self.p_ref = np.zeros(3)
        self.R_ref = np.eye(3)

    def set_reference(self, p_ref: ArrayLike, R_ref: ArrayLike) -> None:
        """The pose (task frame) the five other DoF are held around, and the axis's origin."""
        self.p_ref = as_float_array("p_ref", p_ref, (3,))
        self.R_ref = _rotation("R_ref", R_ref)

    def setpoint(self, x_master: float) -> tuple[Array, Array]:
        return self.p_ref + (self.position_scale * (x_master - self.x_master0)) * self.axis, self.R_ref.copy()

    def force_to_master(self, force_task: Array) -> float:
        """Scaled component of the slave's force along the axis [N]."""
        return self.force_scale * float(self.axis @ force_task)
