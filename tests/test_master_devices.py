"""Master devices: exact sampled-data integration, the virtual-wall limits against the analysis,
stick-slip friction, saturation, range and workspace limits, quantisation, presets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared_control.analysis.loop import colgate_bound, wall_stiffness_limit
from shared_control.errors import InputError
from shared_control.teleop.bilateral1d import growth_ratio
from shared_control.teleop.masters import (
    LET_GO,
    Hand6,
    Impedance6Dof,
    Impedance6Params,
    Joystick1Dof,
    JoystickParams,
    hold,
    let_go6,
    preset,
)

T = 1e-3
WALL = JoystickParams(mass_kg=0.2, damping_Ns_per_m=2.0)  # the reference wall device: no friction, no limits


def simulate_wall(K: float, delay_ticks: int, n: int = 6000) -> np.ndarray:
    """A linear virtual wall F = -K x(k - d) rendered on the master, released at 1 cm/s."""
    dev = Joystick1Dof(WALL, T, v0_m_s=0.01)
    past = [0.0] * (delay_ticks + 1)
    xs = np.empty(n)
    for k in range(n):
        past.append(dev.position_measured)
        dev.step(-K * past[-1 - delay_ticks])
        xs[k] = dev.position_m
    return xs


def test_wall_analysis_matches_colgate_and_the_reference_figures():
    assert wall_stiffness_limit(0.2, 2.0, 0.0, T, 0) == pytest.approx(4006.7, abs=0.5)
    assert wall_stiffness_limit(0.2, 2.0, 0.0, T, 1) == pytest.approx(1337.0, abs=0.5)
    assert colgate_bound(2.0, 0.0, T) == pytest.approx(4000.0)
    assert colgate_bound(2.0, 0.5, T) == pytest.approx(3000.0)


@pytest.mark.parametrize("delay_ticks", [0, 1])
def test_wall_simulation_agrees_with_the_analysis(delay_ticks):
    limit = wall_stiffness_limit(0.2, 2.0, 0.0, T, delay_ticks)
    stable = growth_ratio(simulate_wall(0.95 * limit, delay_ticks), 2000)
    unstable = growth_ratio(simulate_wall(1.05 * limit, delay_ticks), 2000)
    assert stable < 0.9, f"K = 0.95 x limit should decay, growth {stable:.3f}"
    assert unstable > 1.1, f"K = 1.05 x limit should grow, growth {unstable:.3f}"


def test_exact_integration_of_a_pushed_damped_mass():
    dev = Joystick1Dof(WALL, T)
    for _ in range(500):
        dev.step(1.0)
    t, m, b, F = 0.5, 0.2, 2.0, 1.0
    x = F / b * (t - m / b * (1 - math.exp(-b * t / m)))
    assert dev.position_m == pytest.approx(x, rel=1e-12)
    assert dev.velocity_m_s == pytest.approx(F / b * (1 - math.exp(-b * t / m)), rel=1e-12)


def test_stick_slip_friction():
    p = JoystickParams(mass_kg=0.2, damping_Ns_per_m=2.0, coulomb_N=0.5)
    dev = Joystick1Dof(p, T)
    for _ in range(200):
        dev.step(0.45)  # below the breakaway force: sticks
    assert dev.position_m == pytest.approx(0.0, abs=1e-12) and dev.velocity_m_s == 0.0
    assert dev.friction_N == pytest.approx(-0.45)
    for _ in range(500):
        dev.step(1.5)  # slides with 1 N net force
    assert dev.velocity_m_s == pytest.approx(1.0 / 2.0 * (1 - math.exp(-5.0)), rel=1e-9)
    assert dev.friction_N == pytest.approx(-0.5)
    for _ in range(300):
        dev.step(0.0)  # released: the viscous and dry friction stop it, and it stays
    assert dev.velocity_m_s == 0.0


def test_force_saturation_range_limits_and_quantisation():
    dev = Joystick1Dof(preset("interact"), T)
    dev.step(50.0)
    assert dev.saturated and dev.force_applied_N == 20.0
    for _ in range(400):
        dev.step(20.0)
    assert dev.at_limit and dev.position_m == 0.06 and dev.velocity_m_s == 0.0
    dev.step(-20.0, hold(0.0, 200.0, 2.0))
    assert not dev.at_limit and dev.velocity_m_s < 0
    q = dev.params.encoder_m
    assert dev.position_measured / q == pytest.approx(round(dev.position_measured / q), abs=1e-9)
    assert abs(dev.position_measured - dev.position_m) <= q / 2 + 1e-15


def test_hand_hold_push_let_go():
    dev = Joystick1Dof(WALL, T)
    for _ in range(3000):
        dev.step(0.0, hold(0.01, 200.0, 2.0, force=1.0))
    assert dev.position_m == pytest.approx(0.01 + 1.0 / 200.0, rel=1e-4)  # spring + push balance
    assert dev.hand_force_N == pytest.approx(0.0, abs=1e-4)  # at rest with no motor force
    dev.step(0.0, LET_GO)
    assert dev.hand_force_N == 0.0


def test_joystick_rejects_bad_parameters():
    with pytest.raises(InputError, match=r"mass_kg: expected a finite number > 0, got 0"):
        JoystickParams(mass_kg=0.0, damping_Ns_per_m=1.0)
    with pytest.raises(InputError, match=r"range_m: expected \[low, high\] with low < high, got \[0.1, -0.1\]"):
        JoystickParams(mass_kg=0.2, damping_Ns_per_m=1.0, range_m=(0.1, -0.1))
    with pytest.raises(InputError, match=r"master preset: unknown name 'phantom'; allowed: interact, omega6, sigma7"):
        preset("phantom")


def test_presets_carry_the_data_sheet_numbers():
    s7, o6 = preset("sigma7"), preset("omega6")
    assert (s7.max_force_N, s7.max_torque_Nm, s7.workspace, s7.workspace_m) == (20.0, 0.4, "cylinder", (0.095, 0.065))
    assert s7.resolution_m == 1.5e-6 and math.degrees(s7.resolution_rad) == pytest.approx(0.013)
    assert o6.max_force_N == 12.0 and o6.max_torque_Nm == 0.0


def _hand(force=(0, 0, 0)):
    z = np.zeros(3)
    return Hand6(np.asarray(force, float), z, z, np.eye(3))


def test_6dof_force_saturation_keeps_direction_and_workspace_stops():
    dev = Impedance6Dof(preset("sigma7"), T)
    dev.step(np.array([30.0, 40.0, 0.0]), np.zeros(3))
    assert dev.force_saturated
    np.testing.assert_allclose(dev.force_applied_N, [12.0, 16.0, 0.0])
    for _ in range(2000):
        dev.step(np.array([0.0, 0.0, -5.0]), np.zeros(3))
    assert dev.at_workspace_limit and dev.position_m[2] == pytest.approx(-0.065) and dev.velocity_m_s[2] == 0.0
    for _ in range(2000):
        dev.step(np.array([5.0, 0.0, 0.0]), np.zeros(3))
    assert math.hypot(*dev.position_m[:2]) == pytest.approx(0.095)


@pytest.mark.parametrize("shape, size, probe", [("box", (0.05, 0.04, 0.03), 1), ("sphere", (0.05,), 0)])
def test_6dof_box_and_sphere_workspaces(shape, size, probe):
    p = Impedance6Params(0.3, 1e-4, 1.0, 1e-3, shape, size, (1.0, 1.0, 1.0), 10.0, 0.2)
    dev = Impedance6Dof(p, T)
    for _ in range(3000):
        dev.step(np.array([0.0, 3.0, 0.0]), np.zeros(3))
    assert dev.at_workspace_limit and dev.position_m[1] == pytest.approx(size[probe])
    assert dev.velocity_m_s[1] == 0.0


def test_6dof_angle_limits_and_torque_saturation():
    dev = Impedance6Dof(preset("sigma7"), T)
    dev.step(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    assert dev.torque_saturated and dev.torque_applied_Nm[2] == pytest.approx(0.4)
    for _ in range(3000):
        dev.step(np.zeros(3), np.array([0.0, 0.2, 0.0]))
    from shared_control.uncertainty.se3 import so3_log

    assert dev.at_angle_limit
    assert so3_log(dev.R)[1] == pytest.approx(math.radians(70.0), abs=1e-9)
    # the omega.6 has a passive wrist: a torque command does nothing
    o6 = Impedance6Dof(preset("omega6"), T)
    for _ in range(100):
        o6.step(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(o6.R, np.eye(3))


def test_6dof_hand_holds_orientation_and_position():
    dev = Impedance6Dof(preset("sigma7"), T)
    anchor = np.array([0.01, -0.02, 0.005])
    h = Hand6(np.zeros(3), np.zeros(3), anchor, np.eye(3), stiffness=300.0, damping=5.0, rot_stiffness=0.5, rot_damping=0.01)
    for _ in range(3000):
        dev.step(np.zeros(3), np.zeros(3), h)
    np.testing.assert_allclose(dev.position_m, anchor, atol=1e-6)
    dev.step(np.zeros(3), np.zeros(3), let_go6())
    np.testing.assert_allclose(dev.hand_force_N, 0.0)


def test_fast_rotation_maps_match_se3():
    from shared_control.sim._kernels import rotation_log
    from shared_control.teleop._kernels import rotvec_exp_into
    from shared_control.uncertainty.se3 import so3_exp, so3_log

    def rotvec_exp(phi):
        out = np.empty((3, 3))
        rotvec_exp_into(phi[0], phi[1], phi[2], out)
        return out

    def rotvec_log(R):
        out = np.empty(3)
        rotation_log(R, out)
        return out

    rng = np.random.default_rng(5)
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([[0.0, 1e-9, 1e-5, math.pi - 1e-4, math.pi - 1e-7], rng.uniform(0, math.pi, 195)])
    for n, a in zip(axes, angles):
        phi = a * n
        R = so3_exp(phi)
        np.testing.assert_allclose(rotvec_exp(phi), R, atol=1e-12)
        got = rotvec_log(R)
        assert np.allclose(got, so3_log(R), atol=1e-7) or a > math.pi - 1e-3  # +-pi is ambiguous
        np.testing.assert_allclose(rotvec_exp(got), R, atol=1e-7)
