"""The guidance fixture: wrench sign and frame, error coordinates, rate limit, fading, saturation, 1-DoF split."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from shared_control.errors import InputError
from shared_control.guidance import GuidanceConfig, GuidanceField, fixture_covariance, scale_matrix
from shared_control.uncertainty import se3

TOL = np.array([2.5e-4, 2.5e-4, 1e-3, 0.01, 0.01, 0.02])
K_NOM = np.array([1000.0, 1000.0, 0.0, 2.0, 2.0, 2.0])
D_NOM = np.array([20.0, 20.0, 0.0, 0.02, 0.02, 0.02])
# a hole that is neither upright nor at the origin, and the peg pose at anchoring time: turned and
# off the axis, but at the entry's depth (the depth-dependence has its own tests)
T_WORLD_HOLE = se3.transform(se3.rot_zyx(0.7, -0.4, 2.1), np.array([0.55, -0.2, 0.31]))
T_WORLD_PEG0 = T_WORLD_HOLE @ se3.transform(se3.rot_zyx(-0.3, 0.2, 0.1), np.array([0.03, -0.02, 0.0]))


@dataclass
class Est:
    """The perception's Estimate, as far as the fixture reads it."""

    T_peg_hole_est: np.ndarray
    cov_hole: np.ndarray
    valid: bool = True
    tick: int = 0


def estimate(cov, tick=0, T_world_hole=T_WORLD_HOLE, valid=True):
    return Est(se3.inv(T_WORLD_PEG0) @ T_world_hole, np.asarray(cov, dtype=float), valid, tick)


def diag_cov(sigma_over_tol):
    return np.diag((np.asarray(sigma_over_tol, dtype=float) * TOL) ** 2)


def settled(mode="fixed", cov=None, ticks=3000, **kw):
    """A field that has held one estimate long enough for its gains to reach the target."""
    f = GuidanceField(GuidanceConfig(mode=mode, **kw))
    e = estimate(diag_cov([0.01] * 6) if cov is None else cov)
    for _ in range(ticks):
        f.update(e, T_WORLD_PEG0)
    np.testing.assert_array_equal(f.scale_matrix, f.target_scale_matrix)
    return f


def peg_at(xi, depth=0.0, T_world_hole=T_WORLD_HOLE):
    """The peg tip at ``T_world_hole exp(xi) trans(0, 0, depth)``."""
    return T_world_hole @ se3.exp(np.asarray(xi, dtype=float)) @ se3.transform(p=np.array([0.0, 0.0, depth]))


# ------------------------------------------------------------------ sign and frame
def test_lateral_offset_is_pushed_back_in_the_world():
    f = settled()
    R = T_WORLD_HOLE[:3, :3]
    T = T_WORLD_HOLE.copy()
    T[:3, 3] += 1e-3 * R[:, 0]  # +1 mm along the hole's x
    w = f.wrench(T)
    np.testing.assert_allclose(w[:3], -1000.0 * 1e-3 * R[:, 0], atol=1e-12)  # pushed along -x_hole
    np.testing.assert_allclose(w[3:], 0.0, atol=1e-15)
    np.testing.assert_allclose(f.error, [1e-3, 0, 0, 0, 0, 0], atol=1e-15)
    T[:3, 3] = T_WORLD_HOLE[:3, 3] + 2e-3 * R[:, 1] + 5e-3 * R[:, 2]  # +y and 5 mm deep
    w = f.wrench(T)
    np.testing.assert_allclose(w[:3], -2.0 * R[:, 1], atol=1e-12)  # the axis is free: no axial force


def test_tilted_peg_is_rotated_back():
    f = settled()
    R = T_WORLD_HOLE[:3, :3]
    phi = np.array([0.02, -0.01, 0.005])  # tilt and roll, hole frame
    T = peg_at(np.concatenate([np.zeros(3), phi]))
    w = f.wrench(T)
    np.testing.assert_allclose(w[3:], -2.0 * (R @ phi), rtol=1e-6)  # torque against the rotation, world frame
    np.testing.assert_allclose(w[:3], 0.0, atol=1e-12)
    # a small rotation along the torque reduces the error: the torque rotates the peg back
    dphi_world = 1e-3 * w[3:] / np.linalg.norm(w[3:])
    T2 = T.copy()
    T2[:3, :3] = se3.so3_exp(dphi_world) @ T[:3, :3]
    f.wrench(T2)
    assert np.linalg.norm(f.error[3:]) < np.linalg.norm(phi) - 0.9e-3


def test_damping_opposes_the_peg_velocity():
    f = settled()
    R = T_WORLD_HOLE[:3, :3]
    twist = np.concatenate([0.01 * R[:, 0], 0.1 * R[:, 1]])  # 1 cm/s along x_hole, 0.1 rad/s about y_hole
    w = f.wrench(T_WORLD_HOLE, twist)
    np.testing.assert_allclose(w[:3], -20.0 * 0.01 * R[:, 0], atol=1e-12)
    np.testing.assert_allclose(w[3:], -0.02 * 0.1 * R[:, 1], atol=1e-12)


def test_no_wrench_before_the_first_estimate_or_in_mode_none():
    f = GuidanceField(GuidanceConfig(mode="fixed"))
    f.update(None)
    assert not f.has_reference
    assert np.all(f.wrench(peg_at([1e-3, 0, 0, 0, 0, 0])) == 0.0)
    g = settled("none")
    assert np.all(g.wrench(peg_at([1e-3, 0, 0, 0.01, 0, 0])) == 0.0)


# ------------------------------------------------------------------ the error's coordinates match the covariance's
@pytest.mark.parametrize("depth", [0.0, -0.05, 0.03])
def test_error_jacobian_against_the_hole_error_is_the_fixture_adjoint(depth):
    """Finite differences: a peg on the true axis, the true hole = estimate exp(xi), shows ``e = A_s xi``."""
    f = settled()
    A_s = fixture_covariance(np.eye(6), depth)  # A_s I A_s^T, so take its factor below instead
    A = np.eye(6)
    A[0, 4], A[1, 3] = depth, -depth
    np.testing.assert_allclose(A @ A.T, A_s, atol=1e-15)
    h = 1e-6
    J = np.empty((6, 6))
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        f.wrench(peg_at(np.zeros(6), depth, T_WORLD_HOLE @ se3.exp(d)))
        ep = f.error
        f.wrench(peg_at(np.zeros(6), depth, T_WORLD_HOLE @ se3.exp(-d)))
        J[:, k] = (ep - f.error) / (2 * h)
    np.testing.assert_allclose(J, A, atol=1e-7)


def test_error_covariance_monte_carlo_matches_the_mapped_covariance():
    rng = np.random.default_rng(20261213)
    C = np.diag(TOL**2)
    C[0, 4] = C[4, 0] = 0.5 * TOL[0] * TOL[4]
    depth = -0.04
    f = settled()
    n = 4000
    xi = rng.multivariate_normal(np.zeros(6), C, size=n)
    E = np.empty((n, 6))
    for i in range(n):
        f.wrench(peg_at(np.zeros(6), depth, T_WORLD_HOLE @ se3.exp(xi[i])))
        E[i] = f.error
    E[:, 2] -= depth
    C_hat = np.cov(E.T)
    C_e = fixture_covariance(C, depth)
    sd = np.sqrt(np.diag(C_e))
    # normalised entries have a sampling standard error <= sqrt(2 / n) = 0.022; allow 5 of them
    np.testing.assert_array_less(np.abs(C_hat - C_e) / np.outer(sd, sd), 5 * math.sqrt(2 / n))


def test_target_gains_use_the_depth_at_anchoring():
    cov = diag_cov([0.01, 0.01, 0.01, 1.0, 1.0, 0.01])
    f = GuidanceField(GuidanceConfig())
    T_peg = peg_at([0, 0, 0, 0, 0, 0], -0.05)
    e = Est(se3.inv(T_peg) @ T_WORLD_HOLE, cov)
    f.update(e, T_peg)
    np.testing.assert_allclose(f.target_scale_matrix, scale_matrix(GuidanceConfig(), cov, -0.05), atol=1e-12)
    np.testing.assert_allclose(f.T_world_hole_est, T_WORLD_HOLE, atol=1e-12)


# ------------------------------------------------------------------ precision against fixed, at the wrench
def test_precision_wrench_against_fixed_wrench():
    T = peg_at([0.4e-3, -0.3e-3, 0.0, 0.004, -0.003, 0.002])
    tw = np.array([0.01, 0.0, -0.01, 0.0, 0.05, 0.0])
    w_fixed = settled("fixed").wrench(T, tw)
    w_tight = settled("precision", diag_cov([0.1] * 6)).wrench(T, tw)
    w_loose = settled("precision", diag_cov([10.0] * 6)).wrench(T, tw)
    assert np.linalg.norm(w_tight - w_fixed) <= 0.01 * np.linalg.norm(w_fixed)
    assert np.linalg.norm(w_loose[:3]) < 0.10 * np.linalg.norm(w_fixed[:3])
    assert np.linalg.norm(w_loose[3:]) < 0.10 * np.linalg.norm(w_fixed[3:])


def test_uncertain_along_x_pulls_weakly_along_x_only():
    f = settled("precision", diag_cov([10.0, 0.01, 0.01, 0.01, 0.01, 0.01]))
    R = T_WORLD_HOLE[:3, :3]
    w = f.wrench(peg_at([1e-3, 1e-3, 0, 0, 0, 0]))
    f_hole = R.T @ w[:3]
    assert abs(f_hole[0]) < 0.01 * 1.0 and f_hole[0] < 0.0
    assert f_hole[1] == pytest.approx(-1.0, rel=1e-3)
    np.testing.assert_allclose(f.scale[[0, 1]], [1 / 101, 1 / (1 + 1e-4)], rtol=1e-6)


# ------------------------------------------------------------------ rate limit, fading
def test_gains_never_change_faster_than_the_bound_in_a_step_test():
    cfg = GuidanceConfig(max_gain_rate=4.0)
    f = GuidanceField(cfg, tick_s=1e-3)
    step = 4.0 * 1e-3
    tight, loose = estimate(diag_cov([0.01] * 6), tick=0), estimate(diag_cov([3.0, 10.0, 1, 0.5, 20.0, 0.01]), tick=10)
    schedule = [tight] * 1000 + [loose] * 1000 + [None] * 1000 + [tight] * 1000
    S_prev, K_prev = f.scale_matrix, f.gains
    bound_K = step * np.sqrt(np.outer(K_NOM, K_NOM))
    reached = []
    for k, e in enumerate(schedule):
        f.update(e, T_WORLD_PEG0)
        S, Kc = f.scale_matrix, f.gains
        dS = S - S_prev
        assert np.abs(np.linalg.eigvalsh(dS)).max() <= step * (1 + 1e-9)  # PSD-order bound
        assert np.all(np.abs(Kc - K_prev) <= bound_K * (1 + 1e-9) + 1e-15)
        assert np.linalg.eigvalsh(S).min() >= -1e-12 and np.linalg.eigvalsh(np.eye(6) - S).max() <= 1 + 1e-12
        if np.array_equal(S, f.target_scale_matrix):
            reached.append(k)
        S_prev, K_prev = S, Kc
    # from zero to the tight target (Frobenius norm ~ sqrt 5) takes ceil(sqrt(5) / step) ticks
    first = reached[0]
    n_up = math.ceil(np.linalg.norm(scale_matrix(cfg, tight.cov_hole)) / step)
    assert first in (n_up - 1, n_up)
    assert any(1000 < k < 2000 for k in reached) and any(2000 < k < 3000 for k in reached)


def test_missing_estimate_fades_toward_the_last_reference():
    f = settled("fixed", max_gain_rate=2.0)
    T = peg_at([1e-3, 0, 0, 0, 0, 0])
    R = T_WORLD_HOLE[:3, :3]
    norms = []
    for _ in range(1500):
        f.update(None)
        w = f.wrench(T)
        fx = R[:, 0] @ w[:3]
        assert fx <= 0.0  # still toward the last reference, never reversed
        norms.append(np.linalg.norm(w))
    norms = np.array(norms)
    assert np.all(np.diff(norms) <= 1e-15)  # monotone fade
    assert norms[0] > 0.99 * 1.0 - 0.002 * 1.0 - 1e-12  # one tick's step, not a jump
    n_fade = math.ceil(math.sqrt(5) / 0.002)  # ||S||_F / (rate dt): 1119 ticks
    assert norms[n_fade - 2] > 0.0 and np.all(norms[n_fade:] == 0.0)
    assert f.has_reference


def test_invalid_estimate_fades_like_a_missing_one():
    f = settled("fixed")
    bad = estimate(diag_cov([0.01] * 6), tick=99, valid=False)
    for _ in range(10):
        f.update(bad, T_WORLD_PEG0)
    np.testing.assert_allclose(f.scale[[0, 1, 3, 4, 5]], 1.0 - 10 * 0.002 / math.sqrt(5), rtol=1e-9)
    assert np.all(f.target_scale_matrix == 0.0)


def test_same_estimate_is_not_recomputed_and_new_one_is():
    f = GuidanceField(GuidanceConfig())
    e = estimate(diag_cov([1.0] * 6), tick=10)
    f.update(e, T_WORLD_PEG0)
    S1 = f.target_scale_matrix
    f.update(e)  # same estimate: no peg pose needed, target kept
    np.testing.assert_array_equal(f.target_scale_matrix, S1)
    with pytest.raises(InputError, match=r"T_world_peg: a new valid estimate needs the peg's pose"):
        f.update(estimate(diag_cov([2.0] * 6), tick=20))


# ------------------------------------------------------------------ saturation
def test_force_and_torque_are_saturated_keeping_direction():
    f = settled("fixed", max_force_N=5.0, max_torque_Nm=0.05)
    R = T_WORLD_HOLE[:3, :3]
    T = peg_at([0.03, -0.04, 0.0, 0.3, 0.0, -0.4])  # 50 N and 1 Nm unsaturated
    w = f.wrench(T)
    wh = f.wrench_hole
    assert np.linalg.norm(wh[:3]) > 5.0 and np.linalg.norm(wh[3:]) > 0.05
    assert np.linalg.norm(w[:3]) == pytest.approx(5.0, rel=1e-12)
    assert np.linalg.norm(w[3:]) == pytest.approx(0.05, rel=1e-12)
    np.testing.assert_allclose(w[:3] / 5.0, R @ wh[:3] / np.linalg.norm(wh[:3]), atol=1e-12)
    np.testing.assert_allclose(w[3:] / 0.05, R @ wh[3:] / np.linalg.norm(wh[3:]), atol=1e-12)
    small = f.wrench(peg_at([1e-3, 0, 0, 0, 0, 0]))
    assert np.linalg.norm(small[:3]) == pytest.approx(1.0)  # below the limit: untouched


# ------------------------------------------------------------------ 1-DoF master
def test_one_dof_split_axial_force_and_alignment():
    cov = diag_cov([10.0, 0.01, 0.01, 0.01, 0.01, 0.01])  # x uncertain
    f = settled("precision", cov)
    T = peg_at([1e-3, 1e-3, 0.0, 0.0, 0.0, 0.0], -0.01)
    assert f.axial_force(T) == 0.0  # axial gain 0 by default: the joystick gets no guidance force
    T_ref, k = f.alignment(axial_stiffness=3000.0)
    np.testing.assert_allclose(T_ref, T_WORLD_HOLE, atol=1e-12)
    np.testing.assert_allclose(k, [1000 / 101, 1000 / (1 + 1e-4), 3000.0, 2 / (1 + 1e-4), 2 / (1 + 1e-4), 2 / (1 + 1e-4)], rtol=1e-9)
    _, k = f.alignment(3000.0, floor=[50.0, 50.0, 0.0, 0.5, 0.5, 5.0])
    np.testing.assert_allclose(k[[0, 5]], [50.0, 5.0])
    # a weak axial spring toward the entry (from a config that asks for one) reaches the joystick
    g = settled("fixed", stiffness=[1000, 1000, 100, 2, 2, 2])
    assert g.axial_force(peg_at(np.zeros(6), -0.01)) == pytest.approx(1.0)  # 1 cm above: pulled in
    assert g.axial_force(peg_at(np.zeros(6), -1.0)) == pytest.approx(20.0)  # clipped at max_force_N


def test_alignment_before_any_estimate_needs_a_default():
    f = GuidanceField(GuidanceConfig())
    with pytest.raises(InputError, match=r"T_world_default: no valid estimate yet"):
        f.alignment(1000.0)
    T, k = f.alignment(1000.0, T_world_default=T_WORLD_PEG0)
    np.testing.assert_allclose(T, T_WORLD_PEG0)
    np.testing.assert_allclose(k, [0, 0, 1000.0, 0, 0, 0])
    with pytest.raises(InputError, match=r"floor: stiffness floor must be >= 0"):
        f.alignment(1000.0, floor=[-1, 0, 0, 0, 0, 0], T_world_default=T_WORLD_PEG0)


def test_field_rejects_bad_inputs():
    with pytest.raises(InputError, match=r"config: expected a GuidanceConfig, got dict"):
        GuidanceField({"mode": "fixed"})
    f = GuidanceField(GuidanceConfig())
    e = estimate(diag_cov([1.0] * 6))
    e.cov_hole = -np.eye(6)
    with pytest.raises(InputError, match=r"estimate\.cov_hole: covariance is not positive semi-definite"):
        f.update(e, T_WORLD_PEG0)


def test_compiled_error_matches_the_se3_reference_at_any_angle():
    rng = np.random.default_rng(7)
    f = settled()
    for angle in [0.0, 1e-9, 1e-4, 0.3, 2.0, math.pi - 1e-2, math.pi - 1e-5, math.pi]:
        for _ in range(5):
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            xi = np.concatenate([rng.normal(size=3) * 0.01, angle * axis])
            T = T_WORLD_HOLE @ se3.exp(xi)
            f.wrench(T)
            T_hp = se3.inv(T_WORLD_HOLE) @ T
            want = np.concatenate([T_hp[:3, 3], se3.so3_log(T_hp[:3, :3])])
            if angle > math.pi - 1e-4 and np.linalg.norm(f.error[3:] + want[3:]) < 1e-6:
                want[3:] = -want[3:]  # at pi both signs are the same rotation
            np.testing.assert_allclose(f.error, want, atol=1e-6 if angle > math.pi - 1e-2 else 1e-12)


def test_wrench_refuses_a_non_rigid_pose_or_bad_twist():
    f = settled()
    T = peg_at(np.zeros(6))
    T[0, 0] += 1e-3
    with pytest.raises(InputError, match=r"T_world_peg: rotation part is not orthonormal"):
        f.wrench(T)
    with pytest.raises(InputError, match=r"twist_peg_world: contains a non-finite value"):
        f.wrench(peg_at(np.zeros(6)), np.array([0, 0, np.nan, 0, 0, 0]))
    with pytest.raises(InputError, match=r"T_world_peg: expected shape \(4, 4\), got \(3, 3\)"):
        f.wrench(np.eye(3))


def test_gain_follows_a_shrinking_online_covariance():
    """As a camera approaches, the covariance shrinks (here sigma from 5 t to 0.1 t over 3 s at 100 Hz):
    the gain in use rises with it and stays within the rate limit's lag of the mapped covariance."""
    cfg = GuidanceConfig(max_gain_rate=2.0)
    f = GuidanceField(cfg)
    sig = np.geomspace(5.0, 0.1, 300)
    scales = []
    for k in range(3000):
        e = estimate(diag_cov([sig[k // 10]] * 6), tick=(k // 10) * 10)
        f.update(e, T_WORLD_PEG0)
        scales.append(f.scale[0])
        if k > 600:  # after the first ramp, the target moves slower than the rate limit
            np.testing.assert_allclose(f.scale_matrix, scale_matrix(cfg, e.cov_hole), atol=0.002 * 10)
    scales = np.array(scales)
    assert np.all(np.diff(scales) >= -1e-15)
    assert scales[-1] == pytest.approx(1 / 1.01, rel=1e-9) and scales[700] < 0.2


def test_the_estimators_estimate_is_taken_when_valid():
    from shared_control.estimation import Estimate, Flag

    T_ph = se3.inv(T_WORLD_PEG0) @ T_WORLD_HOLE
    out = Estimate(T_ph, diag_cov([0.01] * 6), np.eye(6), Flag.OK, 5, (0,))
    f = GuidanceField(GuidanceConfig(mode="fixed"))
    f.update(out, T_WORLD_PEG0)
    np.testing.assert_allclose(f.T_world_hole_est, T_WORLD_HOLE, atol=1e-12)
    assert np.any(f.target_scale_matrix != 0.0)
    missing = Estimate(None, None, np.zeros((6, 6)), Flag.MISSING, 15, (-1,))
    f.update(missing, T_WORLD_PEG0)
    assert np.all(f.target_scale_matrix == 0.0)
    f.update(out, T_WORLD_PEG0)
    stale = Estimate(T_ph, diag_cov([0.01] * 6), np.eye(6), Flag.STALE, 25, (300,))
    f.update(stale, T_WORLD_PEG0)
    assert np.all(f.target_scale_matrix == 0.0)


@pytest.mark.parametrize("mode", ["none", "fixed", "precision", "thesis"])
def test_field_target_is_the_mapping_of_each_mode(mode):
    rng = np.random.default_rng(17)
    A = rng.normal(size=(6, 6)) * TOL * 2.0
    cov = A.T @ A
    cfg = GuidanceConfig(mode=mode)
    f = GuidanceField(cfg)
    T_peg = peg_at([1e-3, 0, 0, 0, 0, 0], -0.02)
    f.update(Est(se3.inv(T_peg) @ T_WORLD_HOLE, cov), T_peg)
    np.testing.assert_allclose(f.target_scale_matrix, scale_matrix(cfg, cov, -0.02), atol=1e-12)
    assert f.has_reference == (mode != "none")
