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
from shared_control.record import RecordBlock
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


class Channel(RecordBlock):
    """One direction of the channel, stepped once per tick (see module docstring).

    Parameters
    ----------
    config : ChannelConfig
    tick_s : float
        The loop's tick [s].
    dim : int
        Length of the sample vector carried by each packet.
    rng : numpy.random.Generator
        Source of jitter and loss draws (uniforms drawn in blocks of :attr:`BLOCK`).
    initial : array_like, shape (dim,), optional
        Value the receiver holds before the first packet arrives (zeros by default).

    The counters and the loss chain's state are one record (``CHANNEL`` of
    :mod:`shared_control.teleop._kernels`); the packets in flight ``ring`` (size, dim), their send
    ticks ``send_ticks`` (size,; -1 empty), the uniforms ``uniforms`` (BLOCK,) and the sample held
    ``held`` (dim,) are the channel's arrays, ``size = delay + jitter + 1`` ticks.
    """

    DTYPE = K.CHANNEL
    #: Uniforms drawn at a time; a compiled loop asks for :meth:`refill` when fewer than 4 are left.
    BLOCK = 4096
    #: Past this index of the uniforms the channel must be refilled before its next packet (a
    #: packet draws at most 3: the loss chain, the loss, the jitter).
    REFILL_AT = BLOCK - 4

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
        self.ring = np.zeros((size, self.dim))
        self.send_ticks = np.full(size, -1, dtype=np.int64)
        self.held = np.zeros(self.dim) if initial is None else np.array(initial, dtype=float).reshape(self.dim)
        self._new_record()
        c = self.rec
        c["delay"], c["period"], c["jitter"], c["size"] = self.delay_ticks, self.period_ticks, self.jitter_ticks, size
        c["held_tick"] = -1
        c["loss_good"], c["loss_bad"] = config.loss_good, config.loss_bad
        c["p_good_to_bad"], c["p_bad_to_good"] = config.p_good_to_bad, config.p_bad_to_good
        self.uniforms = rng.random(self.BLOCK)

    @property
    def needs_refill(self) -> bool:
        """Fewer than 4 uniforms are left (a packet draws at most 3)."""
        return bool(self.rec["ui"] > self.REFILL_AT)

    def refill(self) -> None:
        """Draw a new block of uniforms when they run short (in place: the same draws as ``random(BLOCK)``)."""
        if self.needs_refill:
            self._rng.random(out=self.uniforms)
            self.rec["ui"] = 0

    def push(self, tick: int, value: NDArray[np.float64]) -> None:
        """Offer this tick's sample (shape (dim,)); it is sent only on ticks that are multiples of the period."""
        self.refill()
        K.channel_push(self.rec, self.ring, self.send_ticks, self.uniforms, tick, np.asarray(value, dtype=np.float64))

    def pull(self, tick: int) -> NDArray[np.float64]:
        """The newest sample delivered by ``tick`` (held), shape (dim,), a fresh copy. Call once per
        tick, after push."""
        K.channel_pull(self.rec, self.ring, self.send_ticks, tick, self.held)
        return self.held.copy()

    def transfer(self, tick: int, value: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`push` then :meth:`pull` at the same tick, in one compiled call (a fresh copy)."""
        self.refill()
        K.channel_transfer(self.rec, self.ring, self.send_ticks, self.uniforms, tick,
                           np.asarray(value, dtype=np.float64), self.held)
        return self.held.copy()

    @property
    def sent(self) -> int:
        return int(self.rec["sent"])

    @property
    def lost(self) -> int:
        return int(self.rec["lost"])

    @property
    def delivered(self) -> int:
        return int(self.rec["delivered"])

    @property
    def held_send_tick(self) -> int:
        """Send tick of the sample held now (-1 before the first arrival)."""
        return int(self.rec["held_tick"])
