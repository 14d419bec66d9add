"""Pose of a matched object, with rotational uncertainty from a least-squares rigid fit.

The thesis gives the object's pose no rotational variance (its first future-work item). A surface
matcher fits the object model to the measured points; that fit's covariance follows from the point
noise, the object's size and the number of points.

Derivation (unweighted least squares, as ICP / surface matching minimise)
----------------------------------------------------------------------
Model points ``q_i`` (object frame), measured points ``m_i = R q_i + t + n_i`` (camera frame) with
independent noise ``n_i ~ N(0, S_i)``. Perturb the pose on the right, ``T exp(xi)``: to first order
``T exp(xi) q_i = T q_i + R A_i xi`` with ``A_i = [I, -skew(q_i)]`` (3x6). The fit
``min_xi sum |m_i - T exp(xi) q_i|^2`` is then linear least squares with solution

    xi_hat = H^-1 sum_i A_i^T R^T n_i,    H = sum_i A_i^T A_i,

so (``R^T R = I``) the covariance of the fitted pose's local error is the sandwich

    Sigma_fit = H^-1 (sum_i A_i^T R^T S_i R A_i) H^-1,                       (6x6, object frame)

exact for the linearised fit and ``sigma^2 H^-1`` for isotropic noise. With the origin at the
points' centroid ``H = blockdiag(N I, sum_i (|q_i|^2 I - q_i q_i^T))``: the rotational variance about
an axis is ``sigma^2 / (N r_perp^2)`` (``r_perp^2`` the mean squared distance from that axis), i.e.
``sigma_theta = sigma / (sqrt(N) r)``. For N points spread over a sphere of radius r,
``sum (|q|^2 I - q q^T) = (2/3) N r^2 I``, so ``sigma_theta = sigma / (r sqrt(2 N / 3))``.

Which points, how many: the visible surface (outward normal within ``90 deg - grazing_limit`` of the
line of sight; the Ensenso manual: surfaces seen at less than ~30 deg are lost) on a grid whose
spacing is the disparity noise's correlation width ``w Px(z)`` (w = 7 px): points closer than that
share their error and do not average. The point noise is the stereo model's per-point noise
(:class:`~shared_control.models.camera.StereoParameters`: lateral and depth, at each point's depth).

The object's total covariance is the camera model's translational covariance (what the thesis
measured after matching; the part common to all points) plus ``Sigma_fit``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared_control import checks
from shared_control.errors import DataFileError, InputError
from shared_control.models import datafiles
from shared_control.models.base import Parameter
from shared_control.models.camera import CameraModel, Method
from shared_control.uncertainty import se3
from shared_control.uncertainty.pose import UncertainPose

Array = NDArray[np.float64]
SHAPE_FILE = "knob.toml"


def fit_information(q: Array) -> Array:
    """``H = sum_i A_i^T A_i`` (6x6) of model points ``q`` (N, 3) [m]."""
    Q = se3.skew(q)  # (N, 3, 3)
    H = np.zeros((6, 6))
    n = q.shape[0]
    H[:3, :3] = n * np.eye(3)
    H[:3, 3:] = -Q.sum(axis=0)
    H[3:, :3] = H[:3, 3:].T
    H[3:, 3:] = np.einsum("nji,njk->ik", Q, Q)
    return H


def ls_fit_covariance(q: ArrayLike, R: ArrayLike, point_covs: ArrayLike) -> Array:
    """Covariance (6x6, object frame, local error) of an unweighted least-squares rigid fit.

    Parameters
    ----------
    q : array, shape (N, 3)
        Model points in the object frame [m], N >= 3 and not collinear.
    R : array, shape (3, 3)
        Rotation of the object in the camera frame.
    point_covs : array, shape (N, 3, 3) or (3, 3)
        Noise covariance of each measured point in camera axes [m^2].
    """
    q = checks.as_float_array("q", q, (None, 3))
    R = checks.as_float_array("R", R, (3, 3))
    S = np.asarray(point_covs, dtype=float)
    if S.shape == (3, 3):
        S = np.broadcast_to(S, (q.shape[0], 3, 3))
    if S.shape != (q.shape[0], 3, 3):
        raise InputError(f"point_covs: expected shape ({q.shape[0]}, 3, 3) or (3, 3), got {S.shape}")
    H = fit_information(q)
    if q.shape[0] < 3 or np.linalg.cond(H) > 1e12:
        raise InputError(f"q: {q.shape[0]} points do not determine a rigid pose (need >= 3, not collinear)")
    A = np.zeros((q.shape[0], 3, 6))
    A[:, :, :3] = np.eye(3)
    A[:, :, 3:] = -se3.skew(q)
    S_obj = np.einsum("ji,njk,kl->nil", R, S, R)  # R^T S_i R
    M = np.einsum("nji,njk,nkl->il", A, S_obj, A)
    Hi = np.linalg.inv(H)
    C = Hi @ M @ Hi
    return 0.5 * (C + C.T)


def fit_rigid(q: ArrayLike, m: ArrayLike) -> Array:
    """Least-squares rigid fits ``min_T sum_i |m_i - T q_i|^2`` (Kabsch / Umeyama, no scale).

    Parameters
    ----------
    q : array, shape (N, 3)
        Model points, object frame [m].
    m : array, shape (F, N, 3) or (N, 3)
        Measured points, camera frame [m], one set per frame.

    Returns
    -------
    array, shape (F, 4, 4) or (4, 4)
        ``Cam_T_Obj`` of each frame (the simulated matcher of ``reproduce validation``).
    """
    q = np.asarray(q, dtype=float)
    m = np.asarray(m, dtype=float)
    single = m.ndim == 2
    if single:
        m = m[None]
    qc = q.mean(axis=0)
    mc = m.mean(axis=1)
    K = np.einsum("fni,nj->fij", m - mc[:, None, :], q - qc)  # sum (m - mc)(q - qc)^T
    U, _, Vt = np.linalg.svd(K)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.zeros((m.shape[0], 3, 3))
    D[:, 0, 0] = 1.0
    D[:, 1, 1] = 1.0
    D[:, 2, 2] = d
    R = U @ D @ Vt
    T = np.zeros((m.shape[0], 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = mc - np.einsum("fij,j->fi", R, qc)
    T[:, 3, 3] = 1.0
    return T[0] if single else T


def rotation_sigma_sphere(sigma: float, radius: float, n: int) -> float:
    """``sigma / (r sqrt(2 n / 3))`` [rad]: rotation sigma of a fit to n points spread on a sphere."""
    return float(sigma) / (float(radius) * math.sqrt(2.0 * n / 3.0))


@dataclass(frozen=True)
class Cylinder:
    """The object's shape: a cylinder about its z axis, base at z = 0 [m]."""

    radius: float
    height: float

    @classmethod
    def from_file(cls, path: str | Path | None = None) -> Cylinder:
        p = Path(path) if path is not None else datafiles.data_path(SHAPE_FILE)
        doc = datafiles.read_toml(p)
        r = datafiles.quantity(p, doc, "radius", "length")
        h = datafiles.quantity(p, doc, "height", "length")
        if r <= 0.0 or h <= 0.0:
            raise DataFileError(f"{p}: keys 'radius' and 'height' must be > 0, got {r!r}, {h!r}")
        return cls(r, h)

    def surface_grid(self, spacing: float) -> tuple[Array, Array]:
        """Points (N, 3) and outward normals (N, 3) on the side and the top, about ``spacing`` apart."""
        spacing = checks.as_positive("spacing", spacing)
        n_around = max(8, int(round(2.0 * math.pi * self.radius / spacing)))
        n_up = max(2, int(round(self.height / spacing)) + 1)
        a = (np.arange(n_around) + 0.5) * 2.0 * math.pi / n_around
        z = (np.arange(n_up) + 0.5) * self.height / n_up
        A, Z = np.meshgrid(a, z, indexing="ij")
        side = np.stack([self.radius * np.cos(A).ravel(), self.radius * np.sin(A).ravel(), Z.ravel()], axis=1)
        side_n = np.stack([np.cos(A).ravel(), np.sin(A).ravel(), np.zeros(A.size)], axis=1)
        g = (np.arange(-self.radius, self.radius + 1e-12, spacing))
        g = g - g.mean()
        X, Y = np.meshgrid(g, g, indexing="ij")
        inside = X**2 + Y**2 <= self.radius**2
        top = np.stack([X[inside], Y[inside], np.full(int(inside.sum()), self.height)], axis=1)
        top_n = np.tile([0.0, 0.0, 1.0], (top.shape[0], 1))
        return np.concatenate([side, top]), np.concatenate([side_n, top_n])


@dataclass(frozen=True, eq=False)
class ObjectPoseModel:
    """``Cam_T_Obj`` of a matched object: camera translational model plus the least-squares fit term.

    Parameters
    ----------
    camera : CameraModel
        Gives the translational covariance (common to all points) and the stereo parameters that
        give the per-point noise, the grid spacing and the grazing limit.
    shape : Cylinder
        The object model.
    """

    camera: CameraModel
    shape: Cylinder
    name: str = "object_pose"
    source: str = "least-squares rigid fit (this module's docstring); thesis future work 1"

    @classmethod
    def default(cls, method: Method = "stereo") -> ObjectPoseModel:
        return cls(CameraModel.default(method), Cylinder.from_file())

    def visible_points(self, T_cam_obj: Array) -> Array:
        """Model points (object frame) the camera sees, on the correlation-width grid."""
        p = self.camera.params
        z = float(T_cam_obj[2, 3])
        q, nrm = self.shape.surface_grid(p.correlation_width * float(p.pixel_footprint(z)))
        cam_in_obj = se3.inv(T_cam_obj)[:3, 3]
        view = cam_in_obj - q
        view /= np.linalg.norm(view, axis=1, keepdims=True)
        return q[np.einsum("ij,ij->i", nrm, view) > math.sin(p.grazing_limit)]

    def point_covariances(self, T_cam_obj: Array, q: Array) -> Array:
        """Independent per-point noise (N, 3, 3) in camera axes: stereo lateral and depth at each point."""
        p = self.camera.params
        z = (q @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3])[:, 2]
        S = np.zeros((q.shape[0], 3, 3))
        lat = p.sigma_lateral(z) ** 2
        S[:, 0, 0] = lat
        S[:, 1, 1] = lat
        S[:, 2, 2] = p.sigma_depth(z) ** 2
        return S

    def fit_covariance(self, T_cam_obj: ArrayLike) -> Array:
        """``Sigma_fit`` (6x6, object frame) at this pose."""
        T = checks.as_transform("T", T_cam_obj)
        q = self.visible_points(T)
        if q.shape[0] < 3:
            raise InputError(f"T: only {q.shape[0]} visible model points at this pose; the object is not measurable")
        return ls_fit_covariance(q, T[:3, :3], self.point_covariances(T, q))

    def pose(self, T, *, parent: str | None = "cam", child: str | None = "obj", **context: float) -> UncertainPose:
        """``Cam_T_Obj`` with camera translational covariance plus the fit covariance (object frame)."""
        base = self.camera.pose(T, parent=parent, child=child, **context)
        return UncertainPose(base.T, base.cov + self.fit_covariance(base.T), parent, child)

    def parameters(self) -> tuple[Parameter, ...]:
        p = self.camera.params
        return (
            Parameter("radius", self.shape.radius * 1e3, "mm", "knob.toml (assumed)"),
            Parameter("height", self.shape.height * 1e3, "mm", "knob.toml (assumed)"),
            Parameter("correlation_width", p.correlation_width, "px", p.sources.get("correlation_width", "")),
            Parameter("grazing_limit", math.degrees(p.grazing_limit), "deg", p.sources.get("grazing_limit", "")),
        )
