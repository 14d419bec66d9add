"""The operator's building blocks: delay line, minimum jerk, perception noise, arm, context."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared_control.errors import InputError
from shared_control.operator import ArmParams, OperatorContext, loaded_master_params
from shared_control.operator.delay import DelayLine
from shared_control.operator.motion import PEAK_OVER_MEAN, min_jerk
from shared_control.operator.perception import OperatorPerception, PerceptionParams
from shared_control.teleop.masters import preset
from shared_control.uncertainty import se3


@pytest.mark.parametrize("n", [0, 1, 5])
def test_delay_line_delays_by_n(n: int) -> None:
    d = DelayLine(n, 2)
    out = [d.push(np.array([k, -k], dtype=float)).copy() for k in range(1, 12)]
    for k, o in enumerate(out, start=1):
        want = max(1, k - n)  # the first value until n pushes have been made
        np.testing.assert_array_equal(o, [want, -want])


def test_delay_line_refuses_bad_sizes() -> None:
    with pytest.raises(InputError, match=r"n_ticks: expected an integer >= 0, got -1"):
        DelayLine(-1, 1)
    with pytest.raises(InputError, match=r"width: expected an integer >= 1, got 0"):
        DelayLine(1, 0)


def test_min_jerk_profile() -> None:
    tau = np.linspace(0.0, 1.0, 20001)
    s, ds, dds = np.array([min_jerk(t) for t in tau]).T
    assert s[0] == 0.0 and s[-1] == 1.0 and s[10000] == pytest.approx(0.5)
    assert ds.max() == pytest.approx(PEAK_OVER_MEAN) and tau[np.argmax(ds)] == pytest.approx(0.5)
    np.testing.assert_allclose(ds[::-1], ds, atol=1e-9)  # symmetric bell
    h = tau[1] - tau[0]
    np.testing.assert_allclose(np.gradient(s, h)[1:-1], ds[1:-1], atol=1e-6)  # derivatives consistent
    np.testing.assert_allclose(np.gradient(ds, h)[1:-1], dds[1:-1], atol=1e-5)
    assert ds[0] == ds[-1] == dds[0] == dds[-1] == 0.0  # from rest to rest


def test_perception_noise_and_bias_statistics() -> None:
    """4000 glances: per-axis sample sd within 5 % of sigma (4 sigma for n = 4000 is ~4.5 %), mean = bias."""
    p = PerceptionParams(0.0005, 0.002, 0.01, 0.001, 0.003, 0.02, 0.02)
    perc = OperatorPerception(p, np.random.default_rng(9), 1e-3)
    T_seen = se3.exp(np.array([0.001, -0.002, 0.01, 0.02, 0.0, -0.03]))
    xs = []
    for i in range(4000):
        assert perc.update(20 * i, T_seen, True)
        xs.append(se3.log(se3.inv(T_seen) @ perc.T_peg_hole))
    x = np.array(xs)
    np.testing.assert_allclose(x.std(axis=0), p.sigma(), rtol=0.05)
    np.testing.assert_allclose(x.mean(axis=0), perc.bias, atol=4 * p.sigma().max() / math.sqrt(4000))
    # the bias: a single draw of N(0, bias sd^2), different per operator
    other = OperatorPerception(p, np.random.default_rng(10), 1e-3)
    assert not np.allclose(other.bias, perc.bias)


@pytest.mark.parametrize("r_m", [0.0, 0.004, 0.03])
def test_lateral_perception_follows_webers_law_for_position(r_m: float) -> None:
    """4000 glances with the peg r off the axis over a hole of entry tolerance 1 mm: the lateral sd is
    sqrt(floor^2 + (w s)^2), s = sqrt(r^2 + gap^2), within 5 % (4.5 % is 4 sigma at n = 4000); the
    axial and angular sd stay theirs; the operator's own lateral_sd_m is that value."""
    p = PerceptionParams(0.0001, 0.002, 0.01, 0.0, 0.0, 0.0, 0.02, position_weber=0.06)
    gap = 0.001
    perc = OperatorPerception(p, np.random.default_rng(11), 1e-3, gap_m=gap)
    # the peg r off the hole's axis along x and 5 mm above it: T_peg_hole is the inverse of T_hole_peg
    T_seen = se3.inv(se3.transform(p=np.array([r_m, 0.0, -0.005])))
    xs = []
    for i in range(4000):
        assert perc.update(20 * i, T_seen, True)
        xs.append(se3.log(se3.inv(T_seen) @ perc.T_peg_hole))
    sd = np.array(xs).std(axis=0)
    want = math.hypot(0.0001, 0.06 * math.hypot(r_m, gap))
    np.testing.assert_allclose(sd[:2], [want, want], rtol=0.05)
    np.testing.assert_allclose(sd[2:], p.sigma()[2:], rtol=0.05)
    assert perc.lateral_sd_m == pytest.approx(want, rel=1e-12)


def test_perception_refuses_a_bad_gap() -> None:
    with pytest.raises(InputError, match="gap_m"):
        OperatorPerception(PerceptionParams(), np.random.default_rng(0), 1e-3, gap_m=-0.001)


def test_perception_glances_at_its_period_and_only_when_seen() -> None:
    perc = OperatorPerception(PerceptionParams(period_s=0.1), np.random.default_rng(0), 1e-3)
    T = np.eye(4)
    assert not perc.update(0, T, False)
    assert perc.update(5, T, True)
    assert not perc.update(104, T, True)
    assert perc.update(105, T, True)


def test_arm_bounds_and_loaded_master() -> None:
    with pytest.raises(InputError, match=r"arm\.stiffness_N_per_m: expected a number in \[100, 1000\] N/m, got 50"):
        ArmParams(stiffness_N_per_m=50)
    arm = ArmParams(mass_kg=1.5, inertia_kgm2=1e-3)
    j = loaded_master_params(preset("interact"), arm)
    assert j.mass_kg == pytest.approx(0.2 + 1.5)
    s = loaded_master_params(preset("sigma7"), arm)
    assert s.mass_kg == pytest.approx(0.5 + 1.5) and s.inertia_kgm2 == pytest.approx(2e-4 + 1e-3)


@pytest.mark.parametrize("kw, message", [
    ({"master_kind": "2dof"}, r"master_kind: unknown '2dof'; allowed: 1dof, 6dof"),
    ({"master_kind": "6dof"}, r"workspace_shape: 'range' does not fit master_kind '6dof'"),
    ({"master_kind": "1dof", "workspace_m": (0.1, -0.1)}, r"workspace_m: expected \(low, high\) with low < high"),
    ({"master_kind": "1dof", "time_limit_s": 0.0}, r"time_limit_s: expected a finite number > 0, got 0.0"),
    ({"master_kind": "6dof", "workspace_shape": "sphere", "workspace_m": (0.1,), "R_handle_peg": 2 * np.eye(3)},
     r"R_handle_peg: expected a rotation matrix"),
])
def test_context_validation(kw, message) -> None:
    with pytest.raises(InputError, match=message):
        OperatorContext(**kw)


def test_in_place_rodrigues_matches_se3() -> None:
    from shared_control.teleop._kernels import rotvec_exp_into  # the strategies' in-place map

    out = np.empty((3, 3))
    for phi in ([0.0, 0.0, 0.0], [1e-9, -2e-9, 0.0], [0.3, -0.2, 0.1], [0.0, 0.0, 3.0]):
        rotvec_exp_into(*phi, out)
        np.testing.assert_allclose(out, se3.so3_exp(np.array(phi)), atol=1e-14)
