"""A fixed delay line of vectors: the operator's reaction time on what it feels and sees.

``push(x)`` at tick ``k`` stores ``x``; ``out`` then holds what was pushed at tick ``k - n`` (the
first value pushed until ``n`` pushes have been made). Preallocated ring buffer: no allocation per
tick. A voluntary correction to a felt force step comes after the short- and long-latency
stretch reflexes (about 30 and 50-100 ms; Hammond 1956, J. Physiol. 132) at roughly 150-250 ms,
the band the operator profile allows for ``reaction_time_s``; where in it an operator lies is an
estimate.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from shared_control.errors import InputError


class DelayLine:
    """``n`` ticks of delay for a ``width``-vector (``n = 0``: no delay)."""

    def __init__(self, n_ticks: int, width: int) -> None:
        if not (isinstance(n_ticks, int) and n_ticks >= 0):
            raise InputError(f"n_ticks: expected an integer >= 0, got {n_ticks!r}")
        if not (isinstance(width, int) and width >= 1):
            raise InputError(f"width: expected an integer >= 1, got {width!r}")
        self.n = n_ticks
        self._buf = np.zeros((n_ticks + 1, width))
        self._i = 0
        self._count = 0
        self.out = self._buf[0]  #: the delayed vector (a view; valid until the next push)

    def reset(self) -> None:
        self._buf[:] = 0.0
        self._i = 0
        self._count = 0
        self.out = self._buf[0]

    def push(self, x: NDArray[np.float64] | float) -> NDArray[np.float64]:
        """Store ``x`` for this tick and return the value of ``n`` ticks ago."""
        size = self.n + 1
        if self._count == 0:
            self._buf[:] = x  # before n pushes the output is the first value
        else:
            self._buf[self._i] = x
        self._count += 1
        self.out = self._buf[(self._i + 1) % size]
        self._i = (self._i + 1) % size
        return self.out
