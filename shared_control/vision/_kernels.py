"""Compiled vision maths: the hole's least-squares fit covariance, the camera error draw, the
visibility tests, and the per-tick paths of :class:`~shared_control.vision.perception.Perception`.

The fit covariance is the same maths as
:meth:`shared_control.models.object_pose.ObjectPoseModel.fit_covariance` with
:class:`~shared_control.vision.hole_model.HoleSurface` as its shape and
:meth:`~shared_control.models.camera.StereoParameters.sigma_lateral` / ``sigma_depth`` as the point
noise, without building the grid in numpy: each grid point (``HoleSurface.surface_grid``'s cell
centres at the spacing ``correlation_width * Px(z)``) is generated and tested for facing the camera;
the facing ones, with their noise variances, are added in grid order to ``H = sum A_i^T A_i`` and
``M = sum A_i^T R^T S_i R A_i`` (``A_i = [I, -skew(q_i)]``); ``Sigma_fit = H^-1 M H^-1``, one
compiled call per frame (about 420 facing points at 0.45 m); ``tests/test_vision.py`` checks it
against the model to round-off. The SE(3) maps are the shared ones of
:mod:`shared_control.uncertainty._kernels`. Compiled with ``cache=True`` on first use.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from shared_control.estimation.sources import COUNT0, LAST_STAMP, NOT_FOUND, SEQ, STAMP
from shared_control.uncertainty._kernels import exp_into, mat_mul, pose_into, rigid_inv, rigid_mul, skew


@nb.njit(cache=True, nogil=True, inline="always")
def _n_cells(lo, hi, s):  # pragma: no cover - compiled
    """The cell count of ``[lo, hi]`` at the spacing ``s`` (at least one)."""
    return max(1, int(np.round((hi - lo) / s)))


@nb.njit(cache=True, nogil=True, inline="always")
def _centre(lo, hi, n, a):  # pragma: no cover - compiled
    """The centre of cell ``a`` of ``n`` equal cells of ``[lo, hi]``."""
    return lo + (a + 0.5) * (hi - lo) / n


@nb.njit(cache=True, nogil=True, inline="always")
def _stereo_variances(z, sp):  # pragma: no cover - compiled
    """The lateral and depth variances [m^2] of a point at depth ``z`` [m] in the camera:
    :meth:`StereoParameters.sigma_lateral` / ``sigma_depth`` squared, with the defocus and Airy blur;
    ``sp = (pitch, focal_length, disparity_sigma, focus_distance, f_number, wavelength, baseline)``
    (an array, or a tuple: then a loop computes its point-independent factors once)."""
    pitch, f, sd, zf, fn, lam, b = sp[0], sp[1], sp[2], sp[3], sp[4], sp[5], sp[6]
    B = math.hypot(f / fn * abs(z - zf) / z * f / (zf - f), 2.44 * lam * fn) / pitch  # the blur in pixels
    lat = z * pitch / f * math.sqrt(sd * sd + B * B / 12.0)
    dep = z * z * sd * math.sqrt(1.0 + (0.5 * B) ** 2) / ((f / pitch) * b)
    return lat * lat, dep * dep


@nb.njit(cache=True, nogil=True, inline="always")
def _keep_if_facing(q, nrm, ut, cam, sin_graze, spt, pts, k):  # pragma: no cover - compiled
    """Model point ``q`` (a 3-tuple, object frame, outward normal ``nrm``) as row ``k`` of ``pts``
    (q, a, c) if it faces the camera ``cam`` (object frame) at more than the grazing limit, with ``a``
    its lateral variance and ``c`` = depth - lateral variance at its depth ``u . q + tz`` in the camera
    (``ut = (u, tz)``, row 2 of T_camera_object; ``spt`` the camera's parameters, :func:`_stereo_variances`);
    returns the next free row."""
    v0, v1, v2 = cam[0] - q[0], cam[1] - q[1], cam[2] - q[2]
    if (nrm[0] * v0 + nrm[1] * v1 + nrm[2] * v2) / math.sqrt(v0 * v0 + v1 * v1 + v2 * v2) <= sin_graze:
        return k
    a, b = _stereo_variances(ut[0] * q[0] + ut[1] * q[1] + ut[2] * q[2] + ut[3], spt)
    pts[k, 0], pts[k, 1], pts[k, 2], pts[k, 3], pts[k, 4] = q[0], q[1], q[2], a, b - a
    return k + 1


@nb.njit(cache=True, nogil=True)
def _facing_points(T, geom, sp, corr_width, sin_graze):  # pragma: no cover - compiled
    """The grid's facing points, in grid order (``HoleSurface.surface_grid``'s: the floor around the
    opening, then the walls at x = +w, -w, y = +w, -w), as rows (q, a, c) (see :func:`_keep_if_facing`)
    of a new (count, 5) array. The grid's spacing is ``correlation_width * Px(z)``: the floor's n x n
    cells of ``[-(w + t), w + t]^2``, each wall's nu x nz cells of ``[-w, w] x [c, H]``."""
    w, t, Hd, c = geom[0], geom[1], geom[2], geom[3]
    s = corr_width * T[2, 3] * sp[0] / sp[1]
    n, nu, nz = _n_cells(-(w + t), w + t, s), _n_cells(-w, w, s), _n_cells(c, Hd, s)
    pts = np.empty((n * n + 4 * nu * nz, 5))
    cam = -(T[0, :3] * T[0, 3] + T[1, :3] * T[1, 3] + T[2, :3] * T[2, 3])  # the camera in the object frame: -R^T p
    ut, spt = (T[2, 0], T[2, 1], T[2, 2], T[2, 3]), (sp[0], sp[1], sp[2], sp[3], sp[4], sp[5], sp[6])
    k = 0
    for a in range(n):
        x = _centre(-(w + t), w + t, n, a)
        for b in range(n):
            y = _centre(-(w + t), w + t, n, b)
            if max(abs(x), abs(y)) >= w + c:
                k = _keep_if_facing((x, y, 0.0), (0.0, 0.0, -1.0), ut, cam, sin_graze, spt, pts, k)
    for axis in range(2):
        for sign in (1.0, -1.0):
            for a in range(nu):
                u = _centre(-w, w, nu, a)
                for b in range(nz):
                    zz = _centre(c, Hd, nz, b)
                    q = (sign * w, u, zz) if axis == 0 else (u, sign * w, zz)
                    nrm = (-sign, 0.0, 0.0) if axis == 0 else (0.0, -sign, 0.0)
                    k = _keep_if_facing(q, nrm, ut, cam, sin_graze, spt, pts, k)
    return pts[:k]


@nb.njit(cache=True, nogil=True, inline="always")
def _normal_matrix(sa, sc, tr, AQQ, CWW, u, out):  # pragma: no cover - compiled
    """``out = sum_i A_i^T S_i A_i`` (6, 6) for ``S_i = a_i I + c_i u u^T``, ``A_i = [I, -skew(q_i)]``,
    from the sums ``sa = (sum a, sum a q)``, ``sc = (sum c, sum c q)``, ``tr = sum a |q|^2``,
    ``AQQ = sum a q q^T`` and ``CWW = sum c w w^T`` (:func:`hole_fit_covariance`):
    ``[[sum S, -P], [P^T, tr I - AQQ + CWW]]`` with ``P = sum S skew(q) = skew(sum a q) + u u^T skew(sum c q)``."""
    AQ, CQ = skew(sa[1], sa[2], sa[3]), skew(sc[1], sc[2], sc[3])
    for i in range(3):
        for j in range(3):
            d = 1.0 if i == j else 0.0
            out[i, j] = d * sa[0] + sc[0] * (u[i] * u[j])
            out[3 + i, 3 + j] = d * tr - AQQ[i, j] + CWW[i, j]
            p = AQ[i][j] + ((u[i] * u[0]) * CQ[0][j] + (u[i] * u[1]) * CQ[1][j] + (u[i] * u[2]) * CQ[2][j])
            out[i, 3 + j] = out[3 + j, i] = -p


#: ``|H|_F |H^-1|_F`` below which ``cond_2(H) > 1e12`` cannot hold, even as SVD computes it: ten
#: times below the limit, far more than the round-off of either (``|H|_F |H^-1|_F >= cond_2``).
COND_SURELY_BELOW = 1e11


@nb.njit(cache=True, nogil=True)
def _ill_conditioned(H, Hi):  # pragma: no cover - compiled
    """``np.linalg.cond(H) > 1e12`` for the symmetric H (6, 6), with ``H^-1`` into ``Hi`` when not.

    The inverse is needed anyway; when ``|H|_F |H^-1|_F <= COND_SURELY_BELOW`` (every measurable
    frame, cond ~1e4) the answer is no without the SVD; otherwise, or when H is singular, the SVD
    decides, as ``np.linalg.cond`` does.
    """
    try:
        Hi[:, :] = np.linalg.inv(H)
    except Exception:  # singular: cond is inf
        return True
    return math.sqrt(np.sum(H * H)) * math.sqrt(np.sum(Hi * Hi)) > COND_SURELY_BELOW and np.linalg.cond(H) > 1e12


@nb.njit(cache=True, nogil=True)
def hole_fit_covariance(T, geom, sp, corr_width, sin_graze, out):  # pragma: no cover - compiled
    """``Sigma_fit`` (6, 6) of the hole at ``T`` = T_camera_hole (4, 4) into ``out``; returns the point count.

    geom = (w, t, H, c) of the hole [m]; sp = (pitch, focal_length, disparity_sigma,
    focus_distance, f_number, wavelength, baseline). Returns -1 when H is ill-conditioned (cond > 1e12).

    The facing points (:func:`_facing_points`) with their noise variances are summed in grid order.
    The point noise in object axes is ``S = R^T diag(a, a, b) R = a I + c u u^T`` (``a`` the lateral
    variance, ``c = b - a``, ``u`` the line of sight in the object frame, row 2 of R), so with
    ``A = [I, -Q]``, ``Q = skew(q)``: ``A^T A = [[I, -Q], [Q, Q^T Q]]`` and
    ``A^T S A = [[S, -S Q], [Q S, Q^T S Q]]`` with ``Q^T S Q = a (|q|^2 I - q q^T) + c w w^T``,
    ``w = Q^T u = u x q``: ``H`` and ``M`` from a few sums over the points (:func:`_normal_matrix`),
    instead of two 6x6 products per point.
    """
    pts = _facing_points(T, geom, sp, corr_width, sin_graze)
    count, u = pts.shape[0], (T[2, 0], T[2, 1], T[2, 2])
    # the sums (g, g q) into the rows of s and g x x^T into the blocks of S2 for the weights g = (1, a, c)
    # and x = (q, q, w), w = u x q; row and block 3 stay zero
    s, S2, saq2 = np.zeros((4, 4)), np.zeros((4, 3, 3)), 0.0  # saq2 = sum a |q|^2
    for p in range(count):
        q, g = (pts[p, 0], pts[p, 1], pts[p, 2]), (1.0, pts[p, 3], pts[p, 4])
        x = (q, q, (u[1] * q[2] - u[2] * q[1], u[2] * q[0] - u[0] * q[2], u[0] * q[1] - u[1] * q[0]))
        for k in range(3):
            s[k, 0] += g[k]
            for i in range(3):
                s[k, 1 + i] += g[k] * q[i]
                for j in range(3):  # g = 1 for k = 0: the product (1 q_i) q_j is q_i q_j exactly
                    S2[k, i, j] += g[k] * x[k][i] * x[k][j]
        saq2 += g[1] * (q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
    H, M, Hi = np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 6))
    _normal_matrix(s[0], s[3], S2[0, 0, 0] + S2[0, 1, 1] + S2[0, 2, 2], S2[0], S2[3], u, H)  # S = I
    _normal_matrix(s[1], s[2], saq2, S2[1], S2[2], u, M)
    if count < 3 or _ill_conditioned(H, Hi):
        out[:, :] = 0.0
        return -1 if count >= 3 else count
    HM, C = np.empty((6, 6)), np.empty((6, 6))
    mat_mul(Hi, M, HM)
    mat_mul(HM, Hi, C)
    out[:, :] = 0.5 * (C + C.T)
    return count


@nb.njit(cache=True, nogil=True)
def stereo_position_covariance(T, sp, out):  # pragma: no cover - compiled
    """``R^T diag(s_lat^2, s_lat^2, s_depth^2) R`` into ``out[:3, :3]`` (rest zero) at ``z = T[2, 3]``.

    :meth:`shared_control.models.camera.CameraModel.pose` for ``method="stereo"``: the object's
    translational covariance rotated from camera axes into the object frame.
    """
    a, b = _stereo_variances(T[2, 3], sp)
    out[:, :] = 0.0
    for i in range(3):
        for j in range(i, 3):  # symmetric by construction (bit for bit)
            out[i, j] = out[j, i] = T[0, i] * a * T[0, j] + T[1, i] * a * T[1, j] + T[2, i] * b * T[2, j]


@nb.njit(cache=True, nogil=True)
def perturb(T, cov, z, out):  # pragma: no cover - compiled
    """``out = T exp(hat(-xi))`` with ``xi = V sqrt(max(w, 0)) z`` (``cov = V diag(w) V^T``): a measurement
    whose truth is ``out exp(hat(xi))``, ``xi ~ N(0, cov)`` for ``z ~ N(0, I_6)``. Returns nothing."""
    w, V = np.linalg.eigh(cov)
    xi, E = np.zeros(6), np.empty((4, 4))
    for k in range(6):
        s = math.sqrt(max(w[k], 0.0)) * z[k]
        for i in range(6):
            xi[i] -= V[i, k] * s  # the negative of the error
    exp_into(xi, E)
    rigid_mul(T, E, out)


@nb.njit(cache=True, nogil=True)
def visibility_candidates(P, Nrm, T_wc, sin_graze, tan_x, tan_y, rays, idx, r):  # pragma: no cover - compiled
    """Tests 1 and 2 of :mod:`shared_control.vision.visibility` for points P (N, 3), normals Nrm (N, 3)
    from the optical frame ``T_wc`` (4, 4): writes the candidates' rays ``p - c`` into rays[:k], their
    indices into idx[:k] and every point's distance into r; returns k."""
    c0, c1, c2 = T_wc[0, 3], T_wc[1, 3], T_wc[2, 3]
    k = 0
    for i in range(P.shape[0]):
        v0, v1, v2 = P[i, 0] - c0, P[i, 1] - c1, P[i, 2] - c2
        r[i] = ri = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        if Nrm[i, 0] * v0 + Nrm[i, 1] * v1 + Nrm[i, 2] * v2 >= -sin_graze * ri:
            continue  # faces away or is seen below the grazing limit
        x = T_wc[0, 0] * v0 + T_wc[1, 0] * v1 + T_wc[2, 0] * v2  # R^T v
        y = T_wc[0, 1] * v0 + T_wc[1, 1] * v1 + T_wc[2, 1] * v2
        z = T_wc[0, 2] * v0 + T_wc[1, 2] * v1 + T_wc[2, 2] * v2
        if z <= 0.0 or abs(x) > tan_x * z or abs(y) > tan_y * z:
            continue
        rays[k, 0], rays[k, 1], rays[k, 2] = v0, v1, v2
        idx[k] = i
        k += 1
    return k


@nb.njit(cache=True, nogil=True)
def visibility_count(dist, idx, r, k, tol, seen):  # pragma: no cover - compiled
    """Test 3: a candidate is seen when its ray hits nothing (-1) or no nearer than ``|c - p| - tol``
    (``dist`` in units of the ray ``p - c``). Fills ``seen`` (N,) and returns the count."""
    seen[:] = False
    n = 0
    for j in range(k):
        i, d = idx[j], dist[j]
        if d < 0.0 or d * r[i] >= r[i] - tol:
            seen[i] = True
            n += 1
    return n


@nb.njit(cache=True, nogil=True)
def site_link(pos, xmat, invert, E_left, T_right, out):  # pragma: no cover - compiled
    """``out = E_left S T_right``, or ``E_left S^-1 T_right`` when ``invert``, with the MuJoCo site pose
    ``S = [[R, p], [0, 1]]``, ``R = xmat`` (9,) row-major, ``p = pos`` (3,): a chain link from a site
    (arm 1's reported flange; arm 2's, inverted)."""
    S, Si, ES = np.empty((4, 4)), np.empty((4, 4)), np.empty((4, 4))
    pose_into(pos, xmat, S)
    if invert:
        rigid_inv(S, Si)
        S = Si
    rigid_mul(E_left, S, ES)
    rigid_mul(ES, T_right, out)


# ---------------------------------------------------------------- fused per-tick paths of Perception


@nb.njit(cache=True, nogil=True)
def mark_delivered(state, tick, seq):  # pragma: no cover - compiled
    """A source's state row after an accepted valid delivery (``Source.publish``'s bookkeeping)."""
    state[STAMP], state[LAST_STAMP], state[SEQ], state[NOT_FOUND] = tick, tick, seq, 0
    state[COUNT0] += 1  # "accepted"


@nb.njit(cache=True, nogil=True)
def deliver_robot_link(pos, xmat, invert, E_left, T_right, cov, T_src, cov_src, state, tick,
                       seq):  # pragma: no cover - compiled
    """:func:`site_link` into the source's ``T_src``, ``cov`` into ``cov_src``, the row marked."""
    site_link(pos, xmat, invert, E_left, T_right, T_src)
    cov_src[:, :] = cov
    mark_delivered(state, tick, seq)


@nb.njit(cache=True, nogil=True)
def camera_poses(cam_xpos, cam_xmat, flip, T_world_hole, T_wc, T_ch):  # pragma: no cover - compiled
    """``T_wc`` = the optical frame (MuJoCo's camera frame times ``flip``, World.T_world_camera_true)
    and ``T_ch = T_wc^-1 T_world_hole`` (the true hole in the camera)."""
    Rc, Ti = np.empty((3, 3)), np.empty((4, 4))
    mat_mul(cam_xmat.reshape(3, 3), flip, Rc)
    T_wc[:3, :3], T_wc[:3, 3], T_wc[3, :3], T_wc[3, 3] = Rc, cam_xpos, 0.0, 1.0
    rigid_inv(T_wc, Ti)
    rigid_mul(Ti, T_world_hole, T_ch)


@nb.njit(cache=True, nogil=True)
def deliver_camera_frame(T_ch, cov, stereo, include_fit, geom, sp, corr_width, sin_graze, fit, factor, z,
                         cam_T, cam_cov, cam_state, f1_pos, f1_xmat, T_base1_world, E1, cov_r1, r1_T, r1_cov,
                         r1_state, tick, seq):  # pragma: no cover - compiled
    """A found frame's covariance, measurement and deliveries; returns the fit's point count.

    ``cov`` (6, 6) scratch: the stereo position covariance (``stereo``; else the caller filled it)
    plus the fit covariance (``include_fit``, into ``fit``), times ``factor`` = ``G_s(S)`` times the
    camera scale. With the fit and fewer than 3 points (or -1, ill-conditioned) nothing is delivered.
    Otherwise the camera source gets ``perturb(T_ch, cov, z)`` and ``cov``, and arm 1's source its
    reported pose at this tick, ``T_base1_world T_world_flange1 E1``, and ``cov_r1``; both rows marked.
    """
    if stereo:
        stereo_position_covariance(T_ch, sp, cov)
    n = 3
    if include_fit:
        n = hole_fit_covariance(T_ch, geom, sp, corr_width, sin_graze, fit)
        if n < 3:
            return n
        cov += fit
    cov *= factor
    perturb(T_ch, cov, z, cam_T)
    cam_cov[:, :] = cov
    mark_delivered(cam_state, tick, seq)
    deliver_robot_link(f1_pos, f1_xmat, False, T_base1_world, E1, cov_r1, r1_T, r1_cov, r1_state, tick, seq)
    return n


@nb.njit(cache=True, nogil=True)
def track_motion(pos1, mat1, pos2, mat2, prev_p, prev_R, moved):  # pragma: no cover - compiled
    """Both flanges' motion since the last call added to ``moved`` (2,): ``|dp_1| + |dp_2|`` [m] and
    ``angle(dR_1) + angle(dR_2)`` [rad], the angle from ``||R_prev - R||_F = 2 sqrt(2) sin(theta / 2)``
    (exact near ``theta = 0``); ``pos*`` (3,), ``mat*`` (9,) the sites' MjData rows; ``prev_p`` (2, 3)
    and ``prev_R`` (2, 9) the poses of the last call, then these."""
    dist = 0.0
    for f, (pos, mat) in enumerate(((pos1, mat1), (pos2, mat2))):
        dist += math.sqrt(np.sum((prev_p[f] - pos) ** 2))
        ff = np.sum((prev_R[f] - mat) ** 2)
        moved[1] += 2.0 * math.asin(min(1.0, math.sqrt(ff) / (2.0 * math.sqrt(2.0))))
        prev_p[f], prev_R[f] = pos, mat
    moved[0] += dist
