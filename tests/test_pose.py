"""The uncertain pose: construction in units, immutability, inverse, sampling, frames, pytransform3d.

Monte-Carlo tolerances: a sample variance from n Gaussian draws has relative standard deviation
sqrt(2 / n); with n = 20,000 that is 1 %, so 5 % is a five-sigma bound (seeded, so deterministic).
"""

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from shared_control.errors import FrameError, InputError, InputTypeError, UnitError
from shared_control.uncertainty import se3
from shared_control.uncertainty.compound import compose
from shared_control.uncertainty.pose import UncertainPose

N_MC = 20_000
MC_RTOL = 5.0 * np.sqrt(2.0 / N_MC)  # five sigma of a variance estimate

# Thesis eq. 2.14: hand-eye covariance in mm^2, mm deg, deg^2 (positive definite).
HAND_EYE_MM_DEG = np.array(
    [
        [0.1930, -0.0000, 0.0000, 0.0016, -0.0009, -0.0029],
        [-0.0000, 0.3897, -0.0000, 0.0293, -0.0000, 0.0047],
        [0.0000, -0.0000, 0.0139, -0.0024, -0.0005, -0.0003],
        [0.0016, 0.0293, -0.0024, 2.2843, -0.0003, 0.2861],
        [-0.0009, -0.0000, -0.0005, -0.0003, 0.1856, -0.0248],
        [-0.0029, 0.0047, -0.0003, 0.2861, -0.0248, 0.2740],
    ]
)


def random_cov(rng, sig_m=0.01, sig_rad=0.05):
    A = rng.normal(size=(6, 6)) * np.r_[[sig_m] * 3, [sig_rad] * 3][:, None]
    return A @ A.T / 6.0


def random_pose(rng, **frames):
    T = se3.exp(np.r_[rng.normal(size=3), rng.normal(size=3)])
    return UncertainPose(T, random_cov(rng), **frames)


def sample_cov(x):
    return x.T @ x / x.shape[0]  # zero-mean by construction


def assert_cov_close(est, ref, rtol):
    """Entrywise agreement scaled by sqrt(ref_ii ref_jj): the scale of a covariance estimate's error."""
    d = np.sqrt(np.diag(ref))
    assert np.all(np.isfinite(est))
    assert np.all(np.abs(est - ref) <= rtol * np.outer(d, d) + 1e-15), (est, ref)


# ----------------------------------------------------------------------------- construction
def test_from_cov_in_mm_and_deg_gives_si():
    p = UncertainPose.from_cov(np.eye(4), HAND_EYE_MM_DEG, length_unit="mm", angle_unit="deg")
    d2r = np.pi / 180.0
    assert np.isclose(p.cov[0, 0], 0.1930e-6)  # mm^2 -> m^2
    assert np.isclose(p.cov[3, 3], 2.2843 * d2r**2)  # deg^2 -> rad^2
    assert np.isclose(p.cov[1, 3], 0.0293e-3 * d2r)  # mm deg -> m rad
    np.testing.assert_allclose(p.cov_in("mm", "deg"), HAND_EYE_MM_DEG, atol=1e-14)


def test_from_std_squares_standard_deviations():
    # Erratum 9.2: 0.3 mm standard deviation is 0.09 mm^2 on the diagonal.
    p = UncertainPose.from_std(np.eye(4), [0.3, 0.3, 0.3, 1.0, 1.0, 1.0], length_unit="mm", angle_unit="deg")
    np.testing.assert_allclose(np.diag(p.cov), [0.09e-6] * 3 + [np.radians(1.0) ** 2] * 3, rtol=1e-14)
    np.testing.assert_allclose(p.std, [0.3e-3] * 3 + [np.radians(1.0)] * 3, rtol=1e-14)


def test_translation_unit_scales_the_mean_only():
    T = se3.transform(p=[100.0, -20.0, 5.0])
    p = UncertainPose.from_cov(T, np.eye(6), length_unit="m", translation_unit="mm")
    np.testing.assert_allclose(p.p, [0.1, -0.02, 0.005])
    np.testing.assert_allclose(p.cov, np.eye(6))
    q = UncertainPose.from_cov(T, np.eye(6), length_unit="mm", angle_unit="deg")
    np.testing.assert_allclose(q.p, [0.1, -0.02, 0.005])  # translation_unit defaults to length_unit


def test_from_vector_kuka_abc_in_mm_and_deg():
    # Thesis Table 2.6, run 1: X, Y, Z [mm], RotZ, RotY, RotX [deg] (KUKA A, B, C).
    row = [-54.5230, 167.2360, 972.0440, -90.8370, -0.4370, -81.4010]
    p = UncertainPose.from_vector(row, std=[0.19, 0.54, 0.35, 0.07, 0.18, 0.11], rotation="zyx",
                                  length_unit="mm", angle_unit="deg")
    np.testing.assert_allclose(p.p, np.array(row[:3]) * 1e-3)
    np.testing.assert_allclose(p.R, se3.rot_zyx(*np.radians(row[3:])), atol=1e-15)
    np.testing.assert_allclose(p.std, np.r_[np.array([0.19, 0.54, 0.35]) * 1e-3, np.radians([0.07, 0.18, 0.11])])


def test_from_vector_rotvec():
    v = [0.1, 0.2, 0.3, 0.0, 0.0, 90.0]
    p = UncertainPose.from_vector(v, cov=np.zeros((6, 6)), angle_unit="deg")
    np.testing.assert_allclose(p.R, se3.rot_z(np.pi / 2), atol=1e-15)
    np.testing.assert_allclose(p.p, [0.1, 0.2, 0.3])


def test_identity_and_repr():
    p = UncertainPose.identity("a", "b")
    assert np.array_equal(p.T, np.eye(4)) and np.array_equal(p.cov, np.zeros((6, 6)))
    assert "T_a_b" in repr(p) and p.cov_frame == "b"


# ----------------------------------------------------------------------------- immutability
def test_arrays_are_copied_and_read_only():
    T = se3.transform(se3.rot_x(0.3), [1.0, 2.0, 3.0])
    C = np.eye(6) * 1e-4
    p = UncertainPose(T, C, "a", "b")
    T[0, 3] = 99.0
    C[0, 0] = 99.0
    assert p.T[0, 3] == 1.0 and p.cov[0, 0] == 1e-4  # copied in
    for arr in (p.T, p.cov, p.R, p.p):
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 0.0
    for arr in (p.T, p.cov):
        with pytest.raises(ValueError, match="cannot set WRITEABLE flag"):
            arr.setflags(write=True)  # not even on purpose
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.T = np.eye(4)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.child = "c"


# ----------------------------------------------------------------------------------- inverse
def test_inverse_is_exact_for_gaussian_exponential_coordinates():
    rng = np.random.default_rng(1)
    p = random_pose(rng, parent="a", child="b")
    q = p.inverse()
    assert (q.parent, q.child) == ("b", "a")
    np.testing.assert_allclose(q.T, np.linalg.inv(p.T), atol=1e-12)
    draws = p.sample(np.random.default_rng(2), N_MC)
    errors = se3.log(se3.inv(q.T) @ se3.inv(draws))  # local errors of the inverted samples
    # Exact, sample by sample: (T exp(xi))^-1 = T^-1 exp(-Ad(T) xi).
    xi = p.sample_errors(np.random.default_rng(2), N_MC)
    np.testing.assert_allclose(errors, -xi @ se3.adjoint(p.T).T, atol=1e-9)
    assert_cov_close(sample_cov(errors), q.cov, MC_RTOL)


def test_inverse_twice_is_the_identity_map():
    p = random_pose(np.random.default_rng(3), parent="a", child="b")
    pp = p.inverse().inverse()
    np.testing.assert_allclose(pp.T, p.T, atol=1e-12)
    np.testing.assert_allclose(pp.cov, p.cov, rtol=1e-10, atol=1e-16)
    assert (pp.parent, pp.child) == ("a", "b")


# ---------------------------------------------------------------------------------- sampling
def test_exp_sampling_has_the_covariance_in_exponential_coordinates():
    p = random_pose(np.random.default_rng(4))
    draws = p.sample(np.random.default_rng(5), N_MC, method="exp")
    R = draws[:, :3, :3]
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    assert_cov_close(sample_cov(se3.log(se3.inv(p.T) @ draws)), p.cov, MC_RTOL)


def test_linear_sampling_is_the_thesis_first_order_form_with_the_same_draws():
    p = random_pose(np.random.default_rng(6))
    lin = p.sample(np.random.default_rng(7), 500, method="linear")
    xi = p.sample_errors(np.random.default_rng(7), 500)
    np.testing.assert_allclose(lin, p.T @ (np.eye(4) + se3.hat(xi)), atol=1e-14)
    # ... and its rotations are not orthonormal (the thesis's linearisation)
    R = lin[:, :3, :3]
    assert np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max() > 1e-4
    ex = p.sample(np.random.default_rng(7), 500, method="exp")
    np.testing.assert_allclose(ex, p.T @ se3.exp(xi), atol=1e-14)


def test_same_seed_same_draws_other_seed_other_draws():
    p = random_pose(np.random.default_rng(8))
    a = p.sample(np.random.default_rng(42), 10)
    b = p.sample(np.random.default_rng(42), 10)
    c = p.sample(np.random.default_rng(43), 10)
    assert np.array_equal(a, b) and not np.allclose(a, c)


def test_singular_covariance_samples_stay_in_its_range():
    C = np.zeros((6, 6))
    C[1, 1] = 1e-4
    C[5, 5] = 1e-3
    C[1, 5] = C[5, 1] = 2e-4
    p = UncertainPose(np.eye(4), C)
    xi = p.sample_errors(np.random.default_rng(9), N_MC)
    assert np.abs(xi[:, [0, 2, 3, 4]]).max() < 1e-15
    assert_cov_close(sample_cov(xi), C, MC_RTOL)


def test_position_covariance_in_the_parent_frame():
    # Small errors: the sampled origins scatter as R S_tt R^T around p (first order; errors 1e-4 m,
    # so the second-order terms are ~1e-4 relative, far below the 5 % Monte-Carlo bound).
    rng = np.random.default_rng(15)
    p = UncertainPose(se3.exp(rng.normal(size=6)), random_cov(rng, 1e-4, 1e-4))
    origins = p.sample(np.random.default_rng(16), N_MC)[:, :3, 3] - p.p
    assert_cov_close(sample_cov(origins), p.cov_position_parent(), MC_RTOL)


def test_scaled_multiplies_the_covariance():
    p = random_pose(np.random.default_rng(10), parent="a", child="b")
    q = p.scaled(2.5)
    np.testing.assert_allclose(q.cov, 2.5 * p.cov)
    assert np.array_equal(q.T, p.T) and (q.parent, q.child) == ("a", "b")
    assert np.array_equal(p.scaled(0).cov, np.zeros((6, 6)))


# ------------------------------------------------------------------------------------ frames
def test_compose_checks_frames():
    rng = np.random.default_rng(11)
    a, b = random_pose(rng, parent="w", child="a"), random_pose(rng, parent="a", child="b")
    ab = compose(a, b)
    assert (ab.parent, ab.child) == ("w", "b")
    with pytest.raises(FrameError, match=r"cannot compound T_w_a with T_c_b: frame 'a' is not 'c'"):
        compose(a, b.with_frames("c", "b"))
    # unnamed frames are not checked
    compose(a.with_frames(None, None), b.with_frames("c", "b"))


# ----------------------------------------------------------------------------- pytransform3d
pt = pytest.importorskip("pytransform3d.transformations")
ptu = pytest.importorskip("pytransform3d.uncertainty")


@given(st.integers(0, 2**32 - 1))
def test_to_pytransform3d_describes_the_same_samples(seed):
    # Draw our local errors, build the samples in pytransform3d's convention with its own
    # exponential map from the converted twist, and compare to ours: identical poses.
    rng = np.random.default_rng(seed)
    p = random_pose(rng)
    A2B, cov_g = p.to_pytransform3d()
    xi = p.sample_errors(rng, 5)
    xi_g = (xi @ se3.adjoint(p.T).T)[:, [3, 4, 5, 0, 1, 2]]  # [omega, v], global
    for k in range(5):
        ours = p.T @ se3.exp(xi[k])
        theirs = pt.transform_from_exponential_coordinates(xi_g[k]) @ A2B
        np.testing.assert_allclose(theirs, ours, atol=1e-12)
    back = UncertainPose.from_pytransform3d(A2B, cov_g)
    np.testing.assert_allclose(back.cov, p.cov, rtol=1e-9, atol=1e-15)


def test_pytransform3d_covariance_matches_its_own_sampling():
    # Sample in pytransform3d's convention with numpy and its exponential map; our converted
    # covariance must describe those samples' local errors (Monte-Carlo, five sigma).
    rng = np.random.default_rng(12)
    p = random_pose(rng)
    A2B, cov_g = p.to_pytransform3d()
    xi_g = rng.multivariate_normal(np.zeros(6), cov_g, size=N_MC)
    draws = np.stack([pt.transform_from_exponential_coordinates(x) for x in xi_g[:4000]]) @ A2B
    local = se3.log(se3.inv(p.T) @ draws)
    assert_cov_close(sample_cov(local), p.cov, 5.0 * np.sqrt(2.0 / 4000))


def test_pytransform3d_invert_agrees_with_inverse():
    p = random_pose(np.random.default_rng(13))
    A2B, cov_g = p.to_pytransform3d()
    B2A, cov_g_inv = ptu.invert_uncertain_transform(A2B, cov_g)
    q = UncertainPose.from_pytransform3d(B2A, cov_g_inv)
    np.testing.assert_allclose(q.T, p.inverse().T, atol=1e-12)
    np.testing.assert_allclose(q.cov, p.inverse().cov, rtol=1e-9, atol=1e-15)


def test_pytransform3d_concat_agrees_with_first_order_compose_for_small_errors():
    # pytransform3d's concat is fourth order; with 1e-3 sigmas the orders differ by O(sigma^2).
    rng = np.random.default_rng(14)
    a = UncertainPose(se3.exp(rng.normal(size=6)), random_cov(rng, 1e-3, 1e-3))
    b = UncertainPose(se3.exp(rng.normal(size=6)), random_cov(rng, 1e-3, 1e-3))
    ab = compose(a, b)
    Ta, Ca = a.to_pytransform3d()
    Tb, Cb = b.to_pytransform3d()
    T, C = ptu.concat_globally_uncertain_transforms(Tb, Cb, Ta, Ca)  # B2C (= a) left-multiplies A2B (= b)
    theirs = UncertainPose.from_pytransform3d(T, C)
    np.testing.assert_allclose(theirs.T, ab.T, atol=1e-12)
    d = np.sqrt(np.diag(ab.cov))
    assert np.abs(theirs.cov - ab.cov).max() / np.outer(d, d).max() < 1e-2


# ------------------------------------------------------------------------------- bad input
NOT_ORTHO = se3.transform(np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        (dict(T=NOT_ORTHO), InputError, r"^T: rotation part is not orthonormal \(max \|R\^T R - I\| = 0\.1"),
        (dict(T=np.diag([1.0, 1.0, -1.0, 1.0])), InputError, r"^T: rotation part has determinant -1, a rotation needs \+1"),
        (dict(T=np.r_[np.eye(4)[:3], [[0, 0, 1, 1]]]), InputError, r"^T: last row must be \[0 0 0 1\], got \[0\.0, 0\.0, 1\.0, 1\.0\]"),
        (dict(T=np.eye(3)), InputError, r"^T: expected shape \(4, 4\), got \(3, 3\)"),
        (dict(T="eye"), InputTypeError, r"^T: expected an array of numbers, got str"),
        (dict(T=np.eye(4), cov=np.triu(np.ones((6, 6)))), InputError, r"^cov: covariance is not symmetric"),
        (dict(T=np.eye(4), cov=-np.eye(6)), InputError, r"^cov: covariance is not positive semi-definite \(smallest eigenvalue -1\)"),
        (dict(T=np.eye(4), cov=np.diag([1, 1, 1, 1, 1, np.nan])), InputError,
         r"^cov: contains a non-finite value \(nan\) at index \(5, 5\)"),
        (dict(T=np.eye(4), cov=np.eye(3)), InputError, r"^cov: expected shape \(6, 6\), got \(3, 3\)"),
        (dict(T=np.eye(4), parent=""), InputError, r"^parent: a frame name must be a non-empty string or None, got ''"),
        (dict(T=np.eye(4), child=3), InputError, r"^child: a frame name must be a non-empty string or None, got 3"),
    ],
)
def test_bad_construction_names_the_argument(kwargs, error, match):
    with pytest.raises(error, match=match):
        UncertainPose(**kwargs)


@pytest.mark.parametrize(
    "call, error, match",
    [
        (lambda: UncertainPose.from_cov(np.eye(4), np.eye(6), length_unit="inch"), UnitError,
         r"^length_unit: unknown length unit 'inch'; allowed: m, mm, cm, um"),
        (lambda: UncertainPose.from_cov(np.eye(4), np.eye(6), angle_unit="grad"), UnitError,
         r"^angle_unit: unknown angle unit 'grad'; allowed: rad, deg, mrad"),
        (lambda: UncertainPose.from_cov(np.eye(4), np.eye(6), translation_unit="ft"), UnitError,
         r"^translation_unit: unknown length unit 'ft'"),
        (lambda: UncertainPose.from_std(np.eye(4), [1, 1, 1, 1, 1, -1]), InputError,
         r"^std: standard deviations must be >= 0, got \[1\.0, 1\.0, 1\.0, 1\.0, 1\.0, -1\.0\]"),
        (lambda: UncertainPose.from_std(np.eye(4), [1, 1, 1]), InputError, r"^std: expected shape \(6,\), got \(3,\)"),
        (lambda: UncertainPose.from_vector([0] * 6), InputError, r"give exactly one of cov= and std="),
        (lambda: UncertainPose.from_vector([0] * 6, cov=np.eye(6), std=np.ones(6)), InputError, r"give exactly one"),
        (lambda: UncertainPose.from_vector([0] * 6, std=np.ones(6), rotation="xyz"), InputError,
         r"^rotation: unknown parameterisation 'xyz'; allowed: 'rotvec', 'zyx'"),
        (lambda: UncertainPose.from_pytransform3d(NOT_ORTHO, np.eye(6)), InputError, r"^A2B: rotation part is not orthonormal"),
        (lambda: UncertainPose.identity().sample(np.random.default_rng(0), 0), InputError,
         r"^n: expected a whole number >= 1, got 0"),
        (lambda: UncertainPose.identity().sample(np.random.default_rng(0), "3"), InputError,
         r"^n: expected a whole number >= 1, got '3'"),
        (lambda: UncertainPose.identity().sample(np.random.default_rng(0), float("nan")), InputError,
         r"^n: expected a whole number >= 1, got nan"),
        (lambda: UncertainPose.identity().sample(0, 3), InputError, r"^rng: expected a numpy\.random\.Generator, got int"),
        (lambda: UncertainPose.identity().sample(np.random.default_rng(0), 3, method="cubic"), InputError,
         r"^method: unknown sampling method 'cubic'; allowed: 'exp', 'linear'"),
        (lambda: UncertainPose.identity().scaled(-1.0), InputError, r"^alpha: expected a finite number >= 0, got -1\.0"),
        (lambda: UncertainPose.identity().cov_in("yd"), UnitError, r"^length_unit: unknown length unit 'yd'"),
    ],
)
def test_bad_arguments_name_the_argument(call, error, match):
    with pytest.raises(error, match=match):
        call()
