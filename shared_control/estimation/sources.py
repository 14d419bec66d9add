"""Sources: latest-value mailboxes, one per link, that detect bad deliveries.

A module publishes :class:`Sample` s (pose and covariance, the tick at which it was measured, a
sequence number) whenever it has one; the estimator reads the latest at its own rate. Each delivery
is classified (:class:`Flag`):

- ``DUPLICATE``: the same sequence number, or the same stamp, as the latest accepted sample:
  ignored (the latest is kept).
- ``OUT_OF_ORDER``: stamped earlier than the latest accepted sample: rejected (it is older news).
- ``FUTURE``: stamped after the current tick: rejected (clock error upstream).
- ``NOT_FOUND``: the vision module saw no object (matching score 0, or beyond range): the pose
  is not replaced; the source reports ``NOT_FOUND`` until a valid sample arrives, and the age of
  the last valid pose keeps growing.
- A late sample (stamped well before now, but newer than the latest) is accepted; its age is what
  it is, and the estimator flags it ``STALE`` if that exceeds the link's limit.

A source's bookkeeping (stamps, sequence number, not-found condition, pending event bits, counts)
is one int64 row (:data:`STAMP` ...), a row of the estimator's array, so the estimator's compiled
tick reads every source at once; the attributes (``stamp``, ``seq``, ``counts``, ...) read it.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shared_control.errors import InputError
from shared_control.uncertainty.pose import UncertainPose

Array = NDArray[np.float64]


class Flag(enum.IntFlag):
    """Conditions of an estimator output (bit set); ``OK`` is none."""

    OK = 0
    MISSING = 1  # a link has never had a valid sample: no estimate
    STALE = 2  # a link's latest sample is older than its limit
    NOT_FOUND = 4  # the vision module reports the object not found
    OUT_OF_ORDER = 8  # a delivery since the last tick was older than the latest: rejected
    DUPLICATE = 16  # a delivery since the last tick repeated the latest: ignored
    FUTURE = 32  # a delivery since the last tick was stamped in the future: rejected


@dataclass(frozen=True, eq=False)
class Sample:
    """One delivery from a module.

    Parameters
    ----------
    pose : UncertainPose or None
        The measured link ``T_parent_child`` with its covariance; None with ``found=False``.
    stamp : int
        Tick at which the measurement was taken (not when it arrived).
    seq : int
        The module's sequence number (increasing).
    found : bool
        False for "object not found" (score 0 or beyond range).
    """

    pose: UncertainPose | None
    stamp: int
    seq: int
    found: bool = True

    def __post_init__(self) -> None:
        for name in ("stamp", "seq"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise InputError(f"{name}: expected an integer tick count, got {v!r}")
        if self.found and not isinstance(self.pose, UncertainPose):
            raise InputError("pose: a found sample needs an UncertainPose")
        if not self.found and self.pose is not None:
            raise InputError("pose: a not-found sample carries no pose (give pose=None)")


#: Columns of a source's state row (int64): the latest valid pose's stamp, the latest accepted
#: delivery's stamp, its sequence number (each ``NONE`` until the first), the not-found condition
#: (0/1), the event bits since the estimator last read them, then the delivery counts in ``COUNTS``
#: order. The estimator keeps every source's row in one array so its compiled tick reads them all.
STAMP, LAST_STAMP, SEQ, NOT_FOUND, EVENTS, COUNT0 = 0, 1, 2, 3, 4, 5
COUNTS = ("accepted", "duplicate", "out_of_order", "future", "not_found")
STATE_WIDTH = COUNT0 + len(COUNTS)
NONE = np.iinfo(np.int64).min  # "never": no sample yet


def new_state() -> NDArray[np.int64]:
    """A fresh state row (nothing received)."""
    st = np.zeros(STATE_WIDTH, dtype=np.int64)
    st[STAMP] = st[LAST_STAMP] = st[SEQ] = NONE
    return st


def _opt(v: np.int64) -> int | None:
    return None if v == NONE else int(v)


class Source:
    """Latest-value mailbox of one link; classifies each delivery (see the module docstring).

    Holds the latest valid ``(T, cov)`` as plain arrays and its bookkeeping as one int64 row
    (columns ``STAMP`` ...; the attributes below read and write it), so the estimator's tick does a
    fixed amount of compiled work; and the flags of deliveries since the estimator last read them.
    """

    __slots__ = ("name", "parent", "child", "T", "cov", "state")

    def __init__(self, name: str, parent: str, child: str, T_buffer: Array | None = None,
                 cov_buffer: Array | None = None, state_buffer: NDArray[np.int64] | None = None) -> None:
        self.name, self.parent, self.child = name, parent, child
        # the estimator passes views of its own arrays, so a tick reads them without copying
        self.T: Array = np.eye(4) if T_buffer is None else T_buffer
        self.cov: Array = np.zeros((6, 6)) if cov_buffer is None else cov_buffer
        self.state = new_state() if state_buffer is None else state_buffer
        if state_buffer is not None:
            self.state[:] = new_state()

    @property
    def stamp(self) -> int | None:
        """Tick of the latest valid pose (its age is measured from here); None before the first."""
        return _opt(self.state[STAMP])

    @property
    def last_stamp(self) -> int | None:
        """Tick of the latest accepted delivery, valid or not found; None before the first."""
        return _opt(self.state[LAST_STAMP])

    @property
    def seq(self) -> int | None:
        """Sequence number of the latest accepted delivery; None before the first."""
        return _opt(self.state[SEQ])

    @property
    def not_found(self) -> bool:
        """True since a not-found delivery, until the next valid one."""
        return bool(self.state[NOT_FOUND])

    @property
    def events(self) -> int:
        """Bits of :class:`Flag` of rejected deliveries since the estimator last read them."""
        return int(self.state[EVENTS])

    @property
    def counts(self) -> dict[str, int]:
        """Deliveries so far by outcome (a fresh dict)."""
        return {k: int(self.state[COUNT0 + i]) for i, k in enumerate(COUNTS)}

    def publish(self, sample: Sample, now: int) -> Flag:
        """Deliver ``sample`` at tick ``now``; returns how it was classified (``Flag.OK`` = accepted)."""
        if not isinstance(sample, Sample):
            raise InputError(f"sample: expected a Sample, got {type(sample).__name__}")
        if sample.found:
            p = sample.pose
            assert p is not None
            if (p.parent is not None and p.parent != self.parent) or (p.child is not None and p.child != self.child):
                raise InputError(
                    f"sample.pose: source {self.name!r} carries T_{self.parent}_{self.child}, got T_{p.parent}_{p.child}"
                )
        st = self.state
        if sample.stamp > now:
            return self._event(Flag.FUTURE, "future")
        if st[SEQ] != NONE and (sample.seq == st[SEQ] or sample.stamp == st[LAST_STAMP]):
            return self._event(Flag.DUPLICATE, "duplicate")
        if st[LAST_STAMP] != NONE and sample.stamp < st[LAST_STAMP]:
            return self._event(Flag.OUT_OF_ORDER, "out_of_order")
        st[SEQ] = int(sample.seq)
        st[LAST_STAMP] = int(sample.stamp)
        if not sample.found:
            # the last valid pose stays, with its own (old) stamp, and keeps ageing
            st[NOT_FOUND] = 1
            st[COUNT0 + COUNTS.index("not_found")] += 1
            return Flag.NOT_FOUND
        assert sample.pose is not None
        self.T[...] = sample.pose.T
        self.cov[...] = sample.pose.cov
        st[STAMP] = int(sample.stamp)
        st[NOT_FOUND] = 0
        st[COUNT0] += 1
        return Flag.OK

    def _event(self, flag: Flag, key: str) -> Flag:
        self.state[EVENTS] |= int(flag)
        self.state[COUNT0 + COUNTS.index(key)] += 1
        return flag

    def take_events(self) -> Flag:
        """Flags of rejected deliveries since the last call (then cleared)."""
        e = int(self.state[EVENTS])
        self.state[EVENTS] = 0
        return Flag(e)
