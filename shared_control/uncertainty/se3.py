"""SE(3) and SO(3) maps in the thesis's order: twists are ``xi = [rho, phi]`` (translation first).

Conventions (one place for them):

- ``hat(xi) = [[skew(phi), rho], [0, 0]]`` (4x4), ``exp(xi) = expm(hat(xi))``, ``log = exp^-1``.
- A pose error is right-multiplied (local, thesis eq. 3.4): ``T_true = T_nominal @ exp(xi)``;
  its first-order form is ``T (I + hat(xi))``.
- ``adjoint(T) = [[R, skew(p) R], [0, R]]`` so that ``T exp(xi) T^-1 = exp(adjoint(T) xi)``.
  The thesis's ``J(T)`` (eq. 3.11) is ``adjoint(inv(T))``.
- ``curly(xi) = [[skew(phi), skew(rho)], [0, skew(phi)]]``, the 6x6 ``ad`` operator (Barfoot's
  "curly hat"), so that ``adjoint(exp(xi)) = expm(curly(xi))``.

All functions accept a single element (``(6,)``, ``(3,)``, ``(4, 4)``) or a stack with a leading
batch axis (``(N, 6)``, ``(N, 4, 4)``). Small angles use Taylor series, so nothing divides by zero.
No input validation here: these are kernels; validation is at the public types (:mod:`checks`).

Reference: T. D. Barfoot, *State Estimation for Robotics*, 2017, ch. 7 (with the order of the
twist as here, translation first).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared_control.errors import InputError

Array = NDArray[np.float64]

_SMALL = 1e-2  # below this angle [rad] the closed forms give way to Taylor series (error < 1e-15)


def skew(v: Array) -> Array:
    """``skew(v) @ w == cross(v, w)``; shape (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1] = -v[..., 2]
    S[..., 0, 2] = v[..., 1]
    S[..., 1, 0] = v[..., 2]
    S[..., 1, 2] = -v[..., 0]
    S[..., 2, 0] = -v[..., 1]
    S[..., 2, 1] = v[..., 0]
    return S


def hat(xi: Array) -> Array:
    """4x4 matrix of a twist ``[rho, phi]``; shape (..., 6) -> (..., 4, 4)."""
    xi = np.asarray(xi, dtype=float)
    X = np.zeros(xi.shape[:-1] + (4, 4))
    X[..., :3, :3] = skew(xi[..., 3:])
    X[..., :3, 3] = xi[..., :3]
    return X


def vee(X: Array) -> Array:
    """Inverse of :func:`hat`; shape (..., 4, 4) -> (..., 6)."""
    X = np.asarray(X, dtype=float)
    return np.stack(
        [X[..., 0, 3], X[..., 1, 3], X[..., 2, 3], X[..., 2, 1], X[..., 0, 2], X[..., 1, 0]], axis=-1
    )


def curly(xi: Array) -> Array:
    """6x6 ``ad`` operator of a twist: ``[[skew(phi), skew(rho)], [0, skew(phi)]]``."""
    xi = np.asarray(xi, dtype=float)
    A = np.zeros(xi.shape[:-1] + (6, 6))
    P = skew(xi[..., 3:])
    A[..., :3, :3] = P
    A[..., 3:, 3:] = P
    A[..., :3, 3:] = skew(xi[..., :3])
    return A


def _so3_coefficients(theta: Array) -> tuple[Array, Array, Array]:
    """``a = sin t / t``, ``b = (1 - cos t) / t^2``, ``c = (t - sin t) / t^3``, safe at t = 0."""
    small = theta < _SMALL
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    a = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - np.cos(t)) / (t * t))
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0, (t - np.sin(t)) / (t * t * t))
    return a, b, c


def so3_exp(phi: Array) -> Array:
    """Rotation matrix of a rotation vector (Rodrigues); (..., 3) -> (..., 3, 3)."""
    phi = np.asarray(phi, dtype=float)
    theta = np.linalg.norm(phi, axis=-1)
    a, b, _ = _so3_coefficients(theta)
    K = skew(phi)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def so3_left_jacobian(phi: Array) -> Array:
    """Left Jacobian of SO(3): ``I + b K + c K^2``; (..., 3) -> (..., 3, 3)."""
    phi = np.asarray(phi, dtype=float)
    theta = np.linalg.norm(phi, axis=-1)
    _, b, c = _so3_coefficients(theta)
    K = skew(phi)
    return np.eye(3) + b[..., None, None] * K + c[..., None, None] * (K @ K)


def so3_left_jacobian_inv(phi: Array) -> Array:
    """Inverse of :func:`so3_left_jacobian`: ``I - K/2 + d K^2``; (..., 3) -> (..., 3, 3)."""
    phi = np.asarray(phi, dtype=float)
    theta = np.linalg.norm(phi, axis=-1)
    small = theta < 0.1  # the closed form cancels badly; the series is exact to 1e-16 below 0.1
    t = np.where(small, 1.0, theta)
    t2 = theta * theta
    with np.errstate(invalid="ignore", divide="ignore"):
        d_closed = (1.0 - t * np.sin(t) / (2.0 * (1.0 - np.cos(t)))) / (t * t)
    d_series = 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0 + t2 * t2 * t2 / 1209600.0
    d = np.where(small, d_series, d_closed)
    K = skew(phi)
    return np.eye(3) - 0.5 * K + d[..., None, None] * (K @ K)


def so3_log(R: Array) -> Array:
    """Rotation vector of a rotation matrix, angle in [0, pi]; (..., 3, 3) -> (..., 3).

    Goes through the unit quaternion (Shepperd's method), which is accurate at every angle,
    including near 0 and near pi where the arccos-of-trace formula loses precision.
    """
    q = rotation_to_quaternion(R)  # w, x, y, z with w >= 0
    w = q[..., 0]
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    small = s < 1e-12
    # angle = 2 atan2(s, w); phi = angle * v / s, and angle / s -> 2 / w as s -> 0
    factor = np.where(small, 2.0 / np.maximum(w, 1e-300), 2.0 * np.arctan2(s, w) / np.where(small, 1.0, s))
    return factor[..., None] * v


def rotation_to_quaternion(R: Array) -> Array:
    """Unit quaternion ``[w, x, y, z]`` with ``w >= 0`` of rotation matrices (..., 3, 3) -> (..., 4)."""
    R = np.asarray(R, dtype=float)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    cands = np.stack([tr, m00, m11, m22], axis=-1)
    k = np.argmax(cands, axis=-1)
    q = np.empty(R.shape[:-2] + (4,))
    # Case w largest
    r = np.sqrt(np.maximum(1.0 + tr, 0.0))
    qw = np.stack([0.5 * r, (R[..., 2, 1] - R[..., 1, 2]), (R[..., 0, 2] - R[..., 2, 0]), (R[..., 1, 0] - R[..., 0, 1])], -1)
    qw[..., 1:] /= np.where(r > 0, 2.0 * r, 1.0)[..., None]
    r = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 0.0))
    qx = np.stack([(R[..., 2, 1] - R[..., 1, 2]), 0.5 * r, (R[..., 0, 1] + R[..., 1, 0]), (R[..., 0, 2] + R[..., 2, 0])], -1)
    qx[..., [0, 2, 3]] /= np.where(r > 0, 2.0 * r, 1.0)[..., None]
    r = np.sqrt(np.maximum(1.0 - m00 + m11 - m22, 0.0))
    qy = np.stack([(R[..., 0, 2] - R[..., 2, 0]), (R[..., 0, 1] + R[..., 1, 0]), 0.5 * r, (R[..., 1, 2] + R[..., 2, 1])], -1)
    qy[..., [0, 1, 3]] /= np.where(r > 0, 2.0 * r, 1.0)[..., None]
    r = np.sqrt(np.maximum(1.0 - m00 - m11 + m22, 0.0))
    qz = np.stack([(R[..., 1, 0] - R[..., 0, 1]), (R[..., 0, 2] + R[..., 2, 0]), (R[..., 1, 2] + R[..., 2, 1]), 0.5 * r], -1)
    qz[..., [0, 1, 2]] /= np.where(r > 0, 2.0 * r, 1.0)[..., None]
    q = np.choose(k[..., None], [qw, qx, qy, qz])
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def exp(xi: Array) -> Array:
    """SE(3) exponential of twists ``[rho, phi]``; (..., 6) -> (..., 4, 4)."""
    xi = np.asarray(xi, dtype=float)
    phi = xi[..., 3:]
    theta = np.linalg.norm(phi, axis=-1)
    a, b, c = _so3_coefficients(theta)
    K = skew(phi)
    K2 = K @ K
    T = np.zeros(xi.shape[:-1] + (4, 4))
    T[..., :3, :3] = np.eye(3) + a[..., None, None] * K + b[..., None, None] * K2
    J = np.eye(3) + b[..., None, None] * K + c[..., None, None] * K2
    T[..., :3, 3] = np.einsum("...ij,...j->...i", J, xi[..., :3])
    T[..., 3, 3] = 1.0
    return T


def log(T: Array) -> Array:
    """SE(3) logarithm, rotation angle in [0, pi]; (..., 4, 4) -> (..., 6)."""
    T = np.asarray(T, dtype=float)
    phi = so3_log(T[..., :3, :3])
    rho = np.einsum("...ij,...j->...i", so3_left_jacobian_inv(phi), T[..., :3, 3])
    return np.concatenate([rho, phi], axis=-1)


def inv(T: Array, out: Array | None = None) -> Array:
    """Inverse of rigid transforms, exact: ``T_b_a = T_a_b^-1 = [[R^T, -R^T p], [0, 1]]``; (..., 4, 4).

    ``T`` must be rigid (``R`` orthonormal; not checked here). ``out``, optional, a float array of
    ``T``'s shape that receives the inverse (it may be ``T`` itself) and is returned; by default a
    new array.
    """
    T = np.asarray(T, dtype=float)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    p = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    if out is None:
        out = np.zeros_like(T)
    else:
        if out.shape != T.shape:
            raise InputError(f"out: expected shape {T.shape} to match T, got {out.shape}")
        if np.may_share_memory(out, T):
            Rt = Rt.copy()
        out[..., 3, :3] = 0.0
    out[..., :3, :3] = Rt
    out[..., :3, 3] = p
    out[..., 3, 3] = 1.0
    return out


def adjoint(T: Array) -> Array:
    """6x6 adjoint ``[[R, skew(p) R], [0, R]]`` of transforms; (..., 4, 4) -> (..., 6, 6)."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    A = np.zeros(T.shape[:-2] + (6, 6))
    A[..., :3, :3] = R
    A[..., 3:, 3:] = R
    A[..., :3, 3:] = skew(T[..., :3, 3]) @ R
    return A


def adjoint_inv(T: Array) -> Array:
    """``adjoint(inv(T)) = [[R^T, -R^T skew(p)], [0, R^T]]``: the thesis's J(T), eq. 3.11."""
    T = np.asarray(T, dtype=float)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    A = np.zeros(T.shape[:-2] + (6, 6))
    A[..., :3, :3] = Rt
    A[..., 3:, 3:] = Rt
    A[..., :3, 3:] = -Rt @ skew(T[..., :3, 3])
    return A


def transform(R: ArrayLike | None = None, p: ArrayLike | None = None) -> Array:
    """4x4 transform from a rotation matrix (default identity) and a translation (default 0)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if p is not None:
        T[:3, 3] = p
    return T


def rot_x(angle: float) -> Array:
    """Rotation matrix about x by ``angle`` [rad]."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> Array:
    """Rotation matrix about y by ``angle`` [rad]."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> Array:
    """Rotation matrix about z by ``angle`` [rad]."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_zyx(rz: float, ry: float, rx: float) -> Array:
    """``R_z(rz) R_y(ry) R_x(rx)``: the KUKA A, B, C convention of thesis Table 2.6 [rad]."""
    return rot_z(rz) @ rot_y(ry) @ rot_x(rx)
