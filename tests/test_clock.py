"""The one conversion from seconds and hertz to whole ticks of the clock."""

from __future__ import annotations

import pytest

from shared_control.clock import TICK_S, whole_ticks
from shared_control.errors import InputError, InputTypeError


def test_durations_and_rates_in_whole_ticks():
    assert whole_ticks("x", 0.425) == 425 and whole_ticks("x", 0.0) == 0
    assert whole_ticks("x", 0.003, 0.0005) == 6
    assert whole_ticks("r", 100, unit="Hz") == 10 and whole_ticks("r", 1000.0, unit="Hz") == 1
    assert whole_ticks("r", 250, 0.0005, unit="Hz") == 8
    assert TICK_S == 1e-3


def test_nearest_whole_tick_for_free_times():
    assert whole_ticks("t", 30.0004, exact=False) == 30000
    assert whole_ticks("t", 0.0025, exact=False) == 2  # half to even
    assert whole_ticks("t", 0.0001, exact=False) == 0
    assert whole_ticks("t", 0.0001, allow_zero=False, exact=False) == 1
    assert whole_ticks("r", 15, unit="Hz", exact=False) == 67


@pytest.mark.parametrize("args, kw, exc, msg", [
    (("k", 0.0025), {}, InputError, r"^k: 0.0025 s is not a whole number of ticks of 0.001 s \(2.5 ticks\); "
                                    r"use a multiple of the tick, e.g. 0.002 s$"),
    (("k", 0.0), {"allow_zero": False}, InputError, r"^k: expected at least one tick \(0.001 s\), got 0.0 s$"),
    (("k", -1.0), {}, InputError, r"^k: expected a finite number of seconds >= 0, got -1.0$"),
    (("k", float("nan")), {"exact": False}, InputError, r"^k: expected a finite number of seconds >= 0, got nan$"),
    (("k", "1"), {}, InputError, r"^k: expected a finite number of seconds >= 0, got '1'$"),
    (("r", 300), {"unit": "Hz"}, InputError, r"^r: 300 Hz is 3.333 ticks of the 1000 Hz clock, not a whole number; "
                                            r"the nearest whole periods are 3 ticks \(333.3 Hz\) and 4 ticks \(250 Hz\)$"),
    (("r", 2000), {"unit": "Hz"}, InputError, r"^r: expected a rate in \(0, 1000\] Hz, got 2000$"),
    (("r", 0), {"unit": "Hz", "exact": False}, InputError, r"^r: expected a rate in \(0, 1000\] Hz, got 0$"),
    (("r", "fast"), {"unit": "Hz"}, InputTypeError, r"^r: expected a rate in Hz \(a number\), got 'fast'$"),
    (("r", 1.0), {"unit": "min"}, InputError, r"^unit: expected 's' or 'Hz', got 'min'$"),
])
def test_refusals_name_the_setting_the_value_and_what_is_allowed(args, kw, exc, msg):
    with pytest.raises(exc, match=msg):
        whole_ticks(*args, **kw)
