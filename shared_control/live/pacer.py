"""Pacing a loop to the wall clock: :class:`Pacer` (tick ``k`` starts at ``t0 + k tick``) and its lateness.

The wait is hybrid: ``time.sleep`` while more than ``spin_s`` remains (the scheduler's wake-up is
late by tens to hundreds of microseconds), then a spin on ``time.perf_counter_ns`` to the deadline.
A tick that starts late is not skipped (a trial's ticks are its physics): the following ticks start
at once until the schedule is met again, so the real-time factor stays 1 while the lateness shows.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from shared_control.errors import InputError

#: Spin (rather than sleep) over the last this many seconds before a deadline.
SPIN_S = 3e-4


@dataclass(frozen=True)
class Lateness:
    """How late a paced loop's ticks started: mean, 99th percentile, maximum [s], and the missed
    deadlines (ticks that started a whole tick or more after their time), over ``ticks`` ticks; the
    real-time factor is simulated time over wall time from the first tick's start to the last's end."""

    ticks: int
    mean_s: float
    p99_s: float
    max_s: float
    missed: int
    real_time_factor: float

    def to_dict(self) -> dict[str, float | int]:
        return {"ticks": self.ticks, "lateness_mean_s": self.mean_s, "lateness_p99_s": self.p99_s,
                "lateness_max_s": self.max_s, "missed_deadlines": self.missed,
                "real_time_factor": self.real_time_factor}

    def line(self) -> str:
        return (f"real time: factor {self.real_time_factor:.4f}, tick lateness mean {1e6 * self.mean_s:.0f} us, "
                f"p99 {1e6 * self.p99_s:.0f} us, max {1e3 * self.max_s:.2f} ms, {self.missed} of {self.ticks} "
                f"deadlines missed (a tick started >= 1 tick late)")


class Pacer:
    """Starts tick ``k`` at ``t0 + k tick_s`` (``t0``: :meth:`start`) and records each tick's lateness."""

    def __init__(self, tick_s: float, n_ticks: int, spin_s: float = SPIN_S) -> None:
        if not (tick_s > 0 and n_ticks > 0 and spin_s >= 0):
            raise InputError(f"Pacer: expected tick_s > 0, n_ticks > 0, spin_s >= 0; got {tick_s!r}, {n_ticks!r}, "
                             f"{spin_s!r}")
        self.tick_ns = int(round(tick_s * 1e9))
        self.spin_ns = int(spin_s * 1e9)
        self.late_ns = np.zeros(int(n_ticks), dtype=np.int64)
        self.t0_ns: int | None = None
        self.n = 0
        self.t_end_ns = 0
        self.t_stop_ns: int | None = None

    def stop(self) -> None:
        """The loop's end (after its last tick): the wall time of :meth:`summary` ends here."""
        self.t_stop_ns = time.perf_counter_ns()

    def start(self) -> None:
        self.t0_ns = time.perf_counter_ns()

    def wait(self, k: int) -> int:
        """Wait for tick ``k``'s start; returns (and records) its lateness [ns]."""
        if self.t0_ns is None:
            self.start()
        assert self.t0_ns is not None
        due = self.t0_ns + k * self.tick_ns
        clock = time.perf_counter_ns
        now = clock()
        left = due - now
        if left > self.spin_ns:
            time.sleep((left - self.spin_ns) * 1e-9)
        now = clock()
        while now < due:
            now = clock()
        late = now - due
        if k < self.late_ns.size:
            self.late_ns[k] = late
            self.n = max(self.n, k + 1)
        self.t_end_ns = now
        return late

    def summary(self, ticks_run: int | None = None) -> Lateness:
        """The lateness of the ticks waited for; the wall time runs from tick 0's due time to :meth:`stop`
        (without it: to the last tick's start plus one tick)."""
        n = self.n if ticks_run is None else min(self.n, ticks_run)
        if n == 0 or self.t0_ns is None:
            return Lateness(0, 0.0, 0.0, 0.0, 0, 0.0)
        a = self.late_ns[:n].astype(float) * 1e-9
        end = self.t_stop_ns if self.t_stop_ns is not None else self.t_end_ns + self.tick_ns
        wall = (end - self.t0_ns) * 1e-9
        sim = n * self.tick_ns * 1e-9
        return Lateness(n, float(a.mean()), float(np.percentile(a, 99)), float(a.max()),
                        int(np.count_nonzero(self.late_ns[:n] >= self.tick_ns)), sim / wall if wall > 0 else 0.0)
