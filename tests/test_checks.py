"""Input checks at the public boundary: fresh arrays out, and messages that name the argument."""

import re

import numpy as np
import pytest

from shared_control import checks
from shared_control.errors import InputError, InputTypeError, SharedControlError, UnitError
from shared_control.uncertainty import se3
from shared_control.units import angle_factor, length_factor, pose_error_scale


def test_as_float_array_copies():
    src = np.arange(6.0)
    out = checks.as_float_array("x", src, (6,))
    out[0] = 99.0
    assert src[0] == 0.0 and out.dtype == np.float64


@pytest.mark.parametrize(
    "value, shape, error, match",
    [
        ([[1, 2], [3]], (2, 2), InputTypeError, r"^x: expected an array of numbers, got list$"),
        (np.zeros((2, 3)), (None, 4, 4), InputError, r"^x: expected shape \(N, 4, 4\), got \(2, 3\)$"),
        (np.zeros(5), (6,), InputError, r"^x: expected shape \(6,\), got \(5,\)$"),
        ([1.0, np.inf, 0.0], (3,), InputError, r"^x: contains a non-finite value \(inf\) at index \(1,\)$"),
    ],
)
def test_as_float_array_refuses(value, shape, error, match):
    with pytest.raises(error, match=match):
        checks.as_float_array("x", value, shape)


def test_transform_stack_names_the_bad_element():
    T = np.stack([np.eye(4), np.eye(4), np.diag([1.0, -1.0, 1.0, 1.0])])
    with pytest.raises(InputError, match=r"^Ts\[2\]: rotation part has determinant -1"):
        checks.as_transforms("Ts", T)
    good = checks.as_transforms("Ts", T[:2])
    assert good.shape == (2, 4, 4)


def test_rotation_tolerance_is_applied():
    R = se3.rot_y(np.radians(135.0))
    printed = np.round(R, 4)  # the thesis's 4-digit 0.7071: R^T R - I ~ 2e-5
    T = se3.transform(printed)
    with pytest.raises(InputError, match=r"^T: rotation part is not orthonormal \(max \|R\^T R - I\| = 1\.9\de-05, allowed 1e-06\)"):
        checks.as_transform("T", T)
    checks.as_transform("T", T, tol=1e-4)  # accepted with a looser tolerance asked for explicitly


def test_covariance_round_off_asymmetry_is_symmetrised_larger_is_refused():
    C = np.eye(6)
    C[0, 1] = 1e-13
    out = checks.as_covariance("cov", C)
    assert out[0, 1] == out[1, 0] == 0.5e-13
    C[0, 1] = 1e-6
    with pytest.raises(InputError, match=r"^cov: covariance is not symmetric \(max \|C - C\^T\| / max \|C\| = 1e-06\)"):
        checks.as_covariance("cov", C)


def test_covariance_round_off_negative_eigenvalue_is_accepted_larger_is_refused():
    checks.as_covariance("cov", np.diag([1.0, 1, 1, 1, 1, -1e-12]))
    with pytest.raises(InputError, match=r"^cov: covariance is not positive semi-definite \(smallest eigenvalue -1e-08\)"):
        checks.as_covariance("cov", np.diag([1.0, 1, 1, 1, 1, -1e-8]))


def test_indefinite_covariance_with_positive_diagonal_is_refused():
    C = np.eye(6)
    C[0, 1] = C[1, 0] = 2.0  # diagonal fine, eigenvalue -1
    with pytest.raises(InputError, match=r"^cov: covariance is not positive semi-definite \(smallest eigenvalue -1\)"):
        checks.as_covariance("cov", C)


def test_covariance_stack_names_the_bad_element():
    C = np.stack([np.eye(3), -np.eye(3)])
    with pytest.raises(InputError, match=r"^covs\[1\]: covariance is not positive semi-definite"):
        checks.as_covariances("covs", C, dim=3)
    assert checks.as_covariances("covs", C[:1], dim=3).shape == (1, 3, 3)


@pytest.mark.parametrize(
    "value, kwargs, error, match",
    [
        ("a", {}, InputTypeError, r"^k: expected a number, got 'a'$"),
        (0.0, {}, InputError, r"^k: expected a finite number > 0, got 0\.0$"),
        (-1.0, {"allow_zero": True}, InputError, r"^k: expected a finite number >= 0, got -1\.0$"),
        (float("nan"), {}, InputError, r"^k: expected a finite number > 0, got nan$"),
    ],
)
def test_as_positive_refuses(value, kwargs, error, match):
    with pytest.raises(error, match=match):
        checks.as_positive("k", value, **kwargs)
    assert checks.as_positive("k", 0.0, allow_zero=True) == 0.0


def test_units():
    assert length_factor("mm") == 1e-3 and angle_factor("deg") == np.pi / 180
    assert pose_error_scale("mm", "deg") == (1e-3,) * 3 + (np.pi / 180,) * 3
    with pytest.raises(UnitError, match=r"^arm_length: unknown length unit 'inch'; allowed: m, mm, cm, um$"):
        length_factor("inch", "arm_length")
    with pytest.raises(UnitError, match=r"^angle_unit: unknown angle unit None; allowed: rad, deg, mrad$"):
        angle_factor(None)


def test_errors_subclass_the_builtins():
    assert issubclass(InputError, ValueError) and issubclass(InputError, SharedControlError)
    assert issubclass(InputTypeError, TypeError) and issubclass(UnitError, InputError)


def test_check_within_bounds_names_the_field_its_range_and_the_value():
    from dataclasses import dataclass

    from shared_control.checks import check_within_bounds

    @dataclass
    class P:
        mass_kg: object = 1.0

    bounds = {"mass_kg": (0.5, 2.0, "kg")}
    check_within_bounds("arm", P(), bounds)
    check_within_bounds("arm", P(0.5), bounds)  # the bounds are inclusive
    for bad in (0.49, 2.01, "1", None):
        with pytest.raises(InputError, match=rf"^arm\.mass_kg: expected a number in \[0\.5, 2\] kg, got {re.escape(repr(bad))}$"):
            check_within_bounds("arm", P(bad), bounds)
