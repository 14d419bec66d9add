"""Compiled (numba) SE(3) maps and chain compounding: the one compiled body of each, for every kernel.

**SE(3) maps** (the formulas of :mod:`.se3` on small arrays, for the compiled per-tick paths of the
vision and the operator): :func:`mat_mul`, :func:`skew`, the rigid product :func:`rigid_mul` and inverse
:func:`rigid_inv`, a MuJoCo pose as a transform (:func:`pose_into`), the SE(3) exponential
:func:`exp_into` (Rodrigues, Taylor series below ``se3._SMALL`` as :func:`.se3.exp`).

**Compounding** (the maths of :mod:`.compound`). First order, one step ``S <- J S J^T + C``,
``J = Ad(T2^-1)``, uses the adjoint's block structure

    J = blockdiag(R^T, R^T) K,      K = [[I, M], [0, I]],      M = -skew(p)

so ``J S J^T`` is a shear ``Y = K S K^T`` (rows 0-2 += M rows 3-5, then columns 0-2 += columns 3-5
M^T; M is skew, so each product is a cross product) followed by ``R^T Y_ij R`` on the three
distinct 3x3 blocks (:func:`_transport`). Fourth order transports the same way, then adds Barfoot &
Furgale's terms (see :func:`.compound.fourth_order_terms`) written out on 3x3 blocks.

Arrays are not validated here: :func:`.compound.compound_chain` and
:func:`.montecarlo.sample_chain` validate and then call these. Compiled with ``cache=True``;
:func:`warm_up` compiles every signature once.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from shared_control.uncertainty.se3 import _SMALL as SMALL_ANGLE

Array = NDArray[np.float64]

_jit = nb.njit(cache=True, nogil=True)
_inline = nb.njit(cache=True, nogil=True, inline="always")


# ------------------------------------------------------------------------------------ SE(3) maps
@_jit
def mat_mul(A, B, out):  # pragma: no cover - compiled
    """``out = A @ B`` (n, m) @ (m, p), m >= 1, summed left to right; ``out`` must not alias ``A`` or ``B``."""
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            s = A[i, 0] * B[0, j]
            for k in range(1, A.shape[1]):
                s += A[i, k] * B[k, j]
            out[i, j] = s


@_inline
def mat3_mul(A, B, out):  # pragma: no cover - compiled
    """``out = A @ B`` for 3x3 matrices, summed left to right as :func:`mat_mul`; ``out`` must not alias."""
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@_inline
def mat3_vec(A, x, out):  # pragma: no cover - compiled
    """``out = A @ x`` for a 3x3 matrix and a 3-vector, summed left to right (``out`` must not alias ``x``)."""
    for i in range(3):
        out[i] = A[i, 0] * x[0] + A[i, 1] * x[1] + A[i, 2] * x[2]


@_inline
def skew(v0, v1, v2):  # pragma: no cover - compiled
    """``skew(v)``, ``skew(v) @ w == cross(v, w)`` (:func:`.se3.skew`), as rows of a nested tuple (nothing allocated)."""
    return ((0.0, -v2, v1), (v2, 0.0, -v0), (-v1, v0, 0.0))


@_inline
def rigid_mul(A, B, out):  # pragma: no cover - compiled
    """``out = A @ B`` for rigid transforms (4, 4) (last rows ``[0, 0, 0, 1]``, not read); ``out`` must not alias."""
    mat3_mul(A, B, out)
    for i in range(3):
        out[i, 3] = A[i, 0] * B[0, 3] + A[i, 1] * B[1, 3] + A[i, 2] * B[2, 3] + A[i, 3]
        out[3, i] = 0.0
    out[3, 3] = 1.0


@_jit
def rigid_inv(T, out):  # pragma: no cover - compiled
    """``out = T^-1 = [[R^T, -R^T p], [0, 1]]`` for a rigid transform T (4, 4); ``out`` must not alias."""
    for i in range(3):
        for j in range(3):
            out[i, j] = T[j, i]
        out[i, 3] = -(T[0, i] * T[0, 3] + T[1, i] * T[1, 3] + T[2, i] * T[2, 3])
        out[3, i] = 0.0
    out[3, 3] = 1.0


@_jit
def pose_into(p, R9, out):  # pragma: no cover - compiled
    """``out = [[R, p], [0, 1]]`` (4, 4) from a position (3,) and a row-major rotation (9,) (MuJoCo's xpos, xmat)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = R9[3 * i + j]
        out[i, 3] = p[i]
        out[3, i] = 0.0
    out[3, 3] = 1.0


@_inline
def exp_into(xi, E):  # pragma: no cover - compiled
    """``E = exp(hat(xi))`` (4, 4) for ``xi = [rho, phi]`` (6,), :func:`.se3.exp`'s formula::

        exp(xi) = [[I + a K + b K^2, (I + b K + c K^2) rho], [0, 1]],   K = skew(phi),  t = |phi|,
        a = sin t / t,  b = (1 - cos t) / t^2,  c = (t - sin t) / t^3   (series below SMALL_ANGLE)
    """
    x, y, z = xi[3], xi[4], xi[5]
    t2 = x * x + y * y + z * z
    t = math.sqrt(t2)
    if t < SMALL_ANGLE:
        a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
        b = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
        c = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0
    else:
        a = math.sin(t) / t
        b = (1.0 - math.cos(t)) / t2
        c = (t - math.sin(t)) / (t2 * t)
    # K = skew(phi) and K^2 = K @ K (its products summed left to right), as scalars: nothing allocated
    K = skew(x, y, z)
    K2 = ((-z * z - y * y, y * x, z * x), (x * y, -z * z - x * x, z * y), (x * z, y * z, -y * y - x * x))
    for i in range(3):
        s = 0.0
        for j in range(3):
            e = 1.0 if i == j else 0.0
            E[i, j] = e + a * K[i][j] + b * K2[i][j]
            s += (e + b * K[i][j] + c * K2[i][j]) * xi[j]
        E[i, 3] = s
        E[3, i] = 0.0
    E[3, 3] = 1.0


# ---------------------------------------------------------------------------------- first order
@_inline
def _rotate_block(S, Ts, k, bi, bj, t, Y, upper_only):  # pragma: no cover - compiled
    """``Y_ij = R^T S_ij R`` for the 3x3 block at (bi, bj), R = Ts[k, :3, :3]; upper triangle only if asked."""
    for i in range(3):
        for j in range(3):
            t[i, j] = S[bi + i, bj] * Ts[k, 0, j] + S[bi + i, bj + 1] * Ts[k, 1, j] + S[bi + i, bj + 2] * Ts[k, 2, j]
    for i in range(3):
        for j in range(i if upper_only else 0, 3):
            Y[bi + i, bj + j] = Ts[k, 0, i] * t[0, j] + Ts[k, 1, i] * t[1, j] + Ts[k, 2, i] * t[2, j]


@_inline
def _transport(S, Ts, k, Y, t):  # pragma: no cover - compiled
    """The upper triangle of ``Y = Ad(T^-1) S Ad(T^-1)^T``, T = Ts[k], for symmetric S (overwritten by its shear).

    Written on flat indices (no array views) so that the 6x6 working matrix stays in L1 and LLVM
    unrolls the fixed 3- and 6-trip loops.
    """
    q0, q1, q2 = Ts[k, 0, 3], Ts[k, 1, 3], Ts[k, 2, 3]
    # shear K S K^T, K = [[I, -skew(q)], [0, I]]: -skew(q) a = a x q
    for c in range(6):
        a0, a1, a2 = S[3, c], S[4, c], S[5, c]
        S[0, c] += a1 * q2 - a2 * q1
        S[1, c] += a2 * q0 - a0 * q2
        S[2, c] += a0 * q1 - a1 * q0
    for r in range(3):  # rows 3-5 would be the pr block, never read
        a0, a1, a2 = S[r, 3], S[r, 4], S[r, 5]
        S[r, 0] += a1 * q2 - a2 * q1
        S[r, 1] += a2 * q0 - a0 * q2
        S[r, 2] += a0 * q1 - a1 * q0
    # rotate the three distinct blocks (rr, rp, pp)
    _rotate_block(S, Ts, k, 0, 0, t, Y, True)
    _rotate_block(S, Ts, k, 0, 3, t, Y, False)
    _rotate_block(S, Ts, k, 3, 3, t, Y, True)


# --------------------------------------------------------------------------------- fourth order
@_inline
def _op1(M, out):  # pragma: no cover - compiled
    """``out = <<M>> = -tr(M) I + M`` (3, 3)."""
    t = M[0, 0] + M[1, 1] + M[2, 2]
    for i in range(3):
        for j in range(3):
            out[i, j] = M[i, j]
        out[i, i] -= t


@_jit
def _op2_add(M, N, out, w):  # pragma: no cover - compiled
    """``out += <<M, N>> = <<M>><<N>> + <<N M>>``; ``w`` is (4, 3, 3) scratch."""
    _op1(M, w[0])
    _op1(N, w[1])
    mat3_mul(w[0], w[1], w[2])
    mat3_mul(N, M, w[3])
    t = w[3, 0, 0] + w[3, 1, 1] + w[3, 2, 2]
    for i in range(3):
        for j in range(3):
            out[i, j] += w[2, i, j] + w[3, i, j]
        out[i, i] -= t


@_jit
def _fourth_terms(S1, S2, out, w):  # pragma: no cover - compiled
    """``out = S1 + S2 + (A1 S2 + S2 A1^T + A2 S1 + S1 A2^T)/12 + B/4`` (Barfoot & Furgale 2014, sec. III).

    All arrays C-contiguous; ``w`` is (20, 3, 3) scratch.
    """
    # the blocks in contiguous scratch, so every helper compiles for one layout only
    a_rr, a_rp, a_pr, a_pp, b_rr, b_rp, b_pr, b_pp = w[12], w[13], w[14], w[15], w[16], w[17], w[18], w[19]
    for i in range(3):
        for j in range(3):
            a_rr[i, j], a_rp[i, j], a_pr[i, j], a_pp[i, j] = S1[i, j], S1[i, 3 + j], S1[3 + i, j], S1[3 + i, 3 + j]
            b_rr[i, j], b_rp[i, j], b_pr[i, j], b_pp[i, j] = S2[i, j], S2[i, 3 + j], S2[3 + i, j], S2[3 + i, 3 + j]
    sc, B_rr, B_rp, B_pp = w[:4], w[4], w[5], w[6]
    for i in range(3):
        for j in range(3):
            B_rr[i, j], B_rp[i, j], B_pp[i, j] = 0.0, 0.0, 0.0
    _op2_add(a_pp, b_rr, B_rr, sc)
    _op2_add(a_pr, b_rp, B_rr, sc)
    _op2_add(a_rp, b_pr, B_rr, sc)
    _op2_add(a_rr, b_pp, B_rr, sc)
    _op2_add(a_pp, b_pr, B_rp, sc)
    _op2_add(a_pr, b_pp, B_rp, sc)
    _op2_add(a_pp, b_pp, B_pp, sc)
    # A blocks: A = [[D, E], [0, D]]
    D1, E1, D2, E2, sym = w[7], w[8], w[9], w[10], w[11]
    _op1(a_pp, D1)
    _op1(b_pp, D2)
    for i in range(3):
        for j in range(3):
            sym[i, j] = a_rp[i, j] + a_pr[i, j]
    _op1(sym, E1)
    for i in range(3):
        for j in range(3):
            sym[i, j] = b_rp[i, j] + b_pr[i, j]
    _op1(sym, E2)
    # P = A1 S2 + A2 S1 (6x6), then out = S1 + S2 + (P + P^T)/12 + B/4
    for i in range(6):
        for j in range(6):
            acc = 0.0
            if i < 3:
                for k in range(3):
                    acc += D1[i, k] * S2[k, j] + E1[i, k] * S2[3 + k, j]
                    acc += D2[i, k] * S1[k, j] + E2[i, k] * S1[3 + k, j]
            else:
                for k in range(3):
                    acc += D1[i - 3, k] * S2[3 + k, j] + D2[i - 3, k] * S1[3 + k, j]
            out[i, j] = acc
    for i in range(6):
        for j in range(i, 6):
            v = S1[i, j] + S2[i, j] + (out[i, j] + out[j, i]) / 12.0
            if i < 3 and j < 3:
                v += B_rr[i, j] / 4.0
            elif i < 3:
                v += B_rp[i, j - 3] / 4.0
            else:
                v += B_pp[i - 3, j - 3] / 4.0
            out[i, j] = v
    for i in range(6):
        for j in range(i):
            out[i, j] = out[j, i]


# ------------------------------------------------------------------------------------- chains
@_inline
def _chain(Ts, covs, first, fourth, T_out, S_out, S, Y, t, w, T, Tn):  # pragma: no cover - compiled
    """Compound links ``first .. L-1`` of one chain Ts (L, 4, 4), covs (L, 6, 6) into T_out (4, 4),
    S_out (6, 6) (the last link's child frame), first or (``fourth``) fourth order; S, Y (6, 6),
    t (3, 3), T, Tn (4, 4), w (20, 3, 3) are scratch. The result is exactly symmetric.

    Inlined into its callers, it compiles with their flags: the batched kernel's ``fastmath`` lets
    it contract multiply-adds (round-off differs from numpy at the 1e-16 level; inputs are validated
    finite before they get here); :func:`first_order_into` keeps IEEE arithmetic.
    """
    for i in range(4):
        for j in range(4):
            T[i, j] = Ts[first, i, j] if i < 3 else (1.0 if i == j else 0.0)
    for i in range(6):
        for j in range(6):
            S[i, j] = covs[first, i, j]
    for k in range(first + 1, Ts.shape[0]):
        _transport(S, Ts, k, Y, t)
        if fourth:  # S = S1 + S2 + the fourth-order terms, S1 = Y (mirrored), S2 = C_k
            for i in range(6):
                for j in range(i):
                    Y[i, j] = Y[j, i]
            _fourth_terms(Y, covs[k], S, w)
        else:  # S = Y + C_k from Y's upper triangle, mirrored
            for i in range(6):
                for j in range(i, 6):
                    v = Y[i, j] + covs[k, i, j]
                    S[i, j] = v
                    S[j, i] = v
        rigid_mul(T, Ts[k], Tn)  # pose: T <- T T_k
        T, Tn = Tn, T
    for i in range(6):
        for j in range(6):
            S_out[i, j] = S[i, j]
            if i < 4 and j < 4:
                T_out[i, j] = T[i, j]


@nb.njit(cache=True, nogil=True)
def first_order_into(Ts, covs, first, T_out, S_out):  # pragma: no cover - compiled
    """First-order compound ``T = Ts[first] ... Ts[L-1]``, ``S <- Ad(T_k^-1) S Ad(T_k^-1)^T + C_k``
    (thesis eq. 3.20-3.22), of one chain Ts (L, 4, 4), covs (L, 6, 6), into T_out (4, 4) and S_out
    (6, 6), the covariance in the last link's child frame. For compiled callers (the estimator's
    tick); not validated here (:func:`.compound.compound_chain` validates). Without ``fastmath``, so
    that a caller in another module gets the same result whether it was compiled in the process or
    loaded from numba's cache."""
    _chain(Ts, covs, first, False, T_out, S_out, np.empty((6, 6)), np.empty((6, 6)), np.empty((3, 3)),
           np.empty((1, 3, 3)), np.empty((4, 4)), np.empty((4, 4)))


@nb.njit(cache=True, nogil=True, fastmath=True)
def _chains(Ts, covs, fourth, T_out, S_out):  # pragma: no cover - compiled
    """N chains (N, L, 4, 4)/(N, L, 6, 6) into (N, 4, 4), (N, 6, 6); first or (``fourth``) fourth order."""
    S, Y, t, w = np.empty((6, 6)), np.empty((6, 6)), np.empty((3, 3)), np.empty((20, 3, 3))
    T, Tn = np.empty((4, 4)), np.empty((4, 4))
    for n in range(Ts.shape[0]):  # the method as a constant in each inlined copy: no branch in the loop
        if fourth:
            _chain(Ts[n], covs[n], 0, True, T_out[n], S_out[n], S, Y, t, w, T, Tn)
        else:
            _chain(Ts[n], covs[n], 0, False, T_out[n], S_out[n], S, Y, t, w, T, Tn)


def chain(Ts: Array, covs: Array, method: str = "first_order") -> tuple[Array, Array]:
    """One chain, Ts (L, 4, 4), covs (L, 6, 6) -> (4, 4), (6, 6), or N chains, (N, L, ...) ->
    (N, 4, 4), (N, 6, 6); ``method`` "first_order" or "fourth_order" (see :mod:`.compound`)."""
    Ts = np.ascontiguousarray(Ts, dtype=np.float64)
    covs = np.ascontiguousarray(covs, dtype=np.float64)
    one = Ts.ndim == 3
    if one:
        Ts, covs = Ts[None], covs[None]
    T_out, S_out = np.empty((Ts.shape[0], 4, 4)), np.empty((Ts.shape[0], 6, 6))
    _chains(Ts, covs, method == "fourth_order", T_out, S_out)
    return (T_out[0], S_out[0]) if one else (T_out, S_out)


# ----------------------------------------------------------------------------- Monte-Carlo
@_jit
def _sample_products(Ts, F, z, linear, X_out):  # pragma: no cover - compiled
    """``X_out[i] = prod_k Ts[k] D(F[k] z[k, i])``, D = :func:`exp_into` or ``I + hat(.)``.

    Ts (L, 4, 4), F (L, 6, 6), z (L, n, 6) standard normals, X_out (n, 4, 4).
    """
    xi, D, XT, I4 = np.empty(6), np.eye(4), np.empty((4, 4)), np.eye(4)
    for i in range(z.shape[1]):
        X = X_out[i]
        X[:, :] = I4
        for k in range(Ts.shape[0]):
            for r in range(6):
                acc = 0.0
                for c in range(6):
                    acc += F[k, r, c] * z[k, i, c]
                xi[r] = acc
            if linear:  # I + hat(xi)
                D[0, 1], D[0, 2], D[1, 2] = -xi[5], xi[4], -xi[3]
                D[1, 0], D[2, 0], D[2, 1] = xi[5], -xi[4], xi[3]
                D[0, 3], D[1, 3], D[2, 3] = xi[0], xi[1], xi[2]
            else:
                exp_into(xi, D)
            rigid_mul(X, Ts[k], XT)
            rigid_mul(XT, D, X)


def sample_products(Ts: Array, F: Array, z: Array, method: str = "exp") -> Array:
    """Final poses (n, 4, 4) of a sampled chain: Ts (L, 4, 4), factors F (L, 6, 6), z (L, n, 6)."""
    X = np.empty((z.shape[1], 4, 4))
    _sample_products(np.ascontiguousarray(Ts, dtype=np.float64), np.ascontiguousarray(F, dtype=np.float64),
                     np.ascontiguousarray(z, dtype=np.float64), method == "linear", X)
    return X


def warm_up() -> None:
    """Compile (or load from the cache) every kernel signature once."""
    Ts = np.tile(np.eye(4), (1, 2, 1, 1))
    Cs = np.tile(np.eye(6), (1, 2, 1, 1))
    for method in ("first_order", "fourth_order"):
        chain(Ts, Cs, method)
    for method in ("exp", "linear"):
        sample_products(Ts[0], Cs[0], np.zeros((2, 1, 6)), method)
