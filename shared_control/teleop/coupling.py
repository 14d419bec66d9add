"""Bilateral coupling laws between master and slave, 1-DoF along the mapped axis.

Coordinates are the slave's (the master's position already scaled by the mapping, the force sent
back scaled by it on the way to the master). ``force on the master`` is what the motor renders.

- Position-position (PD spring-damper between the sides, symmetric, e.g. Lawrence 1993 "PP";
  Hokayem & Spong 2006 survey)::

      F_slave  = kp (x_m_remote - x_s) + kd (v_m_remote - v_s)
      F_master = -force_gain (kp (x_m - x_s_remote) + kd (v_m - v_s_remote))

- Position-force (the slave tracks the master through its impedance controller, the master
  displays the measured contact force, scaled by the force-feedback gain)::

      F_slave  = kp (x_m_remote - x_s) + kd (v_m_remote - v_s)       (slave impedance control)
      F_master = -force_gain F_env_remote                              (F_env: slave on environment)

These are the 1-DoF model's laws (:mod:`shared_control.teleop.bilateral1d`, ``analyze --simulate``).
The trial against the MuJoCo arm has its own: position-force, position-position, Lawrence's
4-channel (its ``C3`` channel a setpoint offset of the arm's impedance), wave variables and
model-mediated teleoperation, in :mod:`shared_control.teleop.architectures`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from shared_control.errors import InputError

ARCHITECTURES = ("position_position", "position_force", "wave")


def _check(name: str, value: float, *, positive: bool = False) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value)) or value < 0 or (positive and value == 0):
        raise InputError(f"{name}: expected a finite number {'> 0' if positive else '>= 0'}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class _PDSlave:
    """What both couplings share: the slave tracks the remote master with ``kp`` [N/m], ``kd`` [N s/m];
    ``force_gain`` [-] scales what the master displays."""

    kp: float
    kd: float
    force_gain: float = 1.0

    def __post_init__(self) -> None:
        _check("kp", self.kp, positive=True)
        _check("kd", self.kd)
        _check("force_gain", self.force_gain)

    def slave_force(self, x_s: float, v_s: float, x_m_remote: float, v_m_remote: float) -> float:
        """Force on the slave [N] from its PD (impedance) tracking of the delayed master."""
        return self.kp * (x_m_remote - x_s) + self.kd * (v_m_remote - v_s)


@dataclass(frozen=True)
class PositionPosition(_PDSlave):
    """Symmetric PD coupling: ``kp`` [N/m], ``kd`` [N s/m], ``force_gain`` [-] on the master side."""

    def master_force(self, x_m: float, v_m: float, x_s_remote: float, v_s_remote: float, f_env_remote: float) -> float:
        """Force on the master [N] (``f_env_remote`` unused: the spring carries the contact)."""
        return -self.force_gain * (self.kp * (x_m - x_s_remote) + self.kd * (v_m - v_s_remote))


@dataclass(frozen=True)
class PositionForce(_PDSlave):
    """Slave impedance tracking (``kp``, ``kd``) and force feedback ``-force_gain F_env``."""

    def master_force(self, x_m: float, v_m: float, x_s_remote: float, v_s_remote: float, f_env_remote: float) -> float:
        """Force on the master [N]: the slave's measured contact force, sign reversed and scaled."""
        return -self.force_gain * f_env_remote
