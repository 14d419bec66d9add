"""Exact sampled-data propagation of one mechanical axis over one haptic tick.

A device axis (or a 1-DoF slave) is a mass ``m`` [kg] with viscous damping ``b`` [N s/m] and a
spring ``k`` [N/m] towards an anchor ``x_a`` [m] (the operator's hand, or a contact), driven by a
force ``F`` [N] that the controller holds constant over the tick (zero-order hold)::

    m x'' = F + k (x_a - x) - b x' - f,        f in Fc * Sign(x')       (Coulomb friction)

The linear part is propagated exactly over the tick ``T`` (matrix exponential of the augmented
system, so the sampled-data behaviour that limits a virtual wall, Colgate & Schenkel 1997, is not
hidden by the integrator). Coulomb friction is treated implicitly, as in Moreau's time stepping
(Moreau 1988; Stewart 2000, SIAM Review 42(1)): the friction force over the tick is the one value in
``[-Fc, Fc]`` that either stops the axis exactly (stick) or opposes its end-of-tick velocity (slip).
That is well posed at zero velocity (no ``sign(0)``, no chatter) and static friction equals ``Fc``.
The same scheme is used with the rotation vector of a wrist, one axis at a time. The tick itself is
the compiled :func:`axis_step` (what :meth:`ExactAxis.step` calls), so compiled loops share it.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
from numba import njit

from shared_control.errors import InputError


@njit(cache=True)
def axis_step(pxx, pxv, pvx, pvv, gx, gv, x, v, force, stiffness, anchor, friction):  # pragma: no cover - compiled
    """:meth:`ExactAxis.step` with its coefficients ``(pxx, pxv, pvx, pvv, gx, gv)`` given: the one
    implementation, called by the method and by compiled loops (the same operations in the same order).
    Returns ``(x_next, v_next, friction_force)``."""
    u = force + stiffness * anchor
    v_free = pvx * x + pvv * v + gv * u
    f = 0.0
    if friction > 0.0:
        # Implicit Coulomb friction: f in [-Fc, Fc] with v+ = v_free - gv f and f * v+ >= 0.
        limit = gv * friction
        if abs(v_free) <= limit:
            f = v_free / gv
            return pxx * x + pxv * v + gx * (u - f), 0.0, -f
        f = friction if v_free > 0.0 else -friction
    x_next = pxx * x + pxv * v + gx * (u - f)
    v_next = v_free - gv * f
    return x_next, v_next, -f


class ExactAxis:
    """Tick propagator of ``m x'' = u - k x - b x'`` with ``u`` held over ``T``; cached per (k, b).

    Parameters
    ----------
    mass : float
        Moving mass [kg] (or inertia [kg m^2] for a rotational axis), > 0.
    tick_s : float
        Haptic tick ``T`` [s], > 0.
    """

    __slots__ = ("mass", "tick_s", "_cache")

    def __init__(self, mass: float, tick_s: float) -> None:
        if not (mass > 0.0 and math.isfinite(mass)):
            raise InputError(f"mass: expected a finite number > 0, got {mass!r}")
        if not (tick_s > 0.0 and math.isfinite(tick_s)):
            raise InputError(f"tick_s: expected a finite number > 0, got {tick_s!r}")
        self.mass = float(mass)
        self.tick_s = float(tick_s)
        self._cache: dict[tuple[float, float], tuple[float, ...]] = {}

    def coefficients(self, stiffness: float, damping: float) -> tuple[float, float, float, float, float, float]:
        """``(pxx, pxv, pvx, pvv, gx, gv)``: ``x+ = pxx x + pxv v + gx u``, ``v+ = pvx x + pvv v + gv u``."""
        key = (stiffness, damping)
        c = self._cache.get(key)
        if c is None:
            m, T = self.mass, self.tick_s
            aug = np.zeros((3, 3))
            aug[0, 1] = 1.0
            aug[1, 0] = -stiffness / m
            aug[1, 1] = -damping / m
            aug[1, 2] = 1.0 / m
            E = scipy.linalg.expm(aug * T)
            c = (E[0, 0], E[0, 1], E[1, 0], E[1, 1], E[0, 2], E[1, 2])
            self._cache[key] = c
        return c  # type: ignore[return-value]

    def step(
        self,
        x: float,
        v: float,
        force: float,
        stiffness: float = 0.0,
        damping: float = 0.0,
        anchor: float = 0.0,
        friction: float = 0.0,
    ) -> tuple[float, float, float]:
        """One tick: returns ``(x_next, v_next, friction_force)``; ``friction_force`` acts on the axis.

        ``force`` is the held external force [N], ``stiffness`` and ``damping`` the total spring and
        viscous terms of the plant (device plus hand), ``anchor`` the spring's rest position, and
        ``friction`` the Coulomb level ``Fc`` >= 0.
        """
        pxx, pxv, pvx, pvv, gx, gv = self.coefficients(stiffness, damping)
        return axis_step(pxx, pxv, pvx, pvv, gx, gv, x, v, force, stiffness, anchor, friction)
