"""Sensitivity analysis: linearity in alpha, the thesis's configuration and its two cases."""

import dataclasses

import numpy as np
import pytest

from shared_control.errors import FrameError, InputError, InputTypeError, UnitError
from shared_control.uncertainty import se3
from shared_control.uncertainty import sensitivity as sens
from shared_control.uncertainty.compound import compose_chain
from shared_control.uncertainty.pose import UncertainPose


@pytest.fixture(scope="module")
def identity_study():
    return sens.thesis_study("identity")


@pytest.fixture(scope="module")
def modelled_study():
    return sens.thesis_study("modelled", units=("mm", "deg"))


def test_thesis_alphas_are_eq_3_43():
    a = sens.THESIS_ALPHAS
    assert a.size == 481 and a[0] == 0.2 and a[1] == 0.21 and a[-1] == 5.0
    np.testing.assert_allclose(np.diff(a), 0.01, atol=1e-12)


def test_thesis_chain_is_grip_T_knob():
    chain = sens.thesis_chain("identity")
    assert [(p.parent, p.child) for p in chain] == [
        ("grip", "tool2"), ("tool2", "base2"), ("base2", "base1"), ("base1", "tool1"), ("tool1", "cam1"), ("cam1", "knob")
    ]
    T = compose_chain(chain).T
    # Printed links (digest section 6; R_y(135 deg) exactly, Tool2_T_Base2 the inverse of the printed matrix)
    Ry = se3.rot_y(np.radians(135.0))
    expected = (
        se3.transform(p=[0, 0, -0.05])
        @ se3.inv(se3.transform(Ry, [-0.7, -0.1, 0.6]))
        @ se3.transform(p=[0, 0.5, 1.0])
        @ se3.transform(Ry, [-0.7, 0.1, 0.6])
        @ se3.transform(p=[0, 0, 0.05])
        @ se3.transform(p=[0, -0.3, 1.0])
    )
    np.testing.assert_allclose(T, expected, atol=1e-12)
    np.testing.assert_allclose(chain[1].T[:3, 3], [-0.07071, 0.1, 0.91924], atol=1e-5)  # printed: -0.07, -0.1 (erratum 9.5)


@pytest.mark.parametrize("study", ["identity_study", "modelled_study"])
def test_final_norm_is_linear_in_alpha(study, request):
    for name, curve in request.getfixturevalue(study).items():
        assert curve.r2 > 0.999, (name, curve.r2)
        assert curve.slope > 0.0, name


def test_final_covariance_is_exactly_affine_in_alpha():
    chain = sens.thesis_chain("identity")
    c = sens.sensitivity_curve(chain, 3, [0.0, 1.0, 2.5], units=("m", "rad"))
    # variances are affine to first order: sigma^2(2.5) = sigma^2(0) + 2.5 (sigma^2(1) - sigma^2(0))
    v = c.sigma**2
    np.testing.assert_allclose(v[2], v[0] + 2.5 * (v[1] - v[0]), rtol=1e-12)
    np.testing.assert_allclose(c.frobenius[1], np.linalg.norm(compose_chain(chain).cov), rtol=1e-12)


def test_identity_case_robot_kinematics_dominate(identity_study):
    # Thesis Fig. 3.6: with all covariances I, the robot kinematics matter most.
    assert sens.dominant(identity_study) == "robots"
    individual = [n for n in identity_study if n != "robots"]
    assert sens.dominant(identity_study, individual) == "robot1"
    assert sens.dominant(identity_study, ["camera", "hand_eye", "robots"]) == "robots"
    assert identity_study["robot1"].slope > identity_study["hand_eye"].slope > identity_study["camera"].slope


def test_modelled_case_robots_barely_matter_and_the_camera_does_not_dominate(modelled_study):
    # Thesis Fig. 3.7 says the camera dominates and the robots barely matter. With the component
    # models (hand-eye eq. 2.14: 1.5 deg rotation std, acting over the 1.04 m from camera to knob,
    # about 27 mm at the knob) the hand-eye calibration dominates in every unit system; the camera
    # comes second or third; the robots' 0.16 mm barely matter. The thesis's claim does not hold.
    assert sens.dominant(modelled_study) == "hand_eye"
    slopes = {n: c.slope for n, c in modelled_study.items()}
    assert slopes["camera"] > 5.0 * slopes["robots"]
    assert slopes["hand_eye"] > 100.0 * slopes["camera"]
    si = sens.thesis_study("modelled", units=("m", "rad"))
    mixed = sens.thesis_study("modelled", thesis_mixed_units=True)
    assert sens.dominant(si) == sens.dominant(mixed) == "hand_eye"
    assert sens.dominant(si, ["camera", "robots"]) == "camera"


def test_per_axis_sigma_in_units(modelled_study):
    curve = modelled_study["camera"]
    si = sens.thesis_study("modelled")["camera"]
    np.testing.assert_allclose(curve.sigma[:, :3], si.sigma[:, :3] * 1e3, rtol=1e-12)
    np.testing.assert_allclose(curve.sigma[:, 3:], np.degrees(si.sigma[:, 3:]), rtol=1e-12)
    assert curve.units == ("mm", "deg") and curve.sigma.shape == (481, 6)


def test_any_chain_and_groups():
    rng = np.random.default_rng(0)
    chain = [UncertainPose(se3.exp(rng.normal(size=6)), np.eye(6) * 1e-4 * (k + 1)) for k in range(4)]
    c = sens.sensitivity_curve(chain, [0, 2], np.linspace(0, 3, 7))
    assert c.indices == (0, 2) and c.component == "0+2"
    # scaling everything by alpha scales the final covariance by alpha exactly
    whole = sens.sensitivity_curve(chain, range(4), np.linspace(0.5, 2, 4))
    np.testing.assert_allclose(whole.frobenius / whole.alphas, whole.frobenius[0] / 0.5, rtol=1e-12)
    assert whole.r2 == pytest.approx(1.0, abs=1e-12) and abs(whole.intercept) < 1e-12


def test_fourth_order_method_is_passed_through_and_agrees_for_small_errors():
    chain = sens.thesis_chain("modelled")
    a = sens.sensitivity_curve(chain, 5, [0.5, 1.0, 2.0])
    b = sens.sensitivity_curve(chain, 5, [0.5, 1.0, 2.0], method="fourth_order")
    assert not np.array_equal(a.frobenius, b.frobenius)  # a different method was used ...
    np.testing.assert_allclose(b.frobenius, a.frobenius, rtol=1e-2)  # ... that agrees at 1.5 deg / 27 mm


def test_linear_fit():
    x = np.arange(5.0)
    assert sens.linear_fit(x, 2 * x + 1) == pytest.approx((2.0, 1.0, 1.0))
    assert sens.linear_fit(x, np.ones(5))[2] == 1.0
    assert sens.linear_fit(x, x**2)[2] < 0.99


def test_curve_is_immutable(identity_study):
    c = identity_study["camera"]
    with pytest.raises(ValueError, match="read-only"):
        c.frobenius[0] = 0.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.slope = 0.0


@pytest.mark.parametrize(
    "call, error, match",
    [
        (lambda ch: sens.sensitivity_curve(ch, 6), InputError, r"^component: expected distinct link indices in 0\.\.5, got 6"),
        (lambda ch: sens.sensitivity_curve(ch, [1, 1]), InputError, r"^component: expected distinct link indices"),
        (lambda ch: sens.sensitivity_curve(ch, "camera"), InputTypeError, r"^component: expected a link index or a sequence"),
        (lambda ch: sens.sensitivity_curve(ch, 0, [1.0]), InputError, r"^alphas: expected at least two gains >= 0, got 1"),
        (lambda ch: sens.sensitivity_curve(ch, 0, [-1.0, 1.0]), InputError,
         r"^alphas: expected at least two gains >= 0, got 2 with minimum -1"),
        (lambda ch: sens.sensitivity_curve(ch, 0, [np.nan, 1.0]), InputError, r"^alphas: contains a non-finite value"),
        (lambda ch: sens.sensitivity_curve(ch, 0, units=("inch", "deg")), UnitError, r"^length_unit: unknown length unit 'inch'"),
        (lambda ch: sens.sensitivity_curve(ch, 0, method="third_order"), InputError, r"^method: unknown compounding method 'third_order'"),
        (lambda ch: sens.sensitivity_curve([], 0), InputError, r"^chain: expected a non-empty sequence of UncertainPose"),
        (lambda ch: sens.sensitivity_curve([ch[0], "x"], 0), InputTypeError, r"^chain\[1\]: expected an UncertainPose, got str"),
        (lambda ch: sens.sensitivity_curve([ch[0], ch[2]], 0), FrameError, r"frame 'tool2' is not 'base2'"),
        (lambda ch: sens.sensitivity_study(ch, {}), InputError, r"^components: expected a non-empty mapping"),
        (lambda ch: sens.dominant(sens.sensitivity_study(ch, {"a": 0, "b": 1}, [0.5, 1.0]), ["c"]), InputError,
         r"^among: unknown components \['c'\]; allowed: a, b"),
        (lambda ch: sens.thesis_chain("measured"), InputError,
         r"^case: unknown sensitivity case 'measured'; allowed: 'identity', 'modelled'"),
        (lambda ch: sens.thesis_chain("identity", thesis_mixed_units=True), InputError, r"^thesis_mixed_units: only meaningful"),
        (lambda ch: sens.thesis_study("modelled", units=("mm", "deg"), thesis_mixed_units=True), InputError,
         r"^units: with thesis_mixed_units the numbers are already mm/deg"),
    ],
)
def test_bad_input(call, error, match):
    with pytest.raises(error, match=match):
        call(sens.thesis_chain("identity"))


def test_reproduce_sensitivity_command(tmp_path, capsys):
    import json

    from shared_control import cli

    assert cli.main(["reproduce", "sensitivity", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "identity, robot kinematics dominate:  holds" in text
    assert "modelled, the camera dominates:       does NOT hold (dominant: hand_eye" in text
    for name in ("sensitivity_fig3_6_identity.png", "sensitivity_fig3_7_modelled.png", "sensitivity_modelled_thesis_units.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = json.loads((tmp_path / "sensitivity.json").read_text())
    assert r["thesis_claims"]["min_r2_identity_and_modelled"] > 0.999
    assert set(r["cases"]["modelled"]["components"]) == {"gripper", "robot2", "base", "robot1", "hand_eye", "camera", "robots"}
