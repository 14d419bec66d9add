"""Robot-robot base calibration (thesis section 2.6, eq. 2.20 and Table 2.6).

Each arm is calibrated to a common external frame (KUKA 3-point method):

    Base1_T_Base2 = Base1_T_Ext (Base2_T_Ext)^-1                                (eq. 2.20)

Table 2.6 lists ten calibrations ``Base_T_Ext`` of one arm (X, Y, Z in mm; KUKA A, B, C =
RotZ, RotY, RotX in degrees, ``R = Rz Ry Rx``). Their mean is the Karcher mean on SE(3)
(``T <- T exp(mean_i log(T^-1 T_i))``), their covariance the full 6x6 sample covariance (ddof 1) of
``xi_i = log(T_mean^-1 T_i)``: the local error in the Ext frame, correlations included. The thesis
measured one arm only; the model gives both arms that covariance ("an ideal error is
hypothesised", 2.6) and propagates eq. 2.20: the chain's ``Base2_T_Base1 = Base2_T_Ext (Base1_T_Ext)^-1``.

Erratum (digest 9.6): the printed sigma of RotY, 0.1754 deg, is 0.1574 deg from the runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared_control import checks
from shared_control.models import datafiles
from shared_control.models.base import Parameter
from shared_control.uncertainty import se3
from shared_control.uncertainty.compound import Method, compose
from shared_control.uncertainty.pose import UncertainPose

Array = NDArray[np.float64]
TABLE_FILE = "base_calibration_table_2_6.csv"
COLUMNS = ["x", "y", "z", "rot_z", "rot_y", "rot_x"]


def karcher_mean(Ts: Array, iterations: int = 20) -> Array:
    """Mean pose of a stack (N, 4, 4) under right errors."""
    T = Ts[0].copy()
    for _ in range(iterations):
        step = se3.log(se3.inv(T)[None] @ Ts).mean(axis=0)
        T = T @ se3.exp(step)
        if np.linalg.norm(step) < 1e-15:
            break
    return T


@dataclass(frozen=True, eq=False)
class BaseCalibrationModel:
    """``Base_T_Ext`` runs of Table 2.6, their mean and sample covariance; eq. 2.20 for the chain."""

    params: Array  # (n, 6): x, y, z [m], rot_z, rot_y, rot_x [rad]
    T_runs: Array  # (n, 4, 4)
    T_mean: Array
    cov_ext: Array  # (6, 6) local error of Base_T_Ext, Ext frame
    printed_sigma: Array  # (6,) SI, as printed
    name: str = "base_calibration"
    source: str = "thesis 2.6, eq. 2.20, Table 2.6 (full sample covariance of the ten runs)"

    @classmethod
    def from_file(cls, path: str | Path | None = None) -> BaseCalibrationModel:
        p = Path(path) if path is not None else datafiles.data_path(TABLE_FILE)
        t = datafiles.read_table(p, {"run": "-", **{c: ("length" if c in "xyz" else "angle") for c in COLUMNS}})
        P = t.matrix(COLUMNS)
        Ts = np.stack([se3.transform(se3.rot_zyx(*row[3:]), row[:3]) for row in P])
        Tm = karcher_mean(Ts)
        xi = se3.log(se3.inv(Tm)[None] @ Ts)
        cov = np.cov(xi, rowvar=False, ddof=1)
        printed = np.array([float(v) for v in t.meta.get("printed_sigma", "").split("(")[0].split()])
        scale = np.array([1e-3] * 3 + [np.pi / 180.0] * 3)
        return cls(P, Ts, Tm, 0.5 * (cov + cov.T), printed * scale if printed.size == 6 else np.full(6, np.nan))

    def parameter_sigma(self) -> Array:
        """Sample std (ddof 1) of the printed parameters X, Y, Z, RotZ, RotY, RotX [m, rad]."""
        return self.params.std(axis=0, ddof=1)

    def distance_sigma(self) -> float:
        """Std (ddof 1) of ``|(X, Y, Z)|`` over the runs [m] (the thesis's 0.3652 mm)."""
        return float(np.linalg.norm(self.params[:, :3], axis=1).std(ddof=1))

    def base_T_ext(self, T: ArrayLike | None = None, parent: str | None = None) -> UncertainPose:
        """One arm's ``Base_T_Ext`` (mean of the runs unless ``T`` is given) with ``cov_ext``."""
        mean = self.T_mean if T is None else checks.as_transform("T", T)
        return UncertainPose(mean, self.cov_ext, parent, "ext")

    def base2_T_base1(self, T_base2_ext: ArrayLike, T_base1_ext: ArrayLike,
                      method: Method = "first_order") -> UncertainPose:
        """``Base2_T_Base1 = Base2_T_Ext (Base1_T_Ext)^-1`` (eq. 2.20) with both arms' covariance ``cov_ext``.

        The inverse is exact; the product is compounded with ``method``.
        """
        a = self.base_T_ext(T_base2_ext, "base2")
        b = self.base_T_ext(T_base1_ext, "base1").inverse()
        return compose(a, b, method=method)

    def pose(self, T, *, parent: str | None = "base2", child: str | None = "base1", **context: float) -> UncertainPose:
        """``Base2_T_Base1 = T`` with eq. 2.20's covariance, arm 2 calibrated to the mean of the runs
        and arm 1 to ``T^-1 Base2_T_Ext``."""
        T = checks.as_transform("T", T)
        out = self.base2_T_base1(self.T_mean, se3.inv(T) @ self.T_mean)
        return UncertainPose(T, out.cov, parent, child)

    def parameters(self) -> tuple[Parameter, ...]:
        s = np.sqrt(np.diag(self.cov_ext))
        ps = self.parameter_sigma()
        return (
            Parameter("runs", self.params.shape[0], "-", "Table 2.6"),
            Parameter("sigma_params_xyz", str(np.round(ps[:3] * 1e3, 4).tolist()), "mm", "from the runs"),
            Parameter("sigma_params_ZYX", str(np.round(np.degrees(ps[3:]), 4).tolist()), "deg",
                      "from the runs (printed RotY 0.1754 is 0.1574: erratum)"),
            Parameter("sigma_local_translation", str(np.round(s[:3] * 1e3, 4).tolist()), "mm", "log of runs"),
            Parameter("sigma_local_rotation", str(np.round(np.degrees(s[3:]), 4).tolist()), "deg", "log of runs"),
            Parameter("distance_sigma", round(self.distance_sigma() * 1e3, 4), "mm", "thesis 2.6: 0.3652"),
        )
