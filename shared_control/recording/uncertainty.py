"""The estimate's uncertainty as geometry: position ellipsoids, the axis cone, their colour, their image.

Frames. ``cov_hole`` (6, 6) is the covariance of the right error ``xi = [rho, phi]`` of the hole
estimate in the *estimated hole* frame (``T_true = T_est exp(hat(xi))``, se3.py order). To first
order the true entry point is ``p_est + R_est rho``, so the position covariance in the estimated
hole frame is ``Sigma_p = cov_hole[:3, :3]`` and in the world ``R_est Sigma_p R_est^T``; the true
axis direction is ``R_est (z + phi x z) = R_est (z + [phi_y, -phi_x, 0])``, so the axis's lateral
deviation ``d = M phi_xy``, ``M = [[0, 1], [-1, 0]]``, has covariance ``M Sigma_phi_xy M^T``.

Ellipsoid at probability ``P``: ``{x : x^T Sigma_p^-1 x <= k^2}``, ``k = sqrt(chi2.ppf(P, 3))``
(:func:`~shared_control.recording.settings.sigma_scale`): half-axes ``k sqrt(lambda_i)`` along the
eigenvectors of ``Sigma_p``. Cone at ``P``: half-angles ``atan(k2 sqrt(mu_i))``, ``k2`` with 2 dof,
``mu_i`` the eigenvalues of the axis deviation's covariance.

Colour (thesis 4.3, digest section 8: "colour and size follow the precision"): the precision in
tolerance units of the worst direction, ``s = 1 / (1 + lambda_max(W Sigma_p W))``, ``W = diag(1 / t)``
with ``t`` the guidance tolerance (as in :mod:`shared_control.guidance.gains`): ``s -> 1`` (green)
when the estimate is far tighter than the tolerance, ``1/2`` (yellow) at the tolerance, ``-> 0``
(red) when it is much looser. A direction the guidance leaves free (zero nominal stiffness, by default
the axis) gets ``t = inf`` from the recorder: it does not count, as the gains marginalise it.

Image of an ellipsoid (Hartley & Zisserman 2004, 8.3, the dual quadric): with ``A = k^2 Sigma_w``
and centre ``c`` (world), ``Q* = [[A - c c^T, -c], [-c^T, -1]]``; under ``P = K [R | t]`` the
outline is the conic with dual ``C* = P Q* P^T``; :func:`project_ellipsoid` returns points on it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
_FLIP = np.array([[0.0, 1.0], [-1.0, 0.0]])


def _sym_eig(S: Array) -> tuple[Array, Array]:
    """Eigenvalues (clipped at 0) and a right-handed eigenvector basis of symmetric matrices (..., n, n)."""
    w, V = np.linalg.eigh(0.5 * (S + np.swapaxes(S, -1, -2)))
    if V.shape[-1] == 3:
        det = np.linalg.det(V)
        V[..., :, 2] *= np.where(det < 0, -1.0, 1.0)[..., None]
    return np.maximum(w, 0.0), V


def position_ellipsoids(cov_hole: Array, k: float | Array) -> tuple[Array, Array]:
    """Half-axes (N, 3) [m] and orientation quaternions ``[x, y, z, w]`` (N, 4) in the estimated hole frame.

    ``cov_hole`` (N, 6, 6) [SI]; ``k`` the Mahalanobis radius (e.g. 2.795 for 95 %), or an array
    (M,) of radii: then the half-axes are (N, M, 3), one ellipsoid per radius (same axes). Rows with
    a non-finite covariance give NaN.
    """
    C = np.asarray(cov_hole, dtype=float)[..., :3, :3]
    ks = np.atleast_1d(np.asarray(k, dtype=float))
    ok = np.isfinite(C).all(axis=(-1, -2))
    out_h = np.full(C.shape[:-2] + (len(ks), 3), np.nan)
    out_q = np.full(C.shape[:-2] + (4,), np.nan)
    if ok.any():
        w, V = _sym_eig(C[ok])
        out_h[ok] = ks[None, :, None] * np.sqrt(w)[:, None, :]
        from shared_control.recording.scene import quat_xyzw

        out_q[ok] = quat_xyzw(V)
    return (out_h[..., 0, :] if np.ndim(k) == 0 else out_h), out_q


def axis_cone(cov_hole: Array, k2: float) -> tuple[Array, Array]:
    """Half-angles (N, 2) [rad] of the axis cone and its roll about the hole's z (N,) [rad].

    The cone's principal directions are the eigenvectors of ``M Sigma_phi_xy M^T`` (module
    docstring); angle ``i`` is ``atan(k2 sqrt(mu_i))`` along the axis rotated by ``roll`` from x.
    """
    C = np.asarray(cov_hole, dtype=float)[..., 3:5, 3:5]
    D = _FLIP @ C @ _FLIP.T
    ok = np.isfinite(D).all(axis=(-1, -2))
    ang = np.full(D.shape[:-1], np.nan)
    roll = np.full(D.shape[:-2], np.nan)
    if ok.any():
        w, V = _sym_eig(D[ok])
        ang[ok] = np.arctan(k2 * np.sqrt(w))
        roll[ok] = np.arctan2(V[..., 1, 0], V[..., 0, 0])
    return ang, roll


def precision_fraction(cov_hole: Array, tolerance_m: Array) -> Array:
    """``s = 1 / (1 + lambda_max(W Sigma_p W))`` (N,) in (0, 1]; NaN where the covariance is not finite."""
    C = np.asarray(cov_hole, dtype=float)[..., :3, :3]
    W = 1.0 / np.asarray(tolerance_m, dtype=float)
    Z = C * W[:, None] * W[None, :]
    ok = np.isfinite(Z).all(axis=(-1, -2))
    out = np.full(Z.shape[:-2], np.nan)
    if ok.any():
        out[ok] = 1.0 / (1.0 + largest_eigenvalue3(Z[ok]))
    return out


def largest_eigenvalue3(S: Array) -> Array:
    """The largest eigenvalue (...,) of symmetric 3 x 3 matrices ``S`` (..., 3, 3), in closed form.

    The trigonometric solution of the characteristic cubic (Smith 1961): with ``q = tr(S) / 3``,
    ``p = sqrt(tr((S - q I)^2) / 6)`` and ``r = det((S - q I) / p) / 2`` (clipped to [-1, 1]),
    ``lambda_max = q + 2 p cos(acos(r) / 3)``; ``q`` when ``p = 0`` (``S = q I``), of ``S``
    symmetrised (each off-diagonal pair replaced by its mean).
    Agrees with ``numpy.linalg.eigvalsh(S)[..., -1]`` to rounding, except where the two largest
    eigenvalues (nearly) coincide: ``acos`` is steep at -1, the error grows to ~sqrt(eps) relative
    (``tests/test_recording_parts.py``), far below what a colour or a plotted precision shows.
    """
    S = np.asarray(S, dtype=float)
    a, b, c = S[..., 0, 0], S[..., 1, 1], S[..., 2, 2]
    d = 0.5 * (S[..., 0, 1] + S[..., 1, 0])
    e = 0.5 * (S[..., 0, 2] + S[..., 2, 0])
    f = 0.5 * (S[..., 1, 2] + S[..., 2, 1])
    q = (a + b + c) / 3.0
    a, b, c = a - q, b - q, c - q
    p = np.sqrt((a * a + b * b + c * c + 2.0 * (d * d + e * e + f * f)) / 6.0)
    det = a * (b * c - f * f) - d * (d * c - f * e) + e * (d * f - b * e)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.clip(np.where(p > 0.0, 0.5 * det / (p * p * p), 0.0), -1.0, 1.0)
    return q + 2.0 * p * np.cos(np.arccos(r) / 3.0)


def precision_colors(s: Array, alpha: int = 255) -> NDArray[np.uint8]:
    """RGBA (N, 4) uint8: red at ``s = 0``, yellow at 1/2, green at 1 (grey where ``s`` is NaN)."""
    s = np.asarray(s, dtype=float)
    out = np.empty(s.shape + (4,), dtype=np.uint8)
    c = np.clip(np.nan_to_num(s, nan=0.5), 0.0, 1.0)
    r = np.where(c < 0.5, 1.0, 2.0 * (1.0 - c))
    g = np.where(c < 0.5, 2.0 * c, 1.0)
    out[..., 0] = np.round(230 * r)
    out[..., 1] = np.round(200 * g)
    out[..., 2] = 40
    out[..., 3] = alpha
    out[np.isnan(s)] = (128, 128, 128, alpha)
    return out


def project_ellipsoid(K: Array, T_camera_world: Array, center_w: Array, A_w: Array, n: int = 48) -> Array | None:
    """``n`` points (n, 2) [px] on the image outline of the ellipsoid ``(x - c)^T A^-1 (x - c) = 1``.

    ``K`` (3, 3) intrinsics, ``T_camera_world`` (4, 4) the world in the optical frame (z forward),
    ``center_w`` (3,) and ``A_w`` (3, 3) (world, m^2). None when the ellipsoid is not wholly in front
    of the camera (its outline is then not an ellipse). One case of :func:`project_ellipsoids`.
    """
    pts, ok = project_ellipsoids(K, np.asarray(T_camera_world, dtype=float)[None],
                                 np.asarray(center_w, dtype=float)[None], np.asarray(A_w, dtype=float)[None], n)
    return pts[0] if ok[0] else None


def project_ellipsoids(K: Array, T_camera_world: Array, center_w: Array, A_w: Array,
                       n: int = 48) -> tuple[Array, NDArray[np.bool_]]:
    """The outlines of ``M`` ellipsoids at once (module docstring, the dual quadric): ``(points, ok)``.

    ``T_camera_world`` (M, 4, 4), ``center_w`` (M, 3), ``A_w`` (M, 3, 3) (world, m^2), ``K`` (3, 3).
    ``points`` (M, n, 2) [px]; ``ok`` (M,) False where the ellipsoid is not wholly in front of the
    camera or its outline is degenerate (those points are NaN).
    """
    T = np.asarray(T_camera_world, dtype=float)
    c = np.asarray(center_w, dtype=float)
    A = np.asarray(A_w, dtype=float)
    m = len(T)
    out = np.full((m, n, 2), np.nan)
    R, t = T[:, :3, :3], T[:, :3, 3]
    c_cam = np.einsum("mij,mj->mi", R, c) + t
    A_zz = np.einsum("mj,mjk,mk->m", R[:, 2], A, R[:, 2])  # (R A R^T)[2, 2]
    with np.errstate(invalid="ignore"):
        ok = c_cam[:, 2] - np.sqrt(np.maximum(A_zz, 0.0)) > 0.0
    P = K @ np.concatenate([R, t[:, :, None]], axis=2)  # (M, 3, 4)
    Qd = np.empty((m, 4, 4))
    Qd[:, :3, :3] = A - c[:, :, None] * c[:, None, :]
    Qd[:, :3, 3] = Qd[:, 3, :3] = -c
    Qd[:, 3, 3] = -1.0
    Cd = P @ Qd @ np.swapaxes(P, 1, 2)
    ok &= np.isfinite(Cd).all(axis=(1, 2))
    if not ok.any():
        return out, ok
    idx = np.flatnonzero(ok)
    C, good = _solved(np.linalg.inv, Cd[idx])
    A2, b, c0 = C[:, :2, :2], C[:, :2, 2], C[:, 2, 2]
    u0, solved = _solved(np.linalg.solve, np.where(good[:, None, None], A2, np.eye(2)), b[:, :, None])
    u0 = -u0[:, :, 0]
    good &= solved
    kk = np.einsum("mi,mij,mj->m", u0, A2, u0) - c0
    good &= kk != 0.0
    S = np.where(good[:, None, None], 0.5 * (A2 + np.swapaxes(A2, 1, 2)) / np.where(good, kk, 1.0)[:, None, None],
                 np.eye(2))
    w, V = np.linalg.eigh(S)
    good &= (w > 0).all(axis=1)
    th = np.linspace(0.0, 2.0 * np.pi, n)
    circle = np.stack([np.cos(th), np.sin(th)], axis=1)
    g = np.flatnonzero(good)
    out[idx[g]] = u0[g, None, :] + (circle[None] / np.sqrt(w[g])[:, None, :]) @ np.swapaxes(V[g], 1, 2)
    ok[idx[~good]] = False
    return out, ok


def _solved(f, a: Array, *b: Array) -> tuple[Array, NDArray[np.bool_]]:
    """``f(a, *b)`` (``np.linalg.inv`` or ``solve``) of stacked matrices, and which were not singular.

    One call for all; if one is singular, each is done alone (a singular one gives NaN and False).
    """
    try:
        return f(a, *b), np.ones(len(a), dtype=bool)
    except np.linalg.LinAlgError:
        out, ok = [], np.ones(len(a), dtype=bool)
        for i in range(len(a)):
            try:
                out.append(f(a[i], *(x[i] for x in b)))
            except np.linalg.LinAlgError:
                ok[i] = False
                out.append(np.full(b[0].shape[1:] if b else a.shape[1:], np.nan))
        return np.stack(out), ok


def unit_cone_strips(n: int = 32) -> list[Array]:
    """Line strips of a cone with apex at the origin opening along -z, radius 1 at z = -1 (half-angle 45 deg).

    Scaled by ``(L tan a_x, L tan a_y, L)`` it is the cone of half-angles ``a_x, a_y`` and length ``L``.
    """
    th = np.linspace(0.0, 2.0 * np.pi, n)
    rim = np.stack([np.cos(th), np.sin(th), -np.ones_like(th)], axis=1)
    spokes = [np.array([[0.0, 0.0, 0.0], [np.cos(a), np.sin(a), -1.0]]) for a in np.arange(4) * np.pi / 2]
    return [rim, *spokes, np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0]])]
