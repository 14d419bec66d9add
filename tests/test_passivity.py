"""Passivity under delay: the stiff position-position loop's delay limit (analysis vs simulation),
TDPA and wave variables at the geostationary delay (425 ms each way) with the drift they leave,
and the energy bookkeeping of the passivity controller."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from shared_control.analysis.loop import LinearLoop
from shared_control.errors import SimulationError
from shared_control.teleop.bilateral1d import LoopConfig, Slave1Dof, Slave1DofParams, growth_ratio, simulate
from shared_control.teleop.channel import ChannelConfig
from shared_control.teleop.masters import Joystick1Dof, JoystickParams, hold
from shared_control.teleop.passivity import EnergyPort

T = 1e-3
MASTER = JoystickParams(mass_kg=0.2, damping_Ns_per_m=2.0)
HAND_K, HAND_B = 200.0, 2.0
STIFF = LinearLoop(0.2, 2.0, HAND_K, HAND_B, 1.0, 2.0, 1e4, 0.0, 2000.0, 5.0, 1.0, 1.0, 1.0, 0.0, 0.0, T)


def pp_run(delay_s: float, n: int = 4000, **kw) -> dict:
    m = Joystick1Dof(MASTER, T, v0_m_s=0.01)
    s = Slave1Dof(Slave1DofParams(unilateral=False), T)
    ch = ChannelConfig(delay_s=delay_s)
    return simulate(m, s, LoopConfig(forward=ch, backward=ch, **kw), hold(0.0, HAND_K, HAND_B), n, np.random.default_rng(0))


def test_stiff_position_position_delay_limit_analysis_vs_simulation():
    crit = STIFF.critical_round_trip_s() / 2
    assert crit == pytest.approx(7.35e-3, abs=0.01e-3)  # one-way, continuous loop with exact delays
    assert STIFF.discrete_critical_ticks() == 7  # sampled: stable to 6 ticks, unstable from 7
    assert STIFF.llewellyn_limit_s() == pytest.approx(5.40e-3, abs=0.01e-3)
    first_unstable = None
    for n in range(4, 10):
        if growth_ratio(pp_run(n * T)["x_s"], 1000) > 1.0:
            first_unstable = n
            break
    assert first_unstable == 7, "the simulation goes unstable where the sampled analysis says"
    assert abs(first_unstable * T - crit) / crit < 0.2  # and within 20 % of the exact-delay analysis


# the geostationary case: hand moves the master 20 mm into a wall 10 mm away, holds, comes back
WALL_M, TICKS = 0.010, 16000


def hand_script(k: int):
    t = k * T
    a = 0.02 * min(t / 2.0, 1.0) if t < 8.0 else 0.02 * max(1.0 - (t - 8.0) / 2.0, 0.0)
    return hold(a, HAND_K, HAND_B)


def geo_run(**kw) -> dict:
    m = Joystick1Dof(MASTER, T)
    s = Slave1Dof(Slave1DofParams(wall_m=WALL_M, unilateral=True), T)
    ch = ChannelConfig(delay_s=0.425)
    return simulate(m, s, LoopConfig(forward=ch, backward=ch, **kw), hand_script, TICKS, np.random.default_rng(0))


def test_no_passivity_control_at_425_ms_diverges():
    with pytest.raises(SimulationError, match="bilateral loop diverged"):
        geo_run()


def test_tdpa_keeps_the_loop_passive_and_bounded_at_425_ms():
    r = geo_run(passivity="tdpa")
    assert np.abs(r["x_m"]).max() < 0.05 and np.abs(r["x_s"]).max() < 0.05
    D = 425
    # energy released at each side vs what the other side put in, one delay earlier, in books kept
    # with the exact work of the held force. The slave side holds exactly. The master side leaks a
    # little: the controller decides on the predicted work F v T while the hand keeps accelerating
    # the handle within the tick (measured: 6 mJ over 16 s, against 46 mJ the operator put in).
    assert np.all(r["e_out_s"][D:] <= r["e_in_m"][:-D] + 1e-12)
    leak = float(np.max(r["e_out_m"][D:] - r["e_in_s"][:-D]))
    print(f"TDPA master-port leak {leak * 1e3:.2f} mJ of {r['e_in_m'][-1] * 1e3:.1f} mJ put in")
    assert leak < 0.25 * r["e_in_m"][-1]
    drift = r["x_m"][-1] - r["x_s"][-1]
    print(f"TDPA at 425 ms: final position drift x_m - x_s = {drift * 1e3:.2f} mm (free space, hand at rest)")
    assert np.isfinite(drift)


@pytest.mark.parametrize("b", [5.0, 20.0, 100.0])
def test_wave_variables_are_stable_at_425_ms(b):
    r = geo_run(architecture="wave", wave_impedance=b)
    w = 2000
    for x in (r["x_m"], r["x_s"]):  # bounded and settling (slowly: the waves reflect every 850 ms)
        assert np.abs(x).max() < 0.03
        assert np.ptp(x[-w:]) < np.ptp(x[-3 * w:-2 * w]) + 1e-6
    # the channel stores energy, never creates it: sent in at the master >= taken out at the slave
    assert np.all(r["wave_e_m"] - r["wave_e_s"] >= -1e-9)
    drift = r["x_m"][-1] - r["x_sd"][-1]
    print(f"wave b = {b:g}: final drift x_m - x_slave_desired = {drift * 1e3:.2f} mm, x_m - x_s = "
          f"{(r['x_m'][-1] - r['x_s'][-1]) * 1e3:.2f} mm")


@given(st.lists(st.tuples(st.floats(-50, 50), st.floats(-1, 1), st.floats(0, 0.01)), min_size=1, max_size=60))
def test_energy_port_never_releases_more_than_its_budget(steps):
    port = EnergyPort(T)
    budget = 0.0
    for force, v, add in steps:
        budget += add
        f = port.control(force, v, budget)
        assert abs(f) <= abs(force) + 1e-12 and f * force >= 0
        assert port.energy_out_J <= budget + 1e-12


def test_one_port_passivity_controller_stabilises_a_wall_above_colgates_bound():
    def wall(K: float, pc: bool) -> np.ndarray:
        dev = Joystick1Dof(MASTER, T, v0_m_s=0.01)
        port = EnergyPort(T)
        xs = np.empty(6000)
        x_last = 0.0
        for k in range(6000):
            if k:
                port.correct(dev.position_m - x_last)  # the exact work of the held force
            x_last = dev.position_m
            f = -K * dev.position_m
            if pc:
                f = port.control(f, dev.velocity_m_s, port.energy_in_J)
            dev.step(f)
            xs[k] = dev.position_m
        return xs

    assert growth_ratio(wall(6000.0, False), 2000) > 1.5
    x = wall(6000.0, True)
    assert np.abs(x).max() < 1e-3 and growth_ratio(x, 2000) <= 1.0
