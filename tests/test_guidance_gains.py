"""The covariance-to-gain mapping of the guidance fixture, and its configuration's checks."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared_control.errors import InputError, InputTypeError
from shared_control.guidance import GuidanceConfig, fixture_covariance, gain_matrix, scale_matrix

TOL = np.array([2.5e-4, 2.5e-4, 1e-3, 0.01, 0.01, 0.02])
K_NOM = np.array([1000.0, 1000.0, 0.0, 2.0, 2.0, 2.0])


def cfg(mode="precision", **kw):
    return GuidanceConfig(mode=mode, **kw)


def diag_cov(sigma_over_tol):
    """A diagonal covariance with standard deviations ``sigma_over_tol * TOL``."""
    return np.diag((np.asarray(sigma_over_tol, dtype=float) * TOL) ** 2)


def psd_eigs(A):
    return np.linalg.eigvalsh(0.5 * (A + A.T))


# ----------------------------- the two specified numbers: sigma = tolerance / 10 and 10 x tolerance
def test_tight_covariance_is_within_one_percent_of_fixed():
    K_fixed = gain_matrix(cfg("fixed"), np.zeros((6, 6)))
    np.testing.assert_array_equal(K_fixed, np.diag(K_NOM))
    K = gain_matrix(cfg(), diag_cov([0.1] * 6))  # sigma = tolerance / 10
    assert np.all(np.abs(K - K_fixed) <= 0.01 * np.sqrt(np.outer(K_NOM, K_NOM)) + 1e-12)
    assert np.all(np.diag(K)[K_NOM > 0] / K_NOM[K_NOM > 0] >= 0.99)


def test_sigma_ten_times_tolerance_is_under_ten_percent():
    K = gain_matrix(cfg(), diag_cov([10.0] * 6))
    ratio = np.diag(K)[K_NOM > 0] / K_NOM[K_NOM > 0]
    np.testing.assert_allclose(ratio, 1.0 / 101.0, rtol=1e-12)  # 1 / (1 + sigma^2 / t^2)
    assert np.all(ratio < 0.10)
    assert np.max(psd_eigs(np.diag(K_NOM) * 0.10 - K)) > 0 and np.min(psd_eigs(np.diag(K_NOM) * 0.10 - K)) >= -1e-12


def test_half_gain_at_the_tolerance():
    S = scale_matrix(cfg(), diag_cov([1.0] * 6))
    np.testing.assert_allclose(np.diag(S)[[0, 1, 3, 4, 5]], 0.5, rtol=1e-12)


# ------------------------------------------------------------------ per direction
def test_uncertain_along_x_only_weakens_x_only():
    K = gain_matrix(cfg(), diag_cov([10.0, 0.01, 0.01, 0.01, 0.01, 0.01]))
    assert K[0, 0] < 0.01 * K_NOM[0]
    np.testing.assert_allclose(np.diag(K)[[1, 3, 4, 5]], K_NOM[[1, 3, 4, 5]], rtol=1e-3)
    off = K - np.diag(np.diag(K))
    assert np.abs(off).max() == 0.0  # a diagonal covariance gives a diagonal gain


def test_correlated_lateral_covariance_is_handled_in_its_eigenbasis():
    a = np.deg2rad(30.0)
    u, v = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
    C = np.zeros((6, 6))
    C[:2, :2] = (10 * TOL[0]) ** 2 * np.outer(u, u) + (0.01 * TOL[0]) ** 2 * np.outer(v, v)
    C[3:, 3:] = np.diag((0.01 * TOL[3:]) ** 2)
    K = gain_matrix(cfg(), C)
    du, dv = np.zeros(6), np.zeros(6)
    du[:2], dv[:2] = u, v
    assert du @ K @ du / K_NOM[0] == pytest.approx(1 / 101, rel=1e-9)  # weak along the uncertain direction
    assert dv @ K @ dv / K_NOM[0] == pytest.approx(1 / (1 + 1e-4), rel=1e-9)  # nominal across it
    assert np.linalg.norm(K @ du) < 0.011 * K_NOM[0]  # no force along or from it
    # the axis-aligned view mixes both: neither x nor y alone is "the" uncertain one
    assert 0.2 < K[0, 0] / K_NOM[0] < 0.8 and 0.2 < K[1, 1] / K_NOM[1] < 0.8


def test_translation_rotation_correlation_follows_the_formula():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 6)) * TOL
    C = A.T @ A  # fully correlated, a few tolerances wide
    c = cfg()
    w = 1 / TOL
    g = [0, 1, 3, 4, 5]
    Z = (C * np.outer(w, w))[np.ix_(g, g)]
    S = np.zeros((6, 6))
    S[np.ix_(g, g)] = np.linalg.inv(np.eye(5) + Z)
    np.testing.assert_allclose(scale_matrix(c, C), S, atol=1e-12)
    np.testing.assert_allclose(gain_matrix(c, C), S * np.sqrt(np.outer(K_NOM, K_NOM)), atol=1e-9)


def test_free_axis_uncertainty_does_not_weaken_the_lateral_gain():
    C = diag_cov([0.01, 0.01, 100.0, 0.01, 0.01, 0.01])
    C[0, 2] = C[2, 0] = 0.99 * np.sqrt(C[0, 0] * C[2, 2])  # depth error strongly correlated with x
    K = gain_matrix(cfg(), C)
    assert K[0, 0] / K_NOM[0] > 0.999  # x is known to 0.01 t: its marginal is what matters
    assert np.all(K[2] == 0.0) and np.all(K[:, 2] == 0.0)


def test_depth_moves_tilt_uncertainty_into_lateral_uncertainty():
    C = diag_cov([0.01, 0.01, 0.01, 1.0, 0.01, 0.01])  # tilt about x as uncertain as its tolerance
    s = -0.05
    Ce = fixture_covariance(C, s)
    assert Ce[1, 1] == pytest.approx(C[1, 1] + s**2 * C[3, 3], rel=1e-12)  # y moves by -s phi_x
    assert Ce[1, 3] == pytest.approx(-s * C[3, 3], rel=1e-12)
    K0 = gain_matrix(cfg(), C, 0.0)
    assert K0[1, 1] / K_NOM[1] > 0.999
    # 50 mm up the axis a 10 mrad tilt is 0.5 mm = 2 t sideways, correlated with the tilt: in
    # tolerance units Z[(y, rx)] = [[4, 2], [2, 1]], one uncertain direction u = (2, 1)/sqrt 5 with
    # lambda = 5, so S = I - (5/6) u u^T: 1/6 along u, 1/3 for y alone (a y shift at fixed tilt
    # is partly along u), 1 across u
    S1 = scale_matrix(cfg(), C, s)
    u = np.zeros(6)
    u[[1, 3]] = np.array([2.0, 1.0]) / np.sqrt(5.0)
    assert u @ S1 @ u == pytest.approx(1 / 6, rel=1e-3)
    assert S1[1, 1] == pytest.approx(1 / 3, rel=1e-3)
    assert gain_matrix(cfg(), C, s)[1, 1] / K_NOM[1] == pytest.approx(1 / 3, rel=1e-3)


def test_unit_consistency_under_a_change_of_length_unit():
    rng = np.random.default_rng(5)
    A = rng.normal(size=(6, 6)) * TOL
    C = A.T @ A
    d = np.array([1e3] * 3 + [1.0] * 3)  # metres -> millimetres
    c_m = cfg(stiffness=K_NOM, tolerance=TOL)
    # stiffness in N/mm and N mm/rad is k / 1e3 and k * 1e3
    c_mm = cfg(stiffness=K_NOM * np.array([1e-3] * 3 + [1e3] * 3), tolerance=TOL * d)
    C_mm = C * np.outer(d, d)
    np.testing.assert_allclose(scale_matrix(c_mm, C_mm), scale_matrix(c_m, C), atol=1e-12)
    e = rng.normal(size=6) * TOL
    f_m = gain_matrix(c_m, C) @ e  # [N, Nm]
    f_mm = gain_matrix(c_mm, C_mm) @ (e * d)  # [N, N mm]
    np.testing.assert_allclose(f_mm, f_m * np.array([1.0] * 3 + [1e3] * 3), rtol=1e-9, atol=1e-15)


# ------------------------------------------------------------------ properties over random covariances
@st.composite
def covariances(draw):
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    rank = draw(st.integers(1, 6))
    log_scale = draw(st.floats(-3.0, 3.0))
    A = rng.normal(size=(rank, 6)) * TOL * 10.0**log_scale
    if draw(st.booleans()):  # also near-identity and anisotropic ones
        A = A * 10.0 ** rng.uniform(-3, 3, size=6)
    return A.T @ A


@settings(max_examples=150, deadline=None)
@given(covariances(), st.floats(-0.1, 0.05), st.sampled_from(["precision", "thesis"]))
def test_gain_is_between_zero_and_nominal(C, depth, mode):
    c = cfg(mode)
    K = gain_matrix(c, C, depth)
    assert np.all(np.isfinite(K))
    np.testing.assert_allclose(K, K.T, atol=1e-12)
    scale = K_NOM.max()
    assert psd_eigs(K).min() >= -1e-9 * scale
    assert psd_eigs(np.diag(K_NOM) - K).min() >= -1e-9 * scale
    S = scale_matrix(c, C, depth)
    assert psd_eigs(S).min() >= -1e-12 and psd_eigs(np.eye(6) - S).min() >= -1e-12


@settings(max_examples=100, deadline=None)
@given(covariances(), covariances(), st.floats(1e-6, 1e-1), st.sampled_from(["precision", "thesis"]))
def test_scale_is_lipschitz_in_the_normalised_covariance(C, E, eps, mode):
    """``||S(C + dC) - S(C)||_F <= ||W dC W||_F``: continuous, with constant 1 (f' is at most 1)."""
    c = cfg(mode)
    w = 1 / TOL
    En = E * np.outer(w, w)
    dC = E * (eps / np.linalg.norm(En))
    dS = np.linalg.norm(scale_matrix(c, C + dC) - scale_matrix(c, C))
    assert dS <= eps * (1 + 1e-6) + 1e-12


def test_limits_nominal_and_none():
    c = cfg()
    np.testing.assert_allclose(scale_matrix(c, np.zeros((6, 6))), np.diag([1, 1, 0, 1, 1, 1.0]), atol=0)
    assert np.abs(scale_matrix(c, diag_cov([1e4] * 6))).max() < 1e-7
    assert np.all(gain_matrix(cfg("none"), diag_cov([0.01] * 6)) == 0.0)
    np.testing.assert_array_equal(gain_matrix(cfg("fixed"), diag_cov([100.0] * 6)), np.diag(K_NOM))


# ------------------------------------------------------------------ the thesis's literal form
def test_thesis_mode_is_proportional_to_the_precision_where_looser_than_tolerance():
    rng = np.random.default_rng(11)
    A = rng.normal(size=(6, 6))
    C = (A.T @ A + 6 * np.eye(6)) * np.outer(TOL, TOL) * 4.0  # every eigenvalue of W C W above 1
    assert np.linalg.eigvalsh(C / np.outer(TOL, TOL)).min() > 1.0
    K = gain_matrix(cfg("thesis"), C)
    P = np.linalg.inv(C)
    np.testing.assert_allclose(K, P * np.outer(np.sqrt(K_NOM) * TOL, np.sqrt(K_NOM) * TOL), rtol=1e-9, atol=1e-12)


def test_thesis_mode_is_clipped_at_nominal():
    K = gain_matrix(cfg("thesis"), diag_cov([0.5] * 6))  # tighter than tolerance: nominal, not 4x
    np.testing.assert_allclose(K, np.diag(K_NOM), atol=1e-12)
    K = gain_matrix(cfg("thesis"), diag_cov([3.0, 0.5, 1, 0.5, 0.5, 0.5]))
    assert K[0, 0] == pytest.approx(K_NOM[0] / 9.0)
    assert K[1, 1] == pytest.approx(K_NOM[1])
    K = gain_matrix(cfg("thesis"), np.zeros((6, 6)))  # singular: the limit, no inverse taken
    np.testing.assert_allclose(K, np.diag(K_NOM), atol=1e-12)


def test_thesis_and_precision_modes_differ_as_documented():
    S_p = scale_matrix(cfg("precision"), diag_cov([1.0] * 6))
    S_t = scale_matrix(cfg("thesis"), diag_cov([1.0] * 6))
    assert S_p[0, 0] == pytest.approx(0.5) and S_t[0, 0] == pytest.approx(1.0)


# ------------------------------------------------------------------ bad configuration and inputs
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(stiffness=[1000, -5, 0, 2, 2, 2]), r"GuidanceConfig\.stiffness\[1\] \(y\): got -5\.0 N/m; allowed: a finite number >= 0"),
        (dict(damping=[20, 20, 0, 0, 0, -1]), r"GuidanceConfig\.damping\[5\] \(rz\): got -1\.0 Nms/rad; allowed: a finite number >= 0"),
        (dict(tolerance=[2.5e-4, 0, 1e-3, 0.01, 0.01, 0.02]),
         r"GuidanceConfig\.tolerance\[1\] \(y\): got 0\.0 m; allowed: a finite number > 0"),
        (dict(tolerance=[1, 1, 1, 1, 1, float("nan")]), r"GuidanceConfig\.tolerance\[5\] \(rz\): got nan rad"),
        (dict(stiffness=[1, 2, 3]), r"GuidanceConfig\.stiffness: expected 6 numbers \[N/m x3, Nm/rad x3\].*got shape \(3,\)"),
        (dict(mode="strong"), r"GuidanceConfig\.mode: unknown mode 'strong'; allowed: none, fixed, precision, thesis"),
        (dict(max_gain_rate=0.0), r"GuidanceConfig\.max_gain_rate: got 0\.0 1/s; allowed: a finite number > 0"),
        (dict(max_force_N=-1.0), r"GuidanceConfig\.max_force_N: got -1\.0 N; allowed: a number > 0 \(inf: no limit\)"),
    ],
)
def test_bad_config_is_rejected_with_field_value_and_allowed(kwargs, match):
    with pytest.raises(InputError, match=match):
        GuidanceConfig(**kwargs)


def test_bad_config_types():
    with pytest.raises(InputTypeError, match=r"GuidanceConfig\.stiffness: expected 6 numbers"):
        GuidanceConfig(stiffness="stiff")
    with pytest.raises(InputTypeError, match=r"GuidanceConfig\.max_torque_Nm: expected a number \[Nm\], got 'a lot'"):
        GuidanceConfig(max_torque_Nm="a lot")


def test_config_arrays_are_frozen_copies():
    k = np.array([1.0, 2, 0, 3, 4, 5])
    c = GuidanceConfig(stiffness=k)
    k[0] = 99.0
    assert c.stiffness[0] == 1.0
    with pytest.raises(ValueError):
        c.stiffness[0] = 3.0


def test_bad_covariance_is_rejected():
    C = diag_cov([1.0] * 6)
    C[0, 1] = 1e-3
    with pytest.raises(InputError, match=r"cov_hole: covariance is not symmetric"):
        gain_matrix(cfg(), C)
    with pytest.raises(InputError, match=r"cov_hole: expected shape \(6, 6\), got \(3, 3\)"):
        gain_matrix(cfg(), np.eye(3))


@settings(max_examples=200, deadline=None)
@given(covariances(), st.floats(-0.1, 0.05))
def test_compiled_scale_equals_the_closed_forms(C, depth):
    """The one implementation of the ``precision`` scale (compiled, what :func:`scale_matrix` and the
    fixture both run) over random PSD covariances (rank 1 to 6, 1e-3 to 1e3 tolerances, anisotropic)
    equals the eigen form ``V diag(1 / (1 + lambda)) V^T`` of numpy's eigh and the plain inverse
    ``(I + Z_g)^-1`` to ``1e-12 + 1e-14 cond(I + Z_g)`` absolute: S moves by at most as much as Z
    (Lipschitz 1), so any stable method is off by eps |Z| (measured: within 5 % of the bound)."""
    from shared_control.checks import PSD_RTOL, SYMMETRY_RTOL
    from shared_control.guidance import _kernels

    c = cfg()
    S = np.empty((6, 6))
    idx = np.flatnonzero(c.guided).astype(np.int64)
    w = 1 / c.tolerance
    assert _kernels.covariance_status(C, PSD_RTOL, SYMMETRY_RTOL) == 0
    _kernels.precision_scale_unchecked(C, depth, w, idx, S)
    np.testing.assert_array_equal(scale_matrix(c, C, depth), S)  # the Python API runs the same code
    Z = (fixture_covariance(C, depth) * np.outer(w, w))[np.ix_(idx, idx)]
    lam, V = np.linalg.eigh(Z)
    eigen, inverse = np.zeros((6, 6)), np.zeros((6, 6))
    eigen[np.ix_(idx, idx)] = (V / (1.0 + np.maximum(lam, 0.0))) @ V.T
    inverse[np.ix_(idx, idx)] = np.linalg.inv(np.eye(idx.size) + Z)
    tol = 1e-12 + 1e-14 * (1.0 + lam.max())
    np.testing.assert_allclose(S, eigen, atol=tol)
    np.testing.assert_allclose(S, inverse, atol=tol)


def test_compiled_target_scale_flags_bad_covariances():
    from shared_control.checks import PSD_RTOL, SYMMETRY_RTOL
    from shared_control.guidance import _kernels

    g = np.zeros(1, dtype=_kernels.GUIDANCE)
    g["mode"], g["w"], g["guided"], g["gain"] = _kernels.TAKE_PRECISION, 1 / TOL, [1, 1, 0, 1, 1, 1], 1.0
    g["S_tgt"] = 0.5 * np.eye(6)
    bad_nan, bad_sym, bad_psd = diag_cov([1.0] * 6), diag_cov([1.0] * 6), diag_cov([1.0] * 6)
    bad_nan[2, 2] = np.nan
    bad_sym[0, 1] = 1e-9
    bad_psd[4, 4] = -1e-6
    for C, code in ((bad_nan, 1), (bad_sym, 2), (bad_psd, 3)):
        assert _kernels.covariance_status(C, PSD_RTOL, SYMMETRY_RTOL) == code
        assert _kernels.take_on(g, np.eye(4), np.eye(4), C, True, 1e-9, PSD_RTOL, SYMMETRY_RTOL) == code
        assert g["has_ref"][0] == 0.0 and np.array_equal(g["S_tgt"][0], 0.5 * np.eye(6))  # nothing written
    assert _kernels.take_on(g, np.eye(4), np.eye(4), diag_cov([1.0] * 6), True, 1e-9, PSD_RTOL, SYMMETRY_RTOL) == 0
    assert g["has_ref"][0] == 1.0 and g["S_tgt"][0, 2, 2] == 0.0 and 0.0 < g["S_tgt"][0, 0, 0] < 1.0


def test_cross_block_uncertain_direction_is_nulled_when_energies_at_tolerance_match():
    """The documented limit: ``K d -> 0`` along an uncertain direction mixing translation and rotation
    exactly when ``k_i t_i^2`` is equal over its components; otherwise reduced, not zeroed."""
    u = np.zeros(6)
    u[[0, 4]] = np.array([1.0, 1.0]) / np.sqrt(2.0)  # x offset together with a tilt about y
    C = np.diag((0.01 * TOL) ** 2) + 1e6 * np.outer(u * TOL, u * TOL)  # lambda = 1e6 along u (tolerance units)
    d = u * TOL  # the same direction in SI
    k_matched = K_NOM.copy()
    k_matched[3:] = K_NOM[0] * TOL[0] ** 2 / TOL[3:] ** 2  # k_i t_i^2 equal everywhere (0.625, 0.625, 0.156 Nm/rad)
    K = gain_matrix(cfg(stiffness=k_matched), C)
    Kn = np.diag(k_matched)
    assert np.linalg.norm(K @ d) < 1e-5 * np.linalg.norm(Kn @ d)
    K = gain_matrix(cfg(), C)  # default gains: k t^2 differs by 3.2x between x and ry
    r = np.linalg.norm(K @ d) / np.linalg.norm(np.diag(K_NOM) @ d)
    assert 0.05 < r < 0.9
    assert d @ K @ d < 0.5 * d @ np.diag(K_NOM) @ d
