"""SE(3) maps: group axioms, exp/log round trips, adjoint identities, Jacobians by finite differences.

Strategies include near-identity and near-pi rotations (as jaxlie's test utilities do), so the
Taylor branches of :mod:`shared_control.uncertainty.se3` and the quaternion log near pi are tested.
Every comparison also asserts the result is finite.
"""

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given
from hypothesis import strategies as st

from shared_control.errors import InputError
from shared_control.uncertainty import se3

# Angles that exercise every branch: zero, tiny (series), around the 1e-2 / 1e-1 switch points,
# ordinary, and just below pi (where log's axis is nearly ambiguous).
_ANGLES = st.one_of(
    st.just(0.0),
    st.floats(1e-12, 1e-6),
    st.floats(0.005, 0.2),
    st.floats(0.2, 3.0),
    st.floats(np.pi - 1e-3, np.pi - 1e-9),
)


@st.composite
def twists(draw, max_translation=2.0):
    axis = np.array(draw(st.lists(st.floats(-1, 1), min_size=3, max_size=3)))
    n = np.linalg.norm(axis)
    axis = np.array([0.0, 0.0, 1.0]) if n < 1e-3 else axis / n
    angle = draw(_ANGLES)
    rho = np.array(draw(st.lists(st.floats(-max_translation, max_translation), min_size=3, max_size=3)))
    return np.r_[rho, angle * axis]


def transforms():
    return twists().map(se3.exp)


def assert_close(a, b, atol=1e-10, rtol=0.0):
    a, b = np.asarray(a), np.asarray(b)
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(b))
    np.testing.assert_allclose(a, b, atol=atol, rtol=rtol)


def is_se3(T):
    R = T[:3, :3]
    return (
        np.allclose(R.T @ R, np.eye(3), atol=1e-12)
        and np.isclose(np.linalg.det(R), 1.0, atol=1e-12)
        and np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0])
    )


# ------------------------------------------------------------------------------- hat, vee, skew
@given(twists())
def test_hat_vee_round_trip_and_skew_is_cross(xi):
    assert_close(se3.vee(se3.hat(xi)), xi, atol=0)
    w = np.array([0.3, -1.1, 2.0])
    assert_close(se3.skew(xi[3:]) @ w, np.cross(xi[3:], w), atol=1e-14)


# ------------------------------------------------------------------------------ exp and log
@given(twists())
def test_exp_is_the_matrix_exponential_of_hat(xi):
    assert_close(se3.exp(xi), scipy.linalg.expm(se3.hat(xi)), atol=1e-12)
    assert is_se3(se3.exp(xi))


@given(twists())
def test_log_inverts_exp_for_angles_below_pi(xi):
    assert_close(se3.log(se3.exp(xi)), xi, atol=1e-9)


@given(transforms())
def test_exp_inverts_log(T):
    assert_close(se3.exp(se3.log(T)), T, atol=1e-12)


def test_log_at_exactly_pi_returns_an_angle_of_pi():
    T = se3.transform(se3.rot_x(np.pi), [0.1, 0.2, 0.3])
    xi = se3.log(T)
    assert np.isclose(np.linalg.norm(xi[3:]), np.pi)
    assert_close(se3.exp(xi), T, atol=1e-12)


def test_exp_and_log_of_identity_and_pure_translation_are_exact():
    assert np.array_equal(se3.exp(np.zeros(6)), np.eye(4))
    assert np.array_equal(se3.log(np.eye(4)), np.zeros(6))
    T = se3.transform(p=[1.0, -2.0, 3.0])
    assert_close(se3.log(T), [1.0, -2.0, 3.0, 0, 0, 0], atol=0)


def test_batched_maps_equal_their_single_versions():
    rng = np.random.default_rng(0)
    xi = rng.normal(size=(7, 6))
    T = se3.exp(xi)
    assert T.shape == (7, 4, 4)
    for k in range(7):
        assert_close(T[k], se3.exp(xi[k]), atol=0)
        assert_close(se3.log(T)[k], se3.log(T[k]), atol=0)
        assert_close(se3.adjoint(T)[k], se3.adjoint(T[k]), atol=0)
        assert_close(se3.inv(T)[k], se3.inv(T[k]), atol=0)


# -------------------------------------------------------------------------------- group axioms
@given(transforms(), transforms(), transforms())
def test_group_axioms(T1, T2, T3):
    assert_close((T1 @ T2) @ T3, T1 @ (T2 @ T3), atol=1e-12)  # associativity
    assert_close(T1 @ se3.inv(T1), np.eye(4), atol=1e-12)  # inverse
    assert_close(se3.inv(T1) @ T1, np.eye(4), atol=1e-12)
    assert_close(T1 @ np.eye(4), T1, atol=0)  # identity
    assert is_se3(T1 @ T2)  # closure
    assert_close(se3.inv(T1 @ T2), se3.inv(T2) @ se3.inv(T1), atol=1e-12)


@given(twists())
def test_exp_of_negated_twist_is_the_inverse(xi):
    assert_close(se3.exp(-xi), se3.inv(se3.exp(xi)), atol=1e-12)
    assert_close(se3.inv(se3.exp(xi)), np.linalg.inv(se3.exp(xi)), atol=1e-10)


def test_inverse_into_out_in_place_and_stacked():
    rng = np.random.default_rng(5)
    Ts = se3.exp(rng.normal(size=(7, 6)))
    want = se3.inv(Ts)
    assert np.array_equal(np.stack([se3.inv(T) for T in Ts]), want)  # one transform as in a stack
    out = np.full((4, 4), np.nan)
    assert se3.inv(Ts[0], out=out) is out and np.array_equal(out, want[0])
    T = Ts[1].copy()
    se3.inv(T, out=T)  # in place
    assert np.array_equal(T, want[1])
    outs = np.full((7, 4, 4), np.nan)
    se3.inv(Ts, out=outs)
    assert np.array_equal(outs, want)
    with pytest.raises(InputError, match=r"out: expected shape \(4, 4\) to match T, got \(3, 4\)"):
        se3.inv(Ts[0], out=np.empty((3, 4)))


@given(twists(), st.floats(-2.0, 2.0), st.floats(-2.0, 2.0))
def test_one_parameter_subgroup(xi, s, t):
    assert_close(se3.exp(s * xi) @ se3.exp(t * xi), se3.exp((s + t) * xi), atol=1e-9)


# ----------------------------------------------------------------------------------- adjoint
@given(transforms(), twists())
def test_adjoint_moves_a_twist_across_a_transform(T, xi):
    # T exp(xi) T^-1 = exp(Ad(T) xi), and T hat(xi) T^-1 = hat(Ad(T) xi) exactly.
    A = se3.adjoint(T)
    assert_close(T @ se3.hat(xi) @ se3.inv(T), se3.hat(A @ xi), atol=1e-11)
    assert_close(T @ se3.exp(xi) @ se3.inv(T), se3.exp(A @ xi), atol=1e-9)


@given(transforms(), transforms())
def test_adjoint_is_a_homomorphism_and_adjoint_inv_is_its_inverse(T1, T2):
    assert_close(se3.adjoint(T1 @ T2), se3.adjoint(T1) @ se3.adjoint(T2), atol=1e-11)
    assert_close(se3.adjoint_inv(T1), se3.adjoint(se3.inv(T1)), atol=1e-12)
    assert_close(se3.adjoint_inv(T1) @ se3.adjoint(T1), np.eye(6), atol=1e-11)


@given(twists())
def test_adjoint_of_exp_is_expm_of_curly(xi):
    assert_close(se3.adjoint(se3.exp(xi)), scipy.linalg.expm(se3.curly(xi)), atol=1e-9)


@given(twists(), twists())
def test_curly_is_the_lie_bracket(xi, eta):
    X, Y = se3.hat(xi), se3.hat(eta)
    assert_close(se3.hat(se3.curly(xi) @ eta), X @ Y - Y @ X, atol=1e-11)


def test_adjoint_inv_is_the_thesis_J_of_eq_3_11():
    # J(T) = [[R^T, R^T D^T], [0, R^T]], D = skew(p)   (thesis eq. 3.11)
    R = se3.rot_zyx(0.3, -0.4, 1.1)
    p = np.array([0.2, -0.7, 1.5])
    D = se3.skew(p)
    J = np.block([[R.T, R.T @ D.T], [np.zeros((3, 3)), R.T]])
    assert_close(se3.adjoint_inv(se3.transform(R, p)), J, atol=1e-15)


# ---------------------------------------------------------------------- Jacobians of SO(3)
@given(twists())
def test_left_jacobian_against_finite_differences(xi):
    # exp(phi + d) = exp(J_l(phi) d) exp(phi) + O(d^2): column k of J_l by central differences.
    phi = xi[3:]
    if np.linalg.norm(phi) > np.pi - 1e-3:  # the log's branch cut: differences leave the chart
        phi = phi * (np.pi - 0.1) / np.linalg.norm(phi)
    h = 1e-6
    J = np.empty((3, 3))
    R0t = se3.so3_exp(phi).T
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        J[:, k] = (se3.so3_log(se3.so3_exp(phi + d) @ R0t) - se3.so3_log(se3.so3_exp(phi - d) @ R0t)) / (2 * h)
    assert_close(se3.so3_left_jacobian(phi), J, atol=1e-7)


@given(twists())
def test_left_jacobian_series_and_inverse(xi):
    phi = xi[3:]
    if np.linalg.norm(phi) > 3.0:  # J_l is singular at 2 pi and ill-conditioned near it; stay within 3 rad
        phi = phi * 3.0 / np.linalg.norm(phi)
    J = se3.so3_left_jacobian(phi)
    K = se3.skew(phi)
    series = sum(np.linalg.matrix_power(K, n) / float(np.prod(np.arange(1, n + 2))) for n in range(30))
    assert_close(J, series, atol=1e-12)
    assert_close(se3.so3_left_jacobian_inv(phi) @ J, np.eye(3), atol=1e-10)
    # the translation of exp(xi) is J_l(phi) rho
    assert_close(se3.exp(np.r_[xi[:3], phi])[:3, 3], J @ xi[:3], atol=1e-12)


@given(twists())
def test_so3_exp_is_a_rotation_and_matches_expm(xi):
    R = se3.so3_exp(xi[3:])
    assert_close(R, scipy.linalg.expm(se3.skew(xi[3:])), atol=1e-12)
    assert_close(R.T @ R, np.eye(3), atol=1e-12)


@given(transforms())
def test_quaternion_has_unit_norm_nonnegative_w_and_rebuilds_the_rotation(T):
    q = se3.rotation_to_quaternion(T[:3, :3])
    assert np.isclose(np.linalg.norm(q), 1.0) and q[0] >= 0.0
    w, x, y, z = q
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    assert_close(R, T[:3, :3], atol=1e-12)


# ----------------------------------------------------------------------------- elementary
@pytest.mark.parametrize("rot, axis", [(se3.rot_x, 0), (se3.rot_y, 1), (se3.rot_z, 2)])
def test_elementary_rotations_are_exp_of_their_axis(rot, axis):
    phi = np.zeros(3)
    phi[axis] = 0.7
    assert_close(rot(0.7), se3.so3_exp(phi), atol=1e-15)


def test_rot_y_135_degrees_is_the_printed_thesis_matrix():
    # Thesis eq. 3.39 prints [[-0.7071, 0, 0.7071], [0, 1, 0], [-0.7071, 0, -0.7071]] (erratum 9.5).
    printed = np.array([[-0.7071, 0, 0.7071], [0, 1, 0], [-0.7071, 0, -0.7071]])
    assert_close(se3.rot_y(np.radians(135.0)), printed, atol=5e-5)
    assert not np.allclose(se3.rot_y(np.radians(225.0)), printed, atol=1e-2)


def test_rot_zyx_is_kuka_abc_order():
    a, b, c = 0.3, -0.2, 1.0
    assert_close(se3.rot_zyx(a, b, c), se3.rot_z(a) @ se3.rot_y(b) @ se3.rot_x(c), atol=0)
    # KUKA A about z first (extrinsic z-y-x read right to left): a pure A is a pure z rotation
    assert_close(se3.rot_zyx(a, 0, 0), se3.rot_z(a), atol=0)
