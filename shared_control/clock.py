"""The one clock: integer ticks of 1 kHz. No floating-point time accumulates anywhere.

A block running at ``rate_hz`` runs every ``whole_ticks(name, rate_hz, unit="Hz")`` ticks; a delay or
period of ``seconds`` lasts ``whole_ticks(name, seconds)`` ticks. Both must be whole numbers of
ticks, checked once when the block is built. :func:`whole_ticks` is the one conversion from
seconds or hertz to ticks: every block, configuration and metric converts through it.
"""

from __future__ import annotations

import math

from shared_control.errors import InputError, InputTypeError

#: Ticks per second of the shared clock.
CLOCK_HZ = 1000
#: Its tick [s].
TICK_S = 1.0 / CLOCK_HZ
#: Relative tolerance for "a whole number of ticks" (round-off of the decimal value given).
TICK_RTOL = 1e-9


def whole_ticks(name: str, value: float, tick_s: float = TICK_S, *, unit: str = "s", allow_zero: bool = True,
                exact: bool = True) -> int:
    """Ticks of ``tick_s`` in a duration or in the period of a rate.

    Parameters
    ----------
    name : str
        The setting's name, for the error message (``"channel.forward.delay_s"``).
    value : float
        A duration [s] (``unit="s"``: ``n = value / tick_s``) or a rate [Hz] (``unit="Hz"``:
        ``n = 1 / (value tick_s)``, the period).
    tick_s : float
        The tick [s] (default the 1 kHz clock's).
    unit : {"s", "Hz"}
    allow_zero : bool
        Durations only: False asks for at least one tick.
    exact : bool
        True: ``n`` must be a whole number within :data:`TICK_RTOL` (relative, at least one tick
        absolute). False: the nearest whole number (half to even), for times given freely (a time
        limit, a camera move); with ``allow_zero`` False, at least one.

    Returns
    -------
    int
        The number of ticks.

    Raises
    ------
    InputError
        Naming ``name``, the value and what is allowed: a duration not a finite number >= 0, a rate
        outside ``(0, 1 / tick_s]`` Hz, a value that is not a whole number of ticks (with the nearest
        whole ones), or zero ticks where one is needed. :class:`InputTypeError` for a rate that is
        not a number.
    """
    if unit == "Hz":
        clock = 1.0 / tick_s
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputTypeError(f"{name}: expected a rate in Hz (a number), got {value!r}")
        r = float(value)
        if not math.isfinite(r) or r <= 0.0 or r > clock:
            raise InputError(f"{name}: expected a rate in (0, {clock:g}] Hz, got {value!r}")
        n = clock / r
        k = round(n)
        if exact and abs(n - k) > TICK_RTOL * n:
            lo, hi = math.floor(n), math.ceil(n)
            raise InputError(
                f"{name}: {value:g} Hz is {n:.4g} ticks of the {clock:g} Hz clock, not a whole number; "
                f"the nearest whole periods are {lo} ticks ({clock / lo:.4g} Hz) and {hi} ticks ({clock / hi:.4g} Hz)"
            )
        return int(k)
    if unit != "s":
        raise InputError(f"unit: expected 's' or 'Hz', got {unit!r}")
    if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value)) or value < 0:
        raise InputError(f"{name}: expected a finite number of seconds >= 0, got {value!r}")
    n = value / tick_s
    k = round(n)
    if exact and abs(n - k) > TICK_RTOL * max(1.0, abs(n)):
        raise InputError(
            f"{name}: {value!r} s is not a whole number of ticks of {tick_s!r} s "
            f"({n:.6g} ticks); use a multiple of the tick, e.g. {k * tick_s:.6g} s"
        )
    if k == 0 and not allow_zero:
        if exact:
            raise InputError(f"{name}: expected at least one tick ({tick_s!r} s), got {value!r} s")
        return 1
    return int(k)


def seconds(ticks: int, clock_hz: int = CLOCK_HZ) -> float:
    """``ticks / clock_hz`` [s], computed from the integer count each time."""
    return ticks / clock_hz
