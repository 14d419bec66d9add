"""One direction of the communication channel between master and slave, in the 1 kHz loop.

A sender publishes a sample every ``period_ticks`` ticks (its own rate). Each packet is delayed by
``delay_ticks`` plus a jitter drawn uniformly from ``0 .. jitter_ticks`` (whole ticks), and may be
lost: losses follow a Gilbert-Elliott two-state Markov chain (Gilbert 1960, Elliott 1963), stepped
once per packet::

    good -> bad with probability p_good_to_bad,  bad -> good with probability p_bad_to_good,
    a packet is lost with probability loss_good in the good state and loss_bad in the bad state.

With ``p_good_to_bad = 0`` the chain stays good and losses are independent (Bernoulli, rate
``loss_good``). The stationary loss rate is ``(pi_g loss_good + pi_b loss_bad)`` with
``pi_b = p_gb / (p_gb + p_bg)``, mean burst (bad-state sojourn) ``1 / p_bg`` packets.

The receiver holds the newest sample delivered so far (a packet older than the one held is dropped
on arrival, so jitter never makes the value go back in time). In flight packets sit in a
fixed-size ring buffer indexed by arrival tick (``delay_ticks + jitter_ticks + 1`` slots): a true
transport delay, not a Pade approximation. Delays and periods are given in seconds and must be
whole numbers of ticks, or construction fails naming the value. All random draws come from the
``numpy.random.Generator`` passed in (drawn in blocks, so the same seed gives the same losses).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shared_control.clock import whole_ticks
from shared_control.errors import InputError
from shared_control.teleop import _kernels as K


@dataclass(frozen=True)
class ChannelConfig:
    """One direction of the channel. Times in seconds, probabilities in [0, 1].

    Attributes
    ----------
    delay_s : float
        Constant one-way delay [s], a whole number of ticks.
    period_s : float
        Send period [s] (1 / rate), a whole number of ticks, >= one tick.
    jitter_s : float
        Largest extra delay [s] (uniform in whole ticks from 0 to this), a whole number of ticks.
    loss_good, loss_bad, p_good_to_bad, p_bad_to_good : float
        Gilbert-Elliott loss model (see module docstring).
    """

    delay_s: float = 0.0
    period_s: float = 1e-3
    jitter_s: float = 0.0
    loss_good: float = 0.0
    loss_bad: float = 1.0
    p_good_to_bad: float = 0.0
    p_bad_to_good: float = 1.0

    def __post_init__(self) -> None:
        for key in ("loss_good", "loss_bad", "p_good_to_bad", "p_bad_to_good"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise InputError(f"{key}: expected a probability in [0, 1], got {v!r}")
        if self.p_good_to_bad > 0 and self.p_bad_to_good == 0:
            raise InputError("p_bad_to_good: must be > 0 when p_good_to_bad > 0 (else the link dies for good)")

    def loss_rate(self) -> float:
        """Stationary packet-loss probability of the Gilbert-Elliott chain."""
        if self.p_good_to_bad == 0:
            return self.loss_good
        pb = self.p_good_to_bad / (self.p_good_to_bad + self.p_bad_to_good)
        return (1 - pb) * self.loss_good + pb * self.loss_bad


class Channel:
    """One direction of the channel, stepped once per tick (see module docstring).

    Parameters
    ----------
    config : ChannelConfig
    tick_s : float
        The loop's tick [s].
    dim : int
        Length of the sample vector carried by each packet.
    rng : numpy.random.Generator
        Source of jitter and loss draws (uniforms drawn in blocks of 4096).
    initial : array_like, shape (dim,), optional
        Value the receiver holds before the first packet arrives (zeros by default).

    The ring buffer and the loss chain run in the compiled kernels of
    :mod:`shared_control.teleop._kernels`.
    """

    _BLOCK = 4096

    def __init__(self, config: ChannelConfig, tick_s: float, dim: int, rng: np.random.Generator,
                 initial: NDArray[np.float64] | None = None) -> None:
        if not isinstance(rng, np.random.Generator):
            raise InputError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
        self.config = config
        self.tick_s = float(tick_s)
        self.delay_ticks = whole_ticks("delay_s", config.delay_s, tick_s)
        self.period_ticks = whole_ticks("period_s", config.period_s, tick_s, allow_zero=False)
        self.jitter_ticks = whole_ticks("jitter_s", config.jitter_s, tick_s)
        self.dim = int(dim)
        self._rng = rng
        size = self.delay_ticks + self.jitter_ticks + 1
        self._vals = np.zeros((size, self.dim))
        self._sent = np.full(size, -1, dtype=np.int64)  # send tick of the packet in the slot, -1 = empty
        self._held = np.zeros(self.dim) if initial is None else np.array(initial, dtype=float).reshape(self.dim)
        self._I = np.zeros(K.I_LEN, dtype=np.int64)
        self._I[K.I_DELAY], self._I[K.I_PERIOD], self._I[K.I_JITTER], self._I[K.I_SIZE] = (
            self.delay_ticks, self.period_ticks, self.jitter_ticks, size)
        self._I[K.I_HELD] = -1
        self._F = np.array([config.loss_good, config.loss_bad, config.p_good_to_bad, config.p_bad_to_good])
        self._u = rng.random(self._BLOCK)

    def _refill(self) -> None:
        if self._I[K.I_UI] > self._BLOCK - 4:
            self._rng.random(out=self._u)  # in place (the same draws as random(BLOCK)): callers may hold a view
            self._I[K.I_UI] = 0

    def push(self, tick: int, value: NDArray[np.float64]) -> None:
        """Offer this tick's sample (shape (dim,)); it is sent only on ticks that are multiples of the period."""
        self._refill()
        K.channel_push(tick, np.asarray(value, dtype=np.float64), self._vals, self._sent, self._I, self._F, self._u)

    def pull(self, tick: int) -> NDArray[np.float64]:
        """The newest sample delivered by ``tick`` (held), shape (dim,), a fresh copy. Call once per
        tick, after push."""
        K.channel_pull(tick, self._vals, self._sent, self._I, self._held)
        return self._held.copy()

    def transfer(self, tick: int, value: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`push` then :meth:`pull` at the same tick, in one compiled call (a fresh copy)."""
        self._refill()
        K.channel_transfer(tick, np.asarray(value, dtype=np.float64), self._vals, self._sent, self._I, self._F,
                           self._u, self._held)
        return self._held.copy()

    @property
    def sent(self) -> int:
        return int(self._I[K.I_SENT])

    @property
    def lost(self) -> int:
        return int(self._I[K.I_LOST])

    @property
    def delivered(self) -> int:
        return int(self._I[K.I_DELIV])

    @property
    def held_send_tick(self) -> int:
        """Send tick of the sample held now (-1 before the first arrival)."""
        return int(self._I[K.I_HELD])
