"""Inverse propagation: the round trip, the thesis's formula against the corrected one, the verdict,
and the workspace specification checked by forward propagation at every pose."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from shared_control.errors import FrameError, InfeasibleError, InputError, InputTypeError
from shared_control.uncertainty import inverse as inv
from shared_control.uncertainty import se3
from shared_control.uncertainty.compound import compose_chain
from shared_control.uncertainty.pose import UncertainPose


def random_cov(rng, sig_m=0.005, sig_rad=0.02):
    A = rng.normal(size=(6, 6)) * np.r_[[sig_m] * 3, [sig_rad] * 3][:, None]
    return A @ A.T / 6.0 + np.diag([sig_m**2] * 3 + [sig_rad**2] * 3) * 1e-3


def random_T(rng, translation=0.8):
    return se3.exp(np.r_[rng.uniform(-translation, translation, 3), rng.normal(size=3)])


def random_chain(rng, n):
    return [UncertainPose(random_T(rng), random_cov(rng)) for _ in range(n)]


@st.composite
def chains(draw):
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    prefix = random_chain(rng, draw(st.integers(1, 3)))
    suffix = random_chain(rng, draw(st.integers(1, 3)))
    T = random_T(rng)
    S_true = random_cov(rng)
    return prefix, T, suffix, S_true


def final_cov(prefix, T, S, suffix):
    """First-order final covariance; S may be any symmetric matrix (the thesis's may be indefinite)."""
    pre, suf = compose_chain(prefix), compose_chain(suffix)
    return inv.forward_covariance(pre.T, pre.cov, T, S, suf.T, suf.cov)


# ------------------------------------------------------------------------------- round trip
@given(chains())
def test_forward_of_inverse_recovers_the_requirement(chain):
    prefix, T, suffix, S_true = chain
    Sf = final_cov(prefix, T, S_true, suffix)
    res = inv.inverse_propagate(prefix, T, suffix, Sf)
    assert res.feasible and res.formula == "corrected"
    assert inv.relative_error(final_cov(prefix, T, res.spec, suffix), Sf) < 1e-9
    assert inv.relative_error(res.spec, S_true) < 1e-9  # the component that produced Sf is the largest one


@given(chains())
def test_thesis_formula_does_not_recover_the_requirement_with_translations(chain):
    prefix, T, suffix, S_true = chain
    Sf = final_cov(prefix, T, S_true, suffix)
    thesis = inv.inverse_propagate(prefix, T, suffix, Sf, formula="thesis")
    err = inv.relative_error(final_cov(prefix, T, thesis.upper_bound, suffix), Sf)
    assert err > 1e-2  # versus < 1e-9 for the corrected formula: seven orders of magnitude at least


def test_thesis_formula_is_right_when_the_suffix_has_no_translation():
    rng = np.random.default_rng(0)
    prefix = random_chain(rng, 2)
    suffix = [UncertainPose(se3.transform(se3.rot_zyx(0.3, 1.0, -0.5)), random_cov(rng))]
    T = random_T(rng)
    Sf = final_cov(prefix, T, random_cov(rng), suffix)
    a = inv.inverse_propagate(prefix, T, suffix, Sf).upper_bound
    b = inv.inverse_propagate(prefix, T, suffix, Sf, formula="thesis").upper_bound
    np.testing.assert_allclose(a, b, atol=1e-15)


def test_kernel_matches_public_function_and_batches():
    rng = np.random.default_rng(1)
    Tm, T, Tn = random_T(rng), random_T(rng), random_T(rng)
    Sm, Sn, S = random_cov(rng), random_cov(rng), random_cov(rng)
    Sf = inv.forward_covariance(Tm, Sm, T, S, Tn, Sn)
    np.testing.assert_allclose(Sf, final_cov([UncertainPose(Tm, Sm)], T, S, [UncertainPose(Tn, Sn)]), rtol=1e-12)
    Ts = np.stack([T, random_T(rng)])
    batch = inv.max_covariance(Tm, Sm, Ts, Tn, Sn, Sf)
    np.testing.assert_allclose(batch[0], inv.max_covariance(Tm, Sm, T, Tn, Sn, Sf), atol=1e-18)


def test_no_prefix_or_suffix_and_frames():
    rng = np.random.default_rng(2)
    S = random_cov(rng)
    res = inv.inverse_propagate(None, random_T(rng), [], S)
    np.testing.assert_allclose(res.spec, S, rtol=1e-12)
    a = UncertainPose(random_T(rng), random_cov(rng), "w", "a")
    comp = UncertainPose(random_T(rng), np.zeros((6, 6)), "a", "b")
    c = UncertainPose(random_T(rng), random_cov(rng), "b", "c")
    Sf = final_cov([a], comp.T, S, [c])
    res = inv.inverse_propagate(a, comp, c, Sf)
    assert res.frame == "b"
    np.testing.assert_allclose(res.spec, S, rtol=1e-9)
    with pytest.raises(FrameError, match=r"frame 'b' is not 'x'"):
        inv.inverse_propagate(a, comp, c.with_frames("x", "c"), Sf)


# --------------------------------------------------------------------------------- verdict
def test_requirement_tighter_than_the_suffix_alone_is_infeasible_along_that_axis():
    Sn = np.diag([1e-6, 2e-6, 1e-6, 1e-5, 1e-5, 1e-5])
    Sf = np.diag([4e-6, 1e-6, 4e-6, 4e-5, 4e-5, 4e-5])  # y tighter than what the suffix already has
    res = inv.inverse_propagate(None, np.eye(4), UncertainPose(np.eye(4), Sn), Sf)
    assert not res.feasible
    assert len(res.infeasible_directions) == 1
    d = res.infeasible_directions[0]
    assert d.description == "translation y (1.00)"
    assert np.isclose(d.eigenvalue, -1e-6)
    assert res.verdict == ("infeasible: the requirement cannot be met even by a perfect component, "
                           "along translation y (1.00): eigenvalue -1e-06")
    with pytest.raises(InfeasibleError, match=r"^infeasible: .* along translation y \(1\.00\): eigenvalue -1e-06$"):
        _ = res.spec  # never a negative variance as a specification


@given(chains(), st.floats(0.05, 0.9))
def test_infeasible_requirements_never_yield_a_spec(chain, shrink):
    # Requirement: a fraction of what the other components already give: always infeasible.
    prefix, T, suffix, _ = chain
    Sf = shrink * final_cov(prefix, T, np.zeros((6, 6)), suffix)
    res = inv.inverse_propagate(prefix, T, suffix, Sf)
    assert not res.feasible and res.infeasible_directions
    for d in res.infeasible_directions:
        assert d.eigenvalue < 0.0 and np.isclose(np.linalg.norm(d.vector), 1.0)
        np.testing.assert_allclose(res.upper_bound @ d.vector, d.eigenvalue * d.vector, atol=1e-12)
        assert d.description
    with pytest.raises(InfeasibleError, match=r"^infeasible: the requirement cannot be met"):
        _ = res.spec


def test_requirement_met_exactly_by_a_perfect_component_is_feasible_with_zero_spec():
    rng = np.random.default_rng(3)
    prefix, suffix, T = random_chain(rng, 2), random_chain(rng, 2), random_T(rng)
    Sf = final_cov(prefix, T, np.zeros((6, 6)), suffix)
    res = inv.inverse_propagate(prefix, T, suffix, Sf)
    assert res.feasible and res.verdict.startswith("feasible")
    assert np.linalg.eigvalsh(res.spec)[0] >= -1e-15 * np.abs(Sf).max()
    assert np.abs(res.spec).max() < 1e-12 * np.abs(Sf).max() * 1e3


def test_describe_direction():
    assert inv.describe_direction([0, 0.93, 0, 0, 0, 0.35]) == "translation y (0.94), rotation z (0.35)"
    assert inv.describe_direction([0, -0.93, 0, 0, 0, -0.35]) == "translation y (0.94), rotation z (0.35)"
    assert inv.describe_direction([0.05, 0, 0, 1, 0, 0]) == "rotation x (1.00)"


def test_results_are_immutable():
    res = inv.inverse_propagate(None, np.eye(4), None, np.eye(6))
    with pytest.raises(ValueError, match="read-only"):
        res.upper_bound[0, 0] = -1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.feasible = False


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        (dict(formula="transpose"), InputError, r"^formula: unknown inverse formula 'transpose'; allowed: 'corrected', 'thesis'"),
        (dict(cov_required=-np.eye(6)), InputError, r"^cov_required: covariance is not positive semi-definite"),
        (dict(cov_required=np.eye(6) + np.triu(np.ones((6, 6)), 1)), InputError, r"^cov_required: covariance is not symmetric"),
        (dict(cov_required=np.full((6, 6), np.nan)), InputError, r"^cov_required: contains a non-finite value"),
        (dict(T_component=np.diag([2.0, 0.5, 1, 1])), InputError, r"^T_component: rotation part is not orthonormal"),
        (dict(T_component=np.eye(3)), InputError, r"^T_component: expected shape \(4, 4\), got \(3, 3\)"),
        (dict(prefix="chain"), InputError, r"^prefix: expected None, an UncertainPose or a sequence of them, got str"),
    ],
)
def test_bad_input(kwargs, error, match):
    args = dict(prefix=None, T_component=np.eye(4), suffix=None, cov_required=np.eye(6)) | kwargs
    with pytest.raises(error, match=match):
        inv.inverse_propagate(**args)


# ------------------------------------------------------------------------------- workspace
def workspace_case(seed, n):
    rng = np.random.default_rng(seed)
    Tm, Tn = random_T(rng), random_T(rng)
    Sm, Sn = random_cov(rng, 1e-3, 2e-3), random_cov(rng, 1e-3, 2e-3)
    Ts = se3.exp(np.c_[rng.uniform(-0.5, 0.5, (n, 3)), rng.normal(size=(n, 3))])
    Sf = np.diag([1e-4, 2e-4, 1e-4, 1e-3, 1e-3, 2e-3])
    return Tm, Sm, Ts, Tn, Sn, Sf


@pytest.mark.parametrize("seed, n", [(0, 1), (1, 7), (2, 60)])
def test_workspace_spec_meets_the_requirement_at_every_pose(seed, n):
    Tm, Sm, Ts, Tn, Sn, Sf = workspace_case(seed, n)
    res = inv.workspace_spec(Tm, Sm, Ts, Tn, Sn, Sf)
    assert res.feasible, res.verdict
    assert res.duality_gap < 1e-7
    for i in range(n):  # forward propagation at every pose, independently of the result's own margins
        fwd = final_cov([UncertainPose(Tm, Sm)], Ts[i], res.spec, [UncertainPose(Tn, Sn)])
        assert np.linalg.eigvalsh(Sf - fwd)[0] >= -1e-12 * np.abs(Sf).max()
        assert np.linalg.eigvalsh(res.per_pose[i].upper_bound - res.spec)[0] >= -1e-15
    assert res.forward_margin.min() >= -1e-12 and res.active.size >= 1
    if n == 1:  # one pose: the single-pose bound itself (up to the certified gap)
        np.testing.assert_allclose(res.spec, res.per_pose[0].upper_bound, rtol=1e-6, atol=1e-12)


def test_workspace_spec_of_two_bounds_is_the_exact_maximum():
    # Two bounds: in the basis W with W^T B1 W = I, W^T B2 W = diag(d), the optimum is
    # diag(min(1, d)) (symmetric under sign flips, hence diagonal). An independent closed form.
    rng = np.random.default_rng(4)
    B1, B2 = random_cov(rng), random_cov(rng)
    Tn, Sn = np.eye(4), np.zeros((6, 6))
    L = np.linalg.cholesky(B1)
    Li = np.linalg.inv(L)
    d, U = np.linalg.eigh(Li @ B2 @ Li.T)
    W = Li.T @ U
    Wi = np.linalg.inv(W)
    expected = Wi.T @ np.diag(np.minimum(1.0, d)) @ Wi
    res = inv.workspace_spec(np.eye(4), np.zeros((6, 6)), np.stack([np.eye(4)] * 2), Tn, Sn, np.stack([B1, B2]))
    assert res.feasible
    np.testing.assert_allclose(res.spec, expected, rtol=1e-6, atol=1e-7 * np.abs(expected).max())
    assert abs(res.log_det - np.linalg.slogdet(expected)[1]) < 1e-7


def test_no_feasible_covariance_has_more_volume_than_the_certificate_allows():
    # Any feasible S' satisfies log det S' <= optimum <= log det spec + duality_gap.
    Tm, Sm, Ts, Tn, Sn, Sf = workspace_case(7, 9)
    res = inv.workspace_spec(Tm, Sm, Ts, Tn, Sn, Sf)
    bounds = np.stack([r.upper_bound for r in res.per_pose])
    rng = np.random.default_rng(8)
    tried = 0
    for _ in range(400):
        V = rng.normal(size=(6, 6))
        V = (V + V.T) * np.abs(res.spec).max() * 10.0 ** rng.uniform(-12, -5)
        S2 = res.spec + V
        if np.linalg.eigvalsh(S2)[0] > 0 and np.linalg.eigvalsh(bounds - S2)[:, 0].min() >= 0:
            tried += 1
            assert np.linalg.slogdet(S2)[1] <= res.log_det + res.duality_gap + 1e-12
    assert tried > 20  # the check ran on many feasible neighbours
    # The sharpest direction: scaling the spec up. The largest feasible factor 1 + e must satisfy
    # 6 log(1 + e) <= gap; it is the smallest generalised eigenvalue of (bounds_i, spec).
    L = np.linalg.cholesky(res.spec)
    Li = np.linalg.inv(L)
    factor = np.linalg.eigvalsh(Li @ bounds @ Li.T)[:, 0].min()
    assert factor >= 1.0 - 1e-12
    assert 6.0 * np.log(factor) <= res.duality_gap + 1e-12


def test_workspace_spec_does_not_depend_on_units():
    # A change of units is a congruence D B D of every bound; the maximiser moves with it.
    Tm, Sm, Ts, Tn, Sn, Sf = workspace_case(5, 12)
    res = inv.workspace_spec(Tm, Sm, Ts, Tn, Sn, Sf)
    bounds = np.stack([r.upper_bound for r in res.per_pose])
    eye, zero = np.eye(4), np.zeros((6, 6))
    si = inv.workspace_spec(eye, zero, np.stack([eye] * 12), eye, zero, bounds)
    np.testing.assert_allclose(si.spec, res.spec, rtol=1e-5, atol=1e-6 * np.abs(res.spec).max())
    D = np.diag([1e3] * 3 + [180 / np.pi] * 3)  # m -> mm, rad -> deg
    mm_deg = inv.workspace_spec(eye, zero, np.stack([eye] * 12), eye, zero, D @ bounds @ D)
    expected = D @ res.spec @ D
    np.testing.assert_allclose(mm_deg.spec, expected, rtol=1e-5, atol=1e-6 * np.abs(expected).max())


def test_workspace_infeasible_pose_is_named():
    Tm, Sm, Ts, Tn, Sn, Sf = workspace_case(6, 5)
    Sf_i = np.stack([Sf] * 5)
    Sf_i[3] = 0.01 * Sf  # pose 3 asks for less than the prefix and suffix already give
    res = inv.workspace_spec(Tm, Sm, Ts, Tn, Sn, Sf_i)
    assert not res.feasible and res.spec is None
    assert res.verdict.startswith("infeasible at 1 of 5 poses (first [3]); worst pose 3: infeasible: ")
    assert np.all(np.isnan(res.forward_margin))


@pytest.mark.parametrize(
    "change, error, match",
    [
        (dict(T_component=np.stack([np.eye(4), np.diag([1.0, 1, -1, 1])])), InputError,
         r"^T_component\[1\]: rotation part has determinant -1"),
        (dict(cov_suffix=np.stack([np.eye(6), -np.eye(6)])), InputError, r"^cov_suffix\[1\]: covariance is not positive"),
        (dict(cov_required=np.stack([np.eye(6)] * 2)), InputError,
         r"stacks must share one length N \(or be single\), got lengths \[2, 3\]"),
        (dict(gap_tol=0.0), InputError, r"^gap_tol: expected a finite number > 0"),
        (dict(T_prefix="a"), InputTypeError, r"^T_prefix: expected an array of numbers"),
    ],
)
def test_workspace_bad_input(change, error, match):
    args = dict(T_prefix=np.eye(4), cov_prefix=np.zeros((6, 6)), T_component=np.stack([np.eye(4)] * 3),
                T_suffix=np.eye(4), cov_suffix=np.zeros((6, 6)), cov_required=np.eye(6)) | change
    with pytest.raises(error, match=match):
        inv.workspace_spec(**args)


# ------------------------------------------------------------------------- reproduce inverse
def test_reproduce_inverse_command(tmp_path, capsys):
    import json

    from shared_control import cli

    assert cli.main(["reproduce", "inverse", "--out", str(tmp_path), "--seed", "7"]) == 0
    text = capsys.readouterr().out
    assert "Round trip" in text and "infeasible: the requirement cannot be met" in text
    r = json.loads((tmp_path / "inverse.json").read_text())
    for case in ("identity", "modelled"):
        assert r["round_trip"][case]["corrected"]["round_trip_error"] < 1e-9
        assert r["round_trip"][case]["corrected"]["feasible"]
    assert r["round_trip"]["identity"]["thesis"]["round_trip_error"] > 1.0
    assert r["random_chains"]["corrected_max"] < 1e-9 < 1e-2 < r["random_chains"]["thesis_min"]
    assert not r["infeasible"]["feasible"] and r["infeasible"]["directions"]
    assert all(d["eigenvalue"] < 0 for d in r["infeasible"]["directions"])
    w = r["workspace"]
    assert w["feasible"] and w["worst_forward_margin"] >= 0.0 and w["duality_gap"] < 1e-7
    assert cli.main(["reproduce", "inverse", "--out", str(tmp_path / "again"), "--seed", "7", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == r  # same seed, same report
