"""The channel: exact integer delays, own rate, jitter without reordering, Bernoulli and
Gilbert-Elliott losses against their rates, determinism, and refused non-integer timings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared_control.clock import whole_ticks
from shared_control.errors import InputError
from shared_control.teleop.channel import Channel, ChannelConfig

T = 1e-3


def run(config: ChannelConfig, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, Channel]:
    ch = Channel(config, T, 1, np.random.default_rng(seed), np.array([-1.0]))
    out = np.empty(n)
    sent = np.empty(n, dtype=int)
    for k in range(n):
        ch.push(k, np.array([float(k)]))
        out[k] = ch.pull(k)[0]
        sent[k] = ch.held_send_tick
    return out, sent, ch


def test_constant_delay_is_exact():
    out, _, _ = run(ChannelConfig(delay_s=0.425), 2000)
    assert np.all(out[:425] == -1.0)
    np.testing.assert_array_equal(out[425:], np.arange(2000 - 425))


def test_own_rate_holds_the_last_sample():
    out, _, _ = run(ChannelConfig(delay_s=0.002, period_s=0.004), 40)
    # sent at 0, 4, 8, ... arrive 2 ticks later and are held for 4 ticks
    expected = [-1, -1] + [4 * ((k - 2) // 4) for k in range(2, 40)]
    np.testing.assert_array_equal(out, expected)


def test_jitter_bounds_the_age_and_never_goes_back_in_time():
    cfg = ChannelConfig(delay_s=0.010, jitter_s=0.005)
    out, sent, ch = run(cfg, 5000, seed=3)
    age = np.arange(5000)[sent >= 0] - sent[sent >= 0]
    assert age.min() >= 10 and age.max() <= 15
    assert np.all(np.diff(out) >= 0)  # newest-first: a late old packet never replaces a newer one
    assert len(np.unique(age)) > 3  # the jitter is really there


def test_bernoulli_loss_rate():
    n, p = 100_000, 0.1
    _, _, ch = run(ChannelConfig(loss_good=p), n, seed=1)
    sigma = math.sqrt(p * (1 - p) / n)
    assert abs(ch.lost / ch.sent - p) < 4 * sigma


def test_gilbert_elliott_rate_and_bursts():
    cfg = ChannelConfig(loss_good=0.0, loss_bad=1.0, p_good_to_bad=0.002, p_bad_to_good=0.1)
    n = 200_000
    out, sent, ch = run(cfg, n, seed=2)
    assert cfg.loss_rate() == pytest.approx(0.002 / 0.102)
    # ~390 bursts: the rate's relative spread is about 1/sqrt(bursts) ~ 5 %; allow 20 %
    assert ch.lost / ch.sent == pytest.approx(cfg.loss_rate(), rel=0.2)
    # a burst of losses = a run of ticks where the held value is stale
    stale = np.arange(n) - sent
    runs = []
    length = 0
    for s in stale[1:]:
        if s > 0:
            length += 1
        elif length:
            runs.append(length)
            length = 0
    assert np.mean(runs) == pytest.approx(1 / cfg.p_bad_to_good, rel=0.2)


def test_same_seed_same_losses_other_seed_other_losses():
    cfg = ChannelConfig(delay_s=0.003, jitter_s=0.002, loss_good=0.05, p_good_to_bad=0.01, p_bad_to_good=0.3)
    a, _, _ = run(cfg, 3000, seed=7)
    b, _, _ = run(cfg, 3000, seed=7)
    c, _, _ = run(cfg, 3000, seed=8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_non_integer_timings_are_refused():
    rng = np.random.default_rng(0)
    with pytest.raises(InputError, match=r"delay_s: 0.0025 s is not a whole number of ticks of 0.001 s \(2.5 ticks\)"):
        Channel(ChannelConfig(delay_s=0.0025), T, 1, rng)
    with pytest.raises(InputError, match=r"period_s: 0.0015 s is not a whole number of ticks"):
        Channel(ChannelConfig(period_s=0.0015), T, 1, rng)
    with pytest.raises(InputError, match=r"period_s: expected at least one tick \(0.001 s\), got 0.0 s"):
        Channel(ChannelConfig(period_s=0.0), T, 1, rng)
    with pytest.raises(InputError, match=r"loss_good: expected a probability in \[0, 1\], got 1.5"):
        ChannelConfig(loss_good=1.5)
    with pytest.raises(InputError, match=r"rng: expected a numpy.random.Generator, got int"):
        Channel(ChannelConfig(), T, 1, 42)  # type: ignore[arg-type]
    assert whole_ticks("x", 0.425, T) == 425
