"""Stereo camera error model: translational accuracy of a detected object against distance.

Three interchangeable ways to get the 3x3 covariance of the object's position in the camera frame
(x, y lateral, z along the optical axis) at distance ``z`` [m]:

``"stereo"`` (from camera parameters, the default)
    Pinhole stereo with focal length ``f_px = f / pitch`` [px] and baseline ``b``:

        sigma_z   = z^2 sigma_d' / (f_px b)                   (depth from disparity d = f_px b / z)
        sigma_d'  = sigma_d sqrt(1 + (B(z) / 2)^2)            (disparity accuracy, degraded by blur)
        Px(z)     = z pitch / f                               (pixel footprint on the object [m])
        sigma_xy  = Px(z) sigma_u,  sigma_u = sqrt(sigma_d^2 + B(z)^2 / 12)   [px]

    with ``B(z)`` the blur-spot diameter in pixels: thin-lens defocus ``c = (f/N) |z - z_f| / z *
    f / (z_f - f)`` combined in quadrature with the Airy diameter ``2.44 lambda N``. Laterally a blur
    spot is a uniform distribution over its diameter (variance ``B^2 / 12``); in depth the matcher's
    sub-pixel accuracy ``sigma_d`` of a sharp image degrades in proportion to the blur radius
    ``B / 2`` once that exceeds a pixel, ``sigma_d' = sigma_d sqrt(1 + (B/2)^2)``. This is the form
    that reproduces the reference depth figures of an N35-like camera (0.50 / 1.12 / 2.59 mm at
    0.65 / 1.0 / 1.5 m with the default parameters, to 1 %; tests/test_models.py); without the blur
    term the same parameters give 0.37 / 0.88 / 1.99 mm.

``"thesis"`` (thesis eq. 2.6 and 2.9, from a vendor-style look-up table)
    ``sigma_x^2 = sigma_y^2 = Ob(d) Px(d) e_rproj`` (Ob in px, Px in mm, the product read as mm^2,
    as the thesis does; eq. 2.6) and ``sigma_z^2 = e_z(d)^2 / 3`` (eq. 2.9). Note: eq. 2.6 grows
    like ``sqrt(Px)`` in sigma, not like ``Px``; the ``"stereo"`` form is the dimensionally
    consistent one.

``"experimental"`` (thesis section 2.3.3: linear in distance after matching)
    ``sigma_i(d) = a_i + b_i d`` per axis, least-squares fitted to the experimental columns of
    thesis Table 4.1 (the only experimental numbers printed; Figs. 2.7-2.9 are not in the text).
    Those were measured in the robot base frame, with the object near the optical axis; here they
    are read as camera-frame axes.

Past ``range_limit`` (1.51 m, thesis 2.3.3) the object is not detectable. Rotations get no
variance here: that is :mod:`shared_control.models.object_pose`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared_control import checks
from shared_control.errors import DataFileError, InputError
from shared_control.models import datafiles
from shared_control.models.base import Parameter
from shared_control.uncertainty.pose import UncertainPose

Array = NDArray[np.float64]
Method = Literal["stereo", "thesis", "experimental"]
METHODS: tuple[Method, ...] = ("stereo", "thesis", "experimental")

PARAMETERS_FILE = "ensenso_n35.toml"
LUT_FILE = "ensenso_n35_lut.csv"
TABLE_4_1_FILE = "validation_table_4_1.csv"


@dataclass(frozen=True)
class StereoParameters:
    """Camera parameters, SI (m, px, rad). Load the N35-like defaults with :meth:`from_file`."""

    baseline: float
    focal_length: float
    pixel_pitch: float
    width: int
    height: int
    disparity_sigma: float  # [px]
    focus_distance: float
    f_number: float
    wavelength: float
    correlation_width: float  # [px]
    grazing_limit: float  # [rad]
    range_limit: float
    reprojection_error: float  # [px]
    frame_rate: float  # [Hz]
    sources: dict[str, str] = field(default_factory=dict, compare=False)

    @classmethod
    def from_file(cls, path: str | Path | None = None) -> StereoParameters:
        p = Path(path) if path is not None else datafiles.data_path(PARAMETERS_FILE)
        doc = datafiles.read_toml(p)
        kinds = {
            "baseline": "length", "focal_length": "length", "pixel_pitch": "length", "width": "px",
            "height": "px", "disparity_sigma": "px", "focus_distance": "length", "f_number": "-",
            "wavelength": "length", "correlation_width": "px", "grazing_limit": "angle",
            "range_limit": "length", "reprojection_error": "px", "frame_rate": "Hz",
        }
        values = {k: datafiles.quantity(p, doc, k, kind) for k, kind in kinds.items()}
        for k, v in values.items():
            if v <= 0.0:
                raise DataFileError(f"{p}: key {k!r}: expected a value > 0, got {v!r}")
        if values["focus_distance"] <= values["focal_length"]:
            raise DataFileError(f"{p}: key 'focus_distance': must exceed the focal length")
        width, height = int(values.pop("width")), int(values.pop("height"))
        return cls(**values, width=width, height=height, sources={k: datafiles.source_of(doc, k) for k in kinds})

    @property
    def f_px(self) -> float:
        """Focal length in pixels, ``f / pitch``."""
        return self.focal_length / self.pixel_pitch

    def pixel_footprint(self, z: ArrayLike) -> Array:
        """``Px(z) = z pitch / f`` [m]: the side of one pixel projected on a fronto-parallel object."""
        return np.asarray(z, dtype=float) * self.pixel_pitch / self.focal_length

    def blur_px(self, z: ArrayLike) -> Array:
        """Blur-spot diameter [px]: thin-lens defocus and the Airy diameter, in quadrature."""
        z = np.asarray(z, dtype=float)
        f, zf = self.focal_length, self.focus_distance
        aperture = f / self.f_number
        defocus = aperture * np.abs(z - zf) / z * f / (zf - f)
        airy = 2.44 * self.wavelength * self.f_number
        return np.hypot(defocus, airy) / self.pixel_pitch

    def disparity_sigma_effective(self, z: ArrayLike) -> Array:
        """``sigma_d sqrt(1 + (B(z) / 2)^2)`` [px]: the disparity accuracy at distance ``z``."""
        return self.disparity_sigma * np.sqrt(1.0 + (0.5 * self.blur_px(z)) ** 2)

    def sigma_depth(self, z: ArrayLike) -> Array:
        """``z^2 sigma_d' / (f_px b)`` [m]."""
        z = np.asarray(z, dtype=float)
        return z * z * self.disparity_sigma_effective(z) / (self.f_px * self.baseline)

    def sigma_lateral(self, z: ArrayLike) -> Array:
        """``Px(z) sqrt(sigma_d^2 + B(z)^2 / 12)`` [m]."""
        sigma_u = np.sqrt(self.disparity_sigma**2 + self.blur_px(z) ** 2 / 12.0)
        return self.pixel_footprint(z) * sigma_u


@dataclass(frozen=True, eq=False)
class LookUpTable:
    """Vendor-style table against distance: Z-accuracy e_z [m], optics blur Ob [px], pixel size Px [m]."""

    distance: Array
    z_accuracy: Array
    optics_blur: Array
    pixel_size: Array
    path: Path | None = None

    @classmethod
    def from_csv(cls, path: str | Path | None = None) -> LookUpTable:
        """Load ``distance, z_accuracy, optics_blur, pixel_size`` (units in the header) and check them."""
        p = Path(path) if path is not None else datafiles.data_path(LUT_FILE)
        t = datafiles.read_table(
            p, {"distance": "length", "z_accuracy": "length", "optics_blur": "px", "pixel_size": "length"}
        )
        d = t["distance"]
        if np.any(np.diff(d) <= 0.0):
            row = int(np.flatnonzero(np.diff(d) <= 0.0)[0]) + 2
            raise DataFileError(f"{p}: data row {row}, column 'distance': distances must increase")
        for name in ("z_accuracy", "optics_blur", "pixel_size"):
            bad = np.flatnonzero(t[name] <= 0.0)
            if bad.size:
                raise DataFileError(f"{p}: data row {int(bad[0]) + 1}, column {name!r}: must be > 0")
        return cls(d, t["z_accuracy"], t["optics_blur"], t["pixel_size"], p)

    @classmethod
    def from_parameters(cls, params: StereoParameters, distance: ArrayLike) -> LookUpTable:
        """A table generated from camera parameters: ``e_z = sqrt(3) sigma_z`` (the half-width of the
        uniform distribution eq. 2.9 assumes), ``Ob = B(z)``, ``Px = Px(z)``."""
        d = np.asarray(distance, dtype=float)
        return cls(d, math.sqrt(3.0) * params.sigma_depth(d), params.blur_px(d), params.pixel_footprint(d))

    def at(self, z: float) -> tuple[float, float, float]:
        """``(e_z [m], Ob [px], Px [m])`` linearly interpolated at ``z``; outside the table is an error."""
        if not self.distance[0] <= z <= self.distance[-1]:
            raise InputError(
                f"distance: {z:.4g} m is outside the look-up table ({self.distance[0]:.4g} to {self.distance[-1]:.4g} m)"
            )
        return (
            float(np.interp(z, self.distance, self.z_accuracy)),
            float(np.interp(z, self.distance, self.optics_blur)),
            float(np.interp(z, self.distance, self.pixel_size)),
        )

    def to_csv(self, path: str | Path, header: str = "") -> None:
        """Write the table in the vendor-style format :meth:`from_csv` reads (mm and px)."""
        lines = [f"# {line}" for line in header.splitlines()]
        lines.append("distance [mm],z_accuracy [mm],optics_blur [px],pixel_size [mm]")
        for row in zip(self.distance, self.z_accuracy, self.optics_blur, self.pixel_size):
            d, ez, ob, px = row
            lines.append(f"{d * 1e3:.1f},{ez * 1e3:.5f},{ob:.5f},{px * 1e3:.5f}")
        Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


@dataclass(frozen=True, eq=False)
class LinearModel:
    """``sigma_i(d) = a_i + b_i d`` per axis i = x, y, z [m]; fitted to thesis Table 4.1's exp columns."""

    intercept: Array  # (3,) [m]
    slope: Array  # (3,) [m/m]

    @classmethod
    def from_table_4_1(cls, path: str | Path | None = None) -> LinearModel:
        p = Path(path) if path is not None else datafiles.data_path(TABLE_4_1_FILE)
        t = datafiles.read_table(p, {"distance": "length", "x_exp": "length", "y_exp": "length", "z_exp": "length"})
        A = np.stack([np.ones(t.n_rows), t["distance"]], axis=1)
        coef = np.linalg.lstsq(A, t.matrix(["x_exp", "y_exp", "z_exp"]), rcond=None)[0]
        return cls(coef[0].copy(), coef[1].copy())

    def sigma(self, z: float) -> Array:
        return np.maximum(self.intercept + self.slope * z, 0.0)


@dataclass(frozen=True, eq=False)
class CameraModel:
    """Translational error of a detected object's position, camera frame, as a function of distance.

    Parameters
    ----------
    params : StereoParameters
    method : {"stereo", "thesis", "experimental"}
        See the module docstring.
    lut : LookUpTable, optional
        For ``"thesis"``; default: the shipped ``ensenso_n35_lut.csv``.
    linear : LinearModel, optional
        For ``"experimental"``; default: fitted to Table 4.1.
    """

    params: StereoParameters
    method: Method = "stereo"
    lut: LookUpTable | None = None
    linear: LinearModel | None = None
    name: str = "camera"
    source: str = "thesis 2.3.1 (eq. 2.6, 2.9), 2.3.3; stereo formulas; Ensenso N35 datasheet"

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise InputError(f"method: unknown camera model {self.method!r}; allowed: {', '.join(METHODS)}")
        if self.method == "thesis" and self.lut is None:
            object.__setattr__(self, "lut", LookUpTable.from_csv())
        if self.method == "experimental" and self.linear is None:
            object.__setattr__(self, "linear", LinearModel.from_table_4_1())

    @classmethod
    def default(cls, method: Method = "stereo") -> CameraModel:
        return cls(StereoParameters.from_file(), method)

    def detectable(self, z: float) -> bool:
        """True when ``0 < z <= range_limit``."""
        return 0.0 < float(z) <= self.params.range_limit

    def sigmas(self, z: float) -> Array:
        """Standard deviations ``(sigma_x, sigma_y, sigma_z)`` [m] at distance ``z`` [m]."""
        z = checks.as_positive("distance", z)
        if z > self.params.range_limit:
            raise InputError(
                f"distance: {z:.4g} m is beyond the camera's range limit {self.params.range_limit:.4g} m "
                "(object not detectable)"
            )
        if self.method == "stereo":
            lat = float(self.params.sigma_lateral(z))
            return np.array([lat, lat, float(self.params.sigma_depth(z))])
        if self.method == "thesis":
            assert self.lut is not None
            e_z, ob, px = self.lut.at(z)
            var_xy_mm2 = ob * (px * 1e3) * self.params.reprojection_error  # eq. 2.6, read as mm^2
            sxy = math.sqrt(var_xy_mm2) * 1e-3
            return np.array([sxy, sxy, e_z / math.sqrt(3.0)])  # eq. 2.9
        assert self.linear is not None
        return self.linear.sigma(z)

    def covariance_camera(self, z: float) -> Array:
        """3x3 covariance [m^2] of the object's position in camera axes (diagonal, thesis 2.3.1)."""
        return np.diag(self.sigmas(z) ** 2)

    def pose(self, T, *, parent: str | None = "cam", child: str | None = "obj", **context: float) -> UncertainPose:
        """``Cam_T_Obj`` with the translational covariance rotated into the object (child) frame.

        Under a right error the position moves by ``R rho``, so a camera-axes covariance ``C``
        becomes ``R^T C R`` in the object frame. The distance is ``T[2, 3]`` unless given.
        """
        T = checks.as_transform("T", T)
        z = float(context.get("distance", T[2, 3]))
        R = T[:3, :3]
        cov = np.zeros((6, 6))
        cov[:3, :3] = R.T @ self.covariance_camera(z) @ R
        return UncertainPose(T, cov, parent, child)

    def parameters(self) -> tuple[Parameter, ...]:
        p, s = self.params, self.params.sources
        out = [
            Parameter("method", self.method, "-", "thesis 2.3 (eq. 2.6/2.9 'thesis', 2.3.3 'experimental')"),
            Parameter("baseline", p.baseline * 1e3, "mm", s.get("baseline", "")),
            Parameter("focal_length", p.focal_length * 1e3, "mm", s.get("focal_length", "")),
            Parameter("f_px", round(p.f_px, 1), "px", "focal_length / pixel_pitch"),
            Parameter("pixel_pitch", p.pixel_pitch * 1e6, "um", s.get("pixel_pitch", "")),
            Parameter("resolution", f"{p.width}x{p.height}", "px", s.get("width", "")),
            Parameter("disparity_sigma", p.disparity_sigma, "px", s.get("disparity_sigma", "")),
            Parameter("focus_distance", p.focus_distance, "m", s.get("focus_distance", "")),
            Parameter("f_number", p.f_number, "-", s.get("f_number", "")),
            Parameter("wavelength", p.wavelength * 1e6, "um", s.get("wavelength", "")),
            Parameter("range_limit", p.range_limit, "m", s.get("range_limit", "")),
        ]
        if self.method == "thesis":
            out.append(Parameter("reprojection_error", p.reprojection_error, "px", s.get("reprojection_error", "")))
        if self.method == "experimental" and self.linear is not None:
            for ax, a, b in zip("xyz", self.linear.intercept, self.linear.slope):
                out.append(Parameter(f"sigma_{ax}", f"{a * 1e3:.4f} + {b * 1e3:.4f} d", "mm (d in m)", "fit to Table 4.1"))
        return tuple(out)
