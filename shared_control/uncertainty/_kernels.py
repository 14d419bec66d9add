"""Compiled (numba) kernels of chain compounding: the same maths as :mod:`.compound`, faster.

First order, one step ``S <- J S J^T + C``, ``J = Ad(T2^-1)``, uses the adjoint's block structure

    J = blockdiag(R^T, R^T) K,      K = [[I, M], [0, I]],      M = -skew(p)

so ``J S J^T`` is a shear ``Y = K S K^T`` (rows 0-2 += M rows 3-5, then columns 0-2 += columns 3-5
M^T; M is skew, so each product is a cross product) followed by ``R^T Y_ij R`` on the three
distinct 3x3 blocks (the result is symmetric, the fourth block is a transpose). Fourth order adds
Barfoot & Furgale's terms (see :func:`.compound.fourth_order_terms`) written out on 3x3 blocks.

Arrays are not validated here: :func:`.compound.compound_chain` validates and then calls these.
Compiled with ``cache=True``; :func:`warm_up` compiles every signature once (10-20 s the first
time on a loaded 2-core machine, then under a second from the cache).
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

_jit = nb.njit(cache=True, nogil=True, fastmath=False)
_jit_inline = nb.njit(cache=True, nogil=True, fastmath=False, inline="always")


@_jit
def _skew_mul_rows(S, p):
    """Rows 0-2 of S += M @ rows 3-5, M = -skew(p): row_r += -(p x col) over each column."""
    for c in range(6):
        a0 = S[3, c]
        a1 = S[4, c]
        a2 = S[5, c]
        # -skew(p) @ a = -(p x a) = a x p
        S[0, c] += a1 * p[2] - a2 * p[1]
        S[1, c] += a2 * p[0] - a0 * p[2]
        S[2, c] += a0 * p[1] - a1 * p[0]


@_jit
def _skew_mul_cols(S, p):
    """Columns 0-2 of S += columns 3-5 @ M^T, M = -skew(p) (the transpose of the row update)."""
    for r in range(6):
        a0 = S[r, 3]
        a1 = S[r, 4]
        a2 = S[r, 5]
        S[r, 0] += a1 * p[2] - a2 * p[1]
        S[r, 1] += a2 * p[0] - a0 * p[2]
        S[r, 2] += a0 * p[1] - a1 * p[0]


@_jit
def _rotate_blocks(Y, R, out, tmp):
    """``out = blockdiag(R^T, R^T) Y blockdiag(R, R)`` for symmetric Y (three blocks computed)."""
    for bi, bj in ((0, 0), (0, 3), (3, 3)):
        # tmp = Y_ij R
        for i in range(3):
            for j in range(3):
                tmp[i, j] = Y[bi + i, bj] * R[0, j] + Y[bi + i, bj + 1] * R[1, j] + Y[bi + i, bj + 2] * R[2, j]
        # out_ij = R^T tmp
        for i in range(3):
            for j in range(3):
                out[bi + i, bj + j] = R[0, i] * tmp[0, j] + R[1, i] * tmp[1, j] + R[2, i] * tmp[2, j]
    for i in range(3):
        for j in range(3):
            out[3 + j, i] = out[i, 3 + j]


@_jit
def _transport(S, R2, p2, out, tmp):
    """``out = Ad(T2^-1) S Ad(T2^-1)^T``; S is overwritten by the shear ``K S K^T``."""
    _skew_mul_rows(S, p2)
    _skew_mul_cols(S, p2)
    _rotate_blocks(S, R2, out, tmp)


@_jit
def _copy_pose(R_from, p_from, R, p):
    """``R, p = R_from, p_from`` (3, 3), (3,), in place."""
    for i in range(3):
        p[i] = p_from[i]
        for j in range(3):
            R[i, j] = R_from[i, j]


@_jit
def _write_pose(R, p, T_out):
    """``T_out`` (4, 4) = ``[[R, p], [0, 1]]``."""
    for i in range(3):
        for j in range(3):
            T_out[i, j] = R[i, j]
        T_out[i, 3] = p[i]
        T_out[3, i] = 0.0
    T_out[3, 3] = 1.0


@_jit
def _pose_step(R, p, R2, p2, Rn, pn):
    """``(Rn, pn) = (R R2, R p2 + p)``."""
    for i in range(3):
        for j in range(3):
            Rn[i, j] = R[i, 0] * R2[0, j] + R[i, 1] * R2[1, j] + R[i, 2] * R2[2, j]
        pn[i] = R[i, 0] * p2[0] + R[i, 1] * p2[1] + R[i, 2] * p2[2] + p[i]


# --------------------------------------------------------------------------------- fourth order
@_jit_inline
def _op1(M, out):
    t = M[0, 0] + M[1, 1] + M[2, 2]
    for i in range(3):
        for j in range(3):
            out[i, j] = M[i, j]
        out[i, i] -= t


@_jit_inline
def _mm(A, B, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@_jit
def _op2_add(M, N, out, w):
    """``out += <<M, N>> = <<M>><<N>> + <<N M>>``; ``w`` is (4, 3, 3) scratch."""
    _op1(M, w[0])
    _op1(N, w[1])
    _mm(w[0], w[1], w[2])
    _mm(N, M, w[3])
    t = w[3, 0, 0] + w[3, 1, 1] + w[3, 2, 2]
    for i in range(3):
        for j in range(3):
            out[i, j] += w[2, i, j] + w[3, i, j]
        out[i, i] -= t


@_jit
def _fourth_terms(S1, S2, out, w):
    """``out = S1 + S2 + (A1 S2 + S2 A1^T + A2 S1 + S1 A2^T)/12 + B/4`` (Barfoot & Furgale 2014, sec. III).

    All arrays C-contiguous; ``w`` is (20, 3, 3) scratch.
    """
    # copy the blocks into contiguous scratch, so every helper compiles for one layout only
    a_rr, a_rp, a_pr, a_pp = w[12], w[13], w[14], w[15]
    b_rr, b_rp, b_pr, b_pp = w[16], w[17], w[18], w[19]
    for i in range(3):
        for j in range(3):
            a_rr[i, j] = S1[i, j]
            a_rp[i, j] = S1[i, 3 + j]
            a_pr[i, j] = S1[3 + i, j]
            a_pp[i, j] = S1[3 + i, 3 + j]
            b_rr[i, j] = S2[i, j]
            b_rp[i, j] = S2[i, 3 + j]
            b_pr[i, j] = S2[3 + i, j]
            b_pp[i, j] = S2[3 + i, 3 + j]
    sc = w[:4]
    # B blocks
    B_rr = w[4]
    B_rp = w[5]
    B_pp = w[6]
    for i in range(3):
        for j in range(3):
            B_rr[i, j] = 0.0
            B_rp[i, j] = 0.0
            B_pp[i, j] = 0.0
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
@_jit
def _chain_into(Ts, covs, T_out, S_out, S, Y, tmp, w, R, p, Rn, pn, R2, p2):
    """Fourth-order compound of one chain (L, 4, 4)/(L, 6, 6) into T_out (4, 4), S_out (6, 6)."""
    L = Ts.shape[0]
    for i in range(3):
        p[i] = Ts[0, i, 3]
        for j in range(3):
            R[i, j] = Ts[0, i, j]
    for i in range(6):
        for j in range(6):
            S[i, j] = covs[0, i, j]
    for k in range(1, L):
        for i in range(3):
            p2[i] = Ts[k, i, 3]
            for j in range(3):
                R2[i, j] = Ts[k, i, j]
        _transport(S, R2, p2, Y, tmp)  # Y = S1 = Ad(T2^-1) S Ad(T2^-1)^T
        _fourth_terms(Y, covs[k], S, w)
        _pose_step(R, p, R2, p2, Rn, pn)
        _copy_pose(Rn, pn, R, p)
    _write_pose(R, p, T_out)
    for i in range(6):
        for j in range(6):
            S_out[i, j] = 0.5 * (S[i, j] + S[j, i])


@_jit
def _chains_fourth_order(Ts, covs, T_out, S_out):
    """Fourth-order compound of N chains (N, L, 4, 4)/(N, L, 6, 6) into (N, 4, 4), (N, 6, 6)."""
    S = np.empty((6, 6))
    Y = np.empty((6, 6))
    tmp = np.empty((3, 3))
    w = np.empty((20, 3, 3))
    R = np.empty((3, 3))
    p = np.empty(3)
    Rn = np.empty((3, 3))
    pn = np.empty(3)
    R2 = np.empty((3, 3))
    p2 = np.empty(3)
    for n in range(Ts.shape[0]):
        _chain_into(Ts[n], covs[n], T_out[n], S_out[n], S, Y, tmp, w, R, p, Rn, pn, R2, p2)


@nb.njit(cache=True, nogil=True, fastmath=True, inline="always")
def _rotate_block_flat(S, Ts, k, bi, bj, t, Y, upper_only):
    """``Y_ij = R^T S_ij R`` for the 3x3 block at (bi, bj), R = Ts[k, :3, :3]; upper triangle only if asked."""
    for i in range(3):
        for j in range(3):
            t[i, j] = S[bi + i, bj] * Ts[k, 0, j] + S[bi + i, bj + 1] * Ts[k, 1, j] + S[bi + i, bj + 2] * Ts[k, 2, j]
    for i in range(3):
        for j in range(i if upper_only else 0, 3):
            Y[bi + i, bj + j] = Ts[k, 0, i] * t[0, j] + Ts[k, 1, i] * t[1, j] + Ts[k, 2, i] * t[2, j]


@nb.njit(cache=True, nogil=True, inline="always")
def _first_order_chain(Ts, covs, first, T_out, S_out, S, Y, t, R, p, Rn, pn):
    """First-order compound of links ``first .. L-1`` of one chain Ts (L, 4, 4), covs (L, 6, 6)
    into T_out (4, 4), S_out (6, 6) (the last link's child frame); S, Y (6, 6), t, R, Rn (3, 3),
    p, pn (3,) are scratch.

    The hot loop of the batched benchmark, written out on flat indices (no array views) so that
    the 6x6 working matrix stays in L1 and LLVM unrolls the fixed 3- and 6-trip loops; only the
    upper triangle of the symmetric result is rotated, so the result is exactly symmetric.
    Inlined into its callers, it compiles with their flags: the batched kernel's ``fastmath`` lets
    it contract multiply-adds (round-off differs from numpy at the 1e-16 level; inputs are validated
    finite before they get here); :func:`first_order_into` keeps IEEE arithmetic.
    """
    for i in range(3):
        p[i] = Ts[first, i, 3]
        for j in range(3):
            R[i, j] = Ts[first, i, j]
    for i in range(6):
        for j in range(6):
            S[i, j] = covs[first, i, j]
    for k in range(first + 1, Ts.shape[0]):
        q0 = Ts[k, 0, 3]
        q1 = Ts[k, 1, 3]
        q2 = Ts[k, 2, 3]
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
        # rotate the three distinct blocks (rr, rp, pp): Y_ij = R^T S_ij R
        _rotate_block_flat(S, Ts, k, 0, 0, t, Y, True)
        _rotate_block_flat(S, Ts, k, 0, 3, t, Y, False)
        _rotate_block_flat(S, Ts, k, 3, 3, t, Y, True)
        # S = Y + C_k from Y's upper triangle, mirrored
        for i in range(6):
            for j in range(i, 6):
                v = Y[i, j] + covs[k, i, j]
                S[i, j] = v
                S[j, i] = v
        # pose: R <- R R2, p <- R q + p
        for i in range(3):
            for j in range(3):
                Rn[i, j] = R[i, 0] * Ts[k, 0, j] + R[i, 1] * Ts[k, 1, j] + R[i, 2] * Ts[k, 2, j]
            pn[i] = R[i, 0] * q0 + R[i, 1] * q1 + R[i, 2] * q2 + p[i]
        _copy_pose(Rn, pn, R, p)
    _write_pose(R, p, T_out)
    for i in range(6):
        for j in range(6):
            S_out[i, j] = S[i, j]


@nb.njit(cache=True, nogil=True)
def first_order_into(Ts, covs, first, T_out, S_out):
    """First-order compound ``T = Ts[first] ... Ts[L-1]``, ``S <- Ad(T_k^-1) S Ad(T_k^-1)^T + C_k``
    (thesis eq. 3.20-3.22), of one chain Ts (L, 4, 4), covs (L, 6, 6), into T_out (4, 4) and S_out
    (6, 6), the covariance in the last link's child frame. For compiled callers (the estimator's
    tick); not validated here (:func:`.compound.compound_chain` validates). Without ``fastmath``, so
    that a caller in another module gets the same result whether it was compiled in the process or
    loaded from numba's cache."""
    S = np.empty((6, 6))
    Y = np.empty((6, 6))
    t = np.empty((3, 3))
    R = np.empty((3, 3))
    p = np.empty(3)
    Rn = np.empty((3, 3))
    pn = np.empty(3)
    _first_order_chain(Ts, covs, first, T_out, S_out, S, Y, t, R, p, Rn, pn)


@nb.njit(cache=True, nogil=True, fastmath=True)
def _chains_first_order(Ts, covs, T_out, S_out):
    """First-order compound of N chains (N, L, 4, 4)/(N, L, 6, 6) into (N, 4, 4), (N, 6, 6)."""
    S = np.empty((6, 6))
    Y = np.empty((6, 6))
    t = np.empty((3, 3))
    R = np.empty((3, 3))
    p = np.empty(3)
    Rn = np.empty((3, 3))
    pn = np.empty(3)
    for n in range(Ts.shape[0]):
        _first_order_chain(Ts[n], covs[n], 0, T_out[n], S_out[n], S, Y, t, R, p, Rn, pn)


def _run(Ts: Array, covs: Array, method: str, T_out: Array, S_out: Array) -> None:
    if method == "fourth_order":
        _chains_fourth_order(Ts, covs, T_out, S_out)
    else:
        _chains_first_order(Ts, covs, T_out, S_out)


# ----------------------------------------------------------------------------- Monte-Carlo
@nb.njit(cache=True, nogil=True)
def _sample_products(Ts, F, z, linear, X_out):
    """``X_out[i] = prod_k Ts[k] D(F[k] z[k, i])``, D = exp(hat(.)) or I + hat(.).

    Ts (L, 4, 4), F (L, 6, 6), z (L, n, 6) standard normals, X_out (n, 4, 4). The SE(3) exponential
    is Rodrigues' formula with ``V = I + b K + c K^2`` for the translation, Taylor series below
    1e-2 rad exactly as :func:`.se3.exp`.
    """
    L = Ts.shape[0]
    n = z.shape[1]
    xi = np.empty(6)
    K = np.empty((3, 3))
    K2 = np.empty((3, 3))
    Rd = np.empty((3, 3))
    pd = np.empty(3)
    A = np.empty((3, 3))
    q = np.empty(3)
    R = np.empty((3, 3))
    p = np.empty(3)
    for i in range(n):
        for r in range(3):
            p[r] = 0.0
            for c in range(3):
                R[r, c] = 1.0 if r == c else 0.0
        for k in range(L):
            for r in range(6):
                acc = 0.0
                for c in range(6):
                    acc += F[k, r, c] * z[k, i, c]
                xi[r] = acc
            w0, w1, w2 = xi[3], xi[4], xi[5]
            K[0, 0] = 0.0
            K[0, 1] = -w2
            K[0, 2] = w1
            K[1, 0] = w2
            K[1, 1] = 0.0
            K[1, 2] = -w0
            K[2, 0] = -w1
            K[2, 1] = w0
            K[2, 2] = 0.0
            if linear:
                for r in range(3):
                    pd[r] = xi[r]
                    for c in range(3):
                        Rd[r, c] = K[r, c] + (1.0 if r == c else 0.0)
            else:
                t2 = w0 * w0 + w1 * w1 + w2 * w2
                t = np.sqrt(t2)
                if t < 1e-2:
                    a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
                    b = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
                    cc = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0
                else:
                    a = np.sin(t) / t
                    b = (1.0 - np.cos(t)) / t2
                    cc = (t - np.sin(t)) / (t2 * t)
                # K^2 = w w^T - |w|^2 I
                for r in range(3):
                    for c in range(3):
                        K2[r, c] = xi[3 + r] * xi[3 + c] - (t2 if r == c else 0.0)
                for r in range(3):
                    acc = 0.0
                    for c in range(3):
                        e = 1.0 if r == c else 0.0
                        Rd[r, c] = e + a * K[r, c] + b * K2[r, c]
                        acc += (e + b * K[r, c] + cc * K2[r, c]) * xi[c]
                    pd[r] = acc
            # A = R Ts[k]_R, q = R Ts[k]_p + p; then R = A Rd, p = A pd + q
            for r in range(3):
                acc = p[r]
                for c in range(3):
                    A[r, c] = R[r, 0] * Ts[k, 0, c] + R[r, 1] * Ts[k, 1, c] + R[r, 2] * Ts[k, 2, c]
                    acc += R[r, c] * Ts[k, c, 3]
                q[r] = acc
            for r in range(3):
                p[r] = A[r, 0] * pd[0] + A[r, 1] * pd[1] + A[r, 2] * pd[2] + q[r]
                for c in range(3):
                    R[r, c] = A[r, 0] * Rd[0, c] + A[r, 1] * Rd[1, c] + A[r, 2] * Rd[2, c]
        for r in range(3):
            for c in range(3):
                X_out[i, r, c] = R[r, c]
            X_out[i, r, 3] = p[r]
            X_out[i, 3, r] = 0.0
        X_out[i, 3, 3] = 1.0


def sample_products(Ts: Array, F: Array, z: Array, method: str = "exp") -> Array:
    """Final poses (n, 4, 4) of a sampled chain: Ts (L, 4, 4), factors F (L, 6, 6), z (L, n, 6)."""
    X = np.empty((z.shape[1], 4, 4))
    _sample_products(np.ascontiguousarray(Ts, dtype=np.float64), np.ascontiguousarray(F, dtype=np.float64),
                     np.ascontiguousarray(z, dtype=np.float64), method == "linear", X)
    return X


def chain(Ts: Array, covs: Array, method: str = "first_order") -> tuple[Array, Array]:
    """One chain: Ts (L, 4, 4), covs (L, 6, 6) -> (4, 4), (6, 6); see :mod:`.compound`."""
    T_out = np.empty((1, 4, 4))
    S_out = np.empty((1, 6, 6))
    _run(np.ascontiguousarray(Ts, dtype=np.float64)[None], np.ascontiguousarray(covs, dtype=np.float64)[None],
         method, T_out, S_out)
    return T_out[0], S_out[0]


def chain_batch(Ts: Array, covs: Array, method: str = "first_order") -> tuple[Array, Array]:
    """N chains: Ts (N, L, 4, 4), covs (N, L, 6, 6) -> (N, 4, 4), (N, 6, 6)."""
    Ts = np.ascontiguousarray(Ts, dtype=np.float64)
    covs = np.ascontiguousarray(covs, dtype=np.float64)
    T_out = np.empty((Ts.shape[0], 4, 4))
    S_out = np.empty((Ts.shape[0], 6, 6))
    _run(Ts, covs, method, T_out, S_out)
    return T_out, S_out


def pair(T1: Array, cov1: Array, T2: Array, cov2: Array, method: str = "first_order") -> tuple[Array, Array]:
    """Compound two poses (4, 4)/(6, 6): the chain of length 2."""
    Ts = np.empty((1, 2, 4, 4))
    Cs = np.empty((1, 2, 6, 6))
    Ts[0, 0] = T1
    Ts[0, 1] = T2
    Cs[0, 0] = cov1
    Cs[0, 1] = cov2
    T_out = np.empty((1, 4, 4))
    S_out = np.empty((1, 6, 6))
    _run(Ts, Cs, method, T_out, S_out)
    return T_out[0], S_out[0]


def warm_up() -> None:
    """Compile (or load from the cache) every kernel signature once."""
    Ts = np.tile(np.eye(4), (1, 2, 1, 1))
    Cs = np.tile(np.eye(6), (1, 2, 1, 1))
    for method in ("first_order", "fourth_order"):
        _run(Ts, Cs, method, np.empty((1, 4, 4)), np.empty((1, 6, 6)))
    for method in ("exp", "linear"):
        sample_products(Ts[0], Cs[0], np.zeros((2, 1, 6)), method)
