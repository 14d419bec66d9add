"""Minimum-jerk point-to-point motion (Flash & Hogan 1985), the shape of a human reach.

From rest at ``x0`` to rest at ``xf`` in ``T`` seconds, with ``tau = t / T`` in [0, 1]::

    x(t) = x0 + (xf - x0) s(tau),   s = 10 tau^3 - 15 tau^4 + 6 tau^5
    v(t) = (xf - x0) s'(tau) / T,   s' = 30 tau^2 - 60 tau^3 + 30 tau^4
    a(t) = (xf - x0) s''(tau) / T^2, s'' = 60 tau - 180 tau^2 + 120 tau^3

The speed is bell shaped and symmetric, its peak ``1.875 |xf - x0| / T`` at ``tau = 1/2`` (Flash &
Hogan 1985, J. Neurosci. 5(7):1688-1703, eq. 2; the minimum of the integrated squared jerk).
A rotation follows the same profile along the geodesic: ``R(t) = R0 exp(s phi)``, ``phi = log(R0^T Rf)``.
"""

from __future__ import annotations

import math

#: Peak speed over mean speed of a minimum-jerk move.
PEAK_OVER_MEAN = 1.875


def min_jerk(tau: float) -> tuple[float, float, float]:
    """``(s, ds/dtau, d2s/dtau2)`` of the minimum-jerk profile, ``tau`` clipped to [0, 1]."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0
    t2 = tau * tau
    return (t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2), 30.0 * t2 * (1.0 - 2.0 * tau + t2),
            60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2))


def duration_s(distance: float, mean_speed: float, minimum_s: float) -> float:
    """The move's duration for a mean speed (``distance / mean_speed``), at least ``minimum_s``."""
    return max(minimum_s, abs(distance) / mean_speed) if mean_speed > 0 else minimum_s


def ticks_for(seconds: float, tick_s: float) -> int:
    """A duration in whole ticks, at least one."""
    return max(1, int(math.ceil(seconds / tick_s - 1e-9)))

