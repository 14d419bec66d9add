"""The compiled kernels of the slave controller against numpy/scipy references."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared_control.sim import _kernels as K
from shared_control.uncertainty.se3 import so3_exp, so3_log

# rotation vectors: near identity, generic, and near pi (the branches of the log)
_angles = st.one_of(st.floats(0.0, 1e-5), st.floats(1e-5, 3.0), st.floats(np.pi - 1e-3, np.pi - 1e-9))
_axes = st.tuples(*[st.floats(-1.0, 1.0)] * 3).filter(lambda v: np.linalg.norm(v) > 1e-3)


@settings(max_examples=300, deadline=None)
@given(_angles, _axes)
def test_rotation_log_inverts_the_exponential(angle, axis):
    phi = angle * np.asarray(axis) / np.linalg.norm(axis)
    R = so3_exp(phi)
    out = np.empty(3)
    K.rotation_log(R, out)
    assert np.all(np.isfinite(out))
    tol = 1e-6 if angle > np.pi - 1e-3 else 1e-9  # near pi the axis is ill-conditioned
    np.testing.assert_allclose(so3_exp(out), R, atol=tol)
    if angle < 3.0:
        np.testing.assert_allclose(out, so3_log(R), atol=1e-9)


@pytest.mark.parametrize("angle", [np.pi, np.pi - 1e-7, np.pi - 2e-6])
@pytest.mark.parametrize("axis", [(1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.3, -0.5, 0.8), (-0.7, 0.1, 0.2)])
def test_rotation_log_at_and_near_pi(angle, axis):
    phi = angle * np.asarray(axis) / np.linalg.norm(axis)
    R = so3_exp(phi)
    out = np.empty(3)
    K.rotation_log(R, out)
    assert abs(np.linalg.norm(out) - angle) < 1e-9
    np.testing.assert_allclose(so3_exp(out), R, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.booleans())
def test_jacobi_eigen_decomposition_matches_eigh(seed, warm):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(6, 6))
    S = A @ A.T * 10.0 ** rng.uniform(-4, 2) + 1e-6 * np.eye(6)  # spans task inertias of 1e-2..1e6
    V = np.eye(6)
    w_ref, V_ref = np.linalg.eigh(S)
    if warm:  # the previous tick's basis, slightly off
        V = np.linalg.qr(V_ref + 1e-3 * rng.normal(size=(6, 6)))[0]
    w = np.empty(6)
    K.sym_eig6(S.copy(), V, w)
    np.testing.assert_allclose(V @ np.diag(w) @ V.T, S, atol=1e-10 * np.abs(S).max())
    np.testing.assert_allclose(V.T @ V, np.eye(6), atol=1e-12)
    np.testing.assert_allclose(np.sort(w), w_ref, atol=1e-10 * np.abs(w_ref).max())


def test_is_rigid_transform():
    T = np.eye(4)
    T[:3, :3] = so3_exp(np.array([0.3, -0.2, 1.0]))
    T[:3, 3] = [1.0, 2.0, 3.0]
    assert K.is_rigid_transform(T, 1e-6)
    for bad in (np.diag([1.0, 1.0, -1.0, 1.0]), np.diag([1.1, 1.0, 1.0, 1.0]), np.full((4, 4), np.nan)):
        assert not K.is_rigid_transform(bad, 1e-6)
    T2 = T.copy()
    T2[3, 0] = 1e-3
    assert not K.is_rigid_transform(T2, 1e-6)


def test_support_sensor_to_wrench_balances_a_body_at_rest():
    rng = np.random.default_rng(1)
    R = so3_exp(rng.normal(size=3))
    p_s, com, point = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    weight = np.array([0.0, 0.0, -19.62])
    f_other, t_other_about_point = rng.normal(size=3), rng.normal(size=3)  # what the partner receives
    # the body receives -f_other at the partner, weight at com, and the support (f_s, t_s about p_s)
    f_support = f_other - weight
    t_support = (t_other_about_point + np.cross(point - p_s, f_other)) - np.cross(com - p_s, weight)
    out = np.empty(6)
    K.support_to_wrench(R.T @ f_support, R.T @ t_support, R.ravel(), p_s, weight, com, point, out)
    np.testing.assert_allclose(out, np.concatenate([f_other, t_other_about_point]), atol=1e-12)


def test_the_controller_turns_the_peg_on_so3():
    from shared_control.sim.world import World

    w = World()
    w.set_stiffness([3000.0] * 3 + [250.0] * 3, immediately=True)
    T = w.T_world_peg_true()
    target = T.copy()
    target[:3, :3] = T[:3, :3] @ so3_exp(np.array([0.0, 0.0, 1.2]))  # 69 deg about the peg's axis
    w.set_setpoint(target)
    w.step(1500)
    E = w.T_world_peg_true()[:3, :3].T @ target[:3, :3]
    assert np.linalg.norm(so3_log(E)) < 1e-4
    np.testing.assert_allclose(w.T_world_peg_true()[:3, 3], T[:3, 3], atol=2e-4)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_the_cholesky_inverse_of_a_mobility_matches_numpy_and_refuses_an_indefinite_matrix(seed):
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(6, 9))
    A = J @ J.T * 10.0 ** rng.uniform(-3, 3)  # a J M^-1 J^T of one scale or another
    out = np.full((6, 6), np.nan)
    assert K._spd_inv6(A.copy(), out)
    np.testing.assert_allclose(out @ A, np.eye(6), atol=1e-8 * np.linalg.cond(A) ** 0.5 + 1e-10)
    B = A.copy()
    B[5, 5] = -1.0  # no longer positive definite: refused, the output untouched
    out[:] = 7.0
    assert not K._spd_inv6(B, out)
    assert np.all(out == 7.0)
