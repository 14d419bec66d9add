"""Benchmarks (``shared-control bench``): commands of their own, never part of the test suite.

:class:`StealMeter` reads the CPU time the hypervisor gave to other guests ("steal", the 8th field
of ``/proc/stat``'s ``cpu`` line) over a stretch of work, so a benchmark on a shared virtual
machine can say how much of its machine it really had.
"""

from __future__ import annotations

from pathlib import Path


def _cpu_line() -> list[int] | None:
    try:
        first = Path("/proc/stat").read_text().splitlines()[0].split()
    except (OSError, IndexError):
        return None
    if not first or first[0] != "cpu" or len(first) < 9:
        return None
    return [int(x) for x in first[1:9]]  # user nice system idle iowait irq softirq steal


class StealMeter:
    """``with StealMeter() as s: ...`` then ``s.fraction``: steal / all CPU time in between (``None`` off Linux)."""

    def __enter__(self) -> StealMeter:
        self._a = _cpu_line()
        self.fraction: float | None = None
        return self

    def __exit__(self, *exc) -> None:
        b = _cpu_line()
        if self._a is None or b is None:
            return
        d = [y - x for x, y in zip(self._a, b)]
        total = sum(d)
        self.fraction = d[7] / total if total > 0 else 0.0
