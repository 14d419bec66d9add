"""Compiled (numba) 1 kHz path of the guidance fixture; see :mod:`shared_control.guidance.fixture`.

Kernels in plain loops on the shared 3x3 maps (no LAPACK): the rate-limited blend of the scale matrix, the
fixture wrench, both as one tick on the field's record (``GUIDANCE``, for compiled loops), and the
covariance check of the ``precision`` target scale. The target scale itself
(:func:`precision_scale_unchecked`, the one implementation of
:func:`shared_control.guidance.gains.scale_matrix`'s ``precision`` mode) takes one eigen-decomposition
(LAPACK) of at most 6x6.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from shared_control.sim._kernels import is_rigid_transform, rotation_log
from shared_control.teleop._kernels import norm_scale
from shared_control.uncertainty._kernels import mat3_mul, mat3_vec, mat_mul

f8 = np.float64
#: GuidanceField's record: the reference ``T_ref`` = T_world_hole_est of the last valid estimate, the
#: scale in use ``S`` and its target ``S_tgt``, the parameters ``k^(1/2)``, ``d^(1/2)`` (per direction),
#: the force and torque limits [N, Nm], the last wrench's error ``err`` (hole frame [m, rad]), its
#: unsaturated hole-frame wrench ``w_hole`` and the world wrench ``w_world`` [N, Nm], whether a
#: reference exists, the blend's step per tick (Frobenius norm); the policy's target as :func:`take`
#: computes it (``mode``: one of ``TAKE_*``, ``w`` = 1 / tolerance, ``guided`` 1 on the guided
#: directions, ``gain`` the policy's gain scale) and the depth [m] of the last estimate taken.
GUIDANCE = np.dtype([
    ("T_ref", f8, (4, 4)), ("S", f8, (6, 6)), ("S_tgt", f8, (6, 6)), ("k_sqrt", f8, 6), ("d_sqrt", f8, 6),
    ("f_max", f8), ("t_max", f8), ("err", f8, 6), ("w_hole", f8, 6), ("w_world", f8, 6), ("has_ref", f8),
    ("step", f8), ("mode", np.int64), ("w", f8, 6), ("guided", np.int64, 6), ("gain", f8), ("depth", f8),
])

#: ``GUIDANCE.mode``: the target :func:`take` computes itself: none (always 0), ``precision`` (no
#: inflation), ``fixed`` (the gain on the guided directions); or left to
#: :func:`shared_control.guidance.policies.target_scale` (``TAKE_OTHER``: the reference anchored only).
TAKE_NONE, TAKE_PRECISION, TAKE_FIXED, TAKE_OTHER = 0, 1, 2, 3
#: :func:`take`'s results besides 0 (taken) and the covariance statuses 1-3 of :func:`covariance_status`:
#: a pose that is not a rigid transform (nothing written), the target left to Python (anchored).
TAKE_NOT_RIGID, TAKE_TARGET_LEFT = 4, 5


@njit(cache=True)
def take(g, T_wp, T_ph, C, valid, tol, psd_rtol, sym_rtol):  # pragma: no cover - compiled
    """A new estimate taken by the field's record ``g`` (``GuidanceField.take``, module
    :mod:`shared_control.guidance.fixture`): anchored in the world at the peg's pose of its tick,
    ``T_ref = T_world_peg T_peg_hole_est`` (``T_wp``, ``T_ph`` (4, 4)), at the depth
    ``s = z_ref . (p_peg - p_ref)`` [m], and the policy's target scale for the hole covariance ``C``
    (6, 6) there (``g.mode``: :func:`precision_scale_unchecked` times ``g.gain``, ``C`` first checked by
    :func:`covariance_status`; or ``g.gain`` on the guided directions). An invalid estimate (``valid``
    False) or ``TAKE_NONE`` sets the target to 0.

    Returns 0 (taken: ``S_tgt``, ``T_ref``, ``has_ref``, ``depth`` written), :data:`TAKE_NOT_RIGID`
    (a pose not rigid within ``tol``) or the covariance's status 1-3 (nothing written; the caller raises
    with the message of :func:`shared_control.checks.as_covariance`), or :data:`TAKE_TARGET_LEFT`
    (``TAKE_OTHER``: anchored, ``depth`` written, the target for the caller to write).
    """
    if not valid or g.mode == TAKE_NONE:
        g.S_tgt[:, :] = 0.0
        return 0
    if not (is_rigid_transform(T_wp, tol) and is_rigid_transform(T_ph, tol)):
        return TAKE_NOT_RIGID
    T = np.empty((4, 4))
    mat_mul(T_wp, T_ph, T)
    depth = 0.0
    for i in range(3):
        depth += T[i, 2] * (T_wp[i, 3] - T[i, 3])
    idx, S = np.flatnonzero(g.guided), g.S_tgt
    if g.mode == TAKE_PRECISION:
        status = covariance_status(C, psd_rtol, sym_rtol)
        if status:
            return status
        precision_scale_unchecked(C, depth, g.w, idx, S)
        S *= g.gain
    elif g.mode == TAKE_FIXED:
        S[:, :] = 0.0
        for i in idx:
            S[i, i] = g.gain
    g.T_ref[:, :] = T
    g.has_ref = 1.0
    g.depth = depth
    return TAKE_TARGET_LEFT if g.mode == TAKE_OTHER else 0


@njit(cache=True)
def take_on(gs, T_wp, T_ph, C, valid, tol, psd_rtol, sym_rtol):  # pragma: no cover - compiled
    """:func:`take` on the (1,) record array ``gs`` (an array passes to compiled code faster than a record)."""
    return take(gs[0], T_wp, T_ph, C, valid, tol, psd_rtol, sym_rtol)


@njit(cache=True)
def blend(S_cur, S_tgt, step):  # pragma: no cover - compiled
    """Move ``S_cur`` (6, 6) toward ``S_tgt`` by at most ``step`` in Frobenius norm; in place.

    Returns the Frobenius norm of the change made. Since the spectral norm is at most the
    Frobenius norm, the change is bounded by ``step`` in the PSD order too, and the result is a
    convex combination of the two (so it stays between 0 and I if both are).
    """
    n2 = 0.0
    for i in range(6):
        for j in range(6):
            d = S_tgt[i, j] - S_cur[i, j]
            n2 += d * d
    n = np.sqrt(n2)
    if n <= step:
        for i in range(6):
            for j in range(6):
                S_cur[i, j] = S_tgt[i, j]
        return n
    a = step / n
    for i in range(6):
        for j in range(6):
            S_cur[i, j] += a * (S_tgt[i, j] - S_cur[i, j])
    return step


@njit(cache=True)
def wrench(g, T_peg, twist, tol):  # pragma: no cover - compiled
    """The fixture wrench at the peg tip, on the field's record ``g`` (``GUIDANCE``).

    ``T_peg`` (4, 4) the peg tip in the world, ``twist`` (6,) ``[v, w]`` of the tip in the world.
    Writes ``g.err`` = ``[p, log R]`` of ``T_ref^-1 T_peg`` (hole frame), ``g.w_hole`` the unsaturated
    hole-frame wrench ``-(k^(1/2) o S (k^(1/2) o err) + d^(1/2) o S (d^(1/2) o v_hole))`` and
    ``g.w_world``, that wrench rotated into the world with force and torque norms clipped to
    ``f_max``, ``t_max``. Returns False (and writes nothing) unless ``T_peg`` is a rigid transform
    within ``tol`` (:func:`shared_control.sim._kernels.is_rigid_transform`) and ``twist`` is finite.
    """
    if not is_rigid_transform(T_peg, tol):
        return False
    for i in range(6):
        if not np.isfinite(twist[i]):
            return False
    T_ref, S, k_sqrt, d_sqrt, err, w_hole, w_world = g.T_ref, g.S, g.k_sqrt, g.d_sqrt, g.err, g.w_hole, g.w_world
    Rr, d, a, b = np.empty((3, 3)), np.empty(3), np.empty(6), np.empty(6)
    for i in range(3):
        d[i] = T_peg[i, 3] - T_ref[i, 3]
    mat3_vec(T_ref.T, d, err)  # T_ref^-1 T_peg: R_ref^T (p_peg - p_ref), R_ref^T R_peg
    mat3_mul(T_ref.T, T_peg, Rr)
    rotation_log(Rr, err[3:])
    _rotate6(T_ref.T, twist, b)  # the twist in the hole frame
    for i in range(6):
        a[i] = k_sqrt[i] * err[i]
        b[i] *= d_sqrt[i]
    for i in range(6):
        sa, sb = 0.0, 0.0
        for j in range(6):
            sa += S[i, j] * a[j]
            sb += S[i, j] * b[j]
        w_hole[i] = -(k_sqrt[i] * sa + d_sqrt[i] * sb)
    _rotate6(T_ref, w_hole, w_world)  # rotated into the world, force and torque clipped by norm
    fs, ts = norm_scale(w_hole, 0, g.f_max), norm_scale(w_hole, 3, g.t_max)
    for i in range(6):
        w_world[i] *= fs if i < 3 else ts
    return True


@njit(cache=True, inline="always")
def _rotate6(R, x, out):  # pragma: no cover - compiled
    """``out = [R x[:3], R x[3:]]`` (6,) for the rotation ``R`` (the top-left 3x3 block of its argument)."""
    mat3_vec(R, x, out)
    mat3_vec(R, x[3:], out[3:])


@njit(cache=True)
def covariance_status(C, psd_rtol, sym_rtol):  # pragma: no cover - compiled
    """0 if ``C`` (6, 6) is a covariance as :func:`shared_control.checks.as_covariance` accepts it (the
    same tests), else 1 non-finite, 2 asymmetric beyond ``sym_rtol`` of the largest entry, 3 the smallest
    eigenvalue of the symmetric part ``(C + C^T) / 2`` below ``-psd_rtol`` times it."""
    if not np.all(np.isfinite(C)):
        return 1
    scale = max(np.abs(C).max(), np.finfo(np.float64).tiny)
    if np.abs(C - C.T).max() > sym_rtol * scale:
        return 2
    return 3 if np.linalg.eigvalsh(0.5 * (C + C.T))[0] < -psd_rtol * scale else 0


@njit(cache=True)
def precision_scale_unchecked(C, depth, w, idx, S):  # pragma: no cover - compiled
    """The ``precision`` mode's scale ``S`` (6, 6) of a covariance ``C`` (6, 6) not checked here:
    the one implementation of :func:`shared_control.guidance.gains.scale_matrix`'s ``precision`` mode.

    ``S = (I + Z_g)^-1`` on the guided block ``idx`` (zeros elsewhere), ``Z = W A_s C A_s^T W``,
    ``W = diag(w)``, ``w = 1 / tolerance`` (6,), ``A_s = [[I, -skew([0, 0, s])], [0, I]]`` at
    ``depth`` s [m] (:func:`shared_control.guidance.gains.fixture_covariance`), evaluated in the
    eigenbasis ``Z_g = V diag(lambda) V^T`` as ``S = V diag(1 / (1 + max(lambda, 0))) V^T`` and
    written symmetric, so ``0 <= S <= I`` holds to round-off whatever the conditioning of ``Z_g``.
    """
    # Z = W A C A^T W, A = I + s (e0 e4^T - e1 e3^T)
    M = 0.5 * (C + C.T)
    M[0, :] += depth * M[4, :]  # rows: M <- A M
    M[1, :] -= depth * M[3, :]
    M[:, 0] += depth * M[:, 4]  # columns: M <- M A^T
    M[:, 1] -= depth * M[:, 3]
    n, wg = idx.shape[0], w[idx]
    S[:, :] = 0.0
    if n == 0:
        return
    lam, V = np.linalg.eigh(np.outer(wg, wg) * M[idx][:, idx])  # Z_g
    f = 1.0 / (1.0 + np.maximum(lam, 0.0))
    for a in range(n):
        for b in range(a, n):
            acc = 0.0
            for k in range(n):
                acc += V[a, k] * f[k] * V[b, k]
            S[idx[a], idx[b]] = acc
            S[idx[b], idx[a]] = acc


@njit(cache=True)
def tick(g, T_peg, twist, tol):  # pragma: no cover - compiled
    """One 1 kHz tick of the field on its record ``g``: the gains' step (:func:`blend`,
    ``GuidanceField.update`` after the estimate is taken), then the wrench (``GuidanceField.wrench``;
    zeros before the first valid estimate). Returns False, the gains stepped but no wrench written,
    when :func:`wrench` refuses ``T_peg`` or ``twist``."""
    blend(g.S, g.S_tgt, g.step)
    if g.has_ref == 0.0:
        g.w_hole[:] = 0.0
        g.w_world[:] = 0.0
        return True
    return wrench(g, T_peg, twist, tol)
