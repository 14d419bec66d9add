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

Arrays are not validated here: :func:`.compound.compound_chain` and :func:`.montecarlo.sample_chain`
validate and then call these (:func:`chains`, :func:`sample_products`). Compiled with
``cache=True``; :func:`warm_up` compiles every signature once.

**Flags.** Every kernel here computes in IEEE arithmetic (no ``fastmath``), and every kernel that
is not inlined states ``fastmath=False`` (``_jit``). numba compiles a kernel that does not state a
flag with the flags of the caller being compiled when it is first needed, then reuses that machine
code for every later caller in the process and saves it to the cache: a fast-math caller would
hand its flags to a callee it shares with the per-tick kernels, and a trial's result would depend
on what the process compiled before it. Inlined callees (``_inline``) become part of each caller
and take its flags: inline them only into IEEE callers.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from shared_control.sim._kernels import _cross
from shared_control.uncertainty.se3 import _SMALL as SMALL_ANGLE

_jit = nb.njit(cache=True, nogil=True, fastmath=False)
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
def _last_row(out):  # pragma: no cover - compiled
    """``out[3] = [0, 0, 0, 1]``, the last row of a rigid transform (4, 4)."""
    out[3, 0], out[3, 1], out[3, 2], out[3, 3] = 0.0, 0.0, 0.0, 1.0


@_inline
def rigid_mul(A, B, out):  # pragma: no cover - compiled
    """``out = A @ B`` for rigid transforms (4, 4) (last rows ``[0, 0, 0, 1]``, not read); ``out`` must not alias."""
    mat3_mul(A, B, out)
    for i in range(3):
        out[i, 3] = A[i, 0] * B[0, 3] + A[i, 1] * B[1, 3] + A[i, 2] * B[2, 3] + A[i, 3]
    _last_row(out)


@_jit
def rigid_inv(T, out):  # pragma: no cover - compiled
    """``out = T^-1 = [[R^T, -R^T p], [0, 1]]`` for a rigid transform T (4, 4); ``out`` must not alias."""
    for i in range(3):
        for j in range(3):
            out[i, j] = T[j, i]
        out[i, 3] = -(T[0, i] * T[0, 3] + T[1, i] * T[1, 3] + T[2, i] * T[2, 3])
    _last_row(out)


@_jit
def pose_into(p, R9, out):  # pragma: no cover - compiled
    """``out = [[R, p], [0, 1]]`` (4, 4) from a position (3,) and a row-major rotation (9,) (MuJoCo's xpos, xmat)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = R9[3 * i + j]
        out[i, 3] = p[i]
    _last_row(out)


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
    _last_row(E)


# ---------------------------------------------------------------------------------- first order
@_inline
def _copy(src, dst, n):  # pragma: no cover - compiled
    """``dst = src`` for (n, n) arrays, element by element (n a constant: the loops unroll)."""
    for i in range(n):
        for j in range(n):
            dst[i, j] = src[i, j]


@_inline
def _transport(S, Ts, k, Y):  # pragma: no cover - compiled
    """The upper triangle of ``Y = Ad(T^-1) S Ad(T^-1)^T``, T = Ts[k], for symmetric S (6, 6), which is
    overwritten by its shear; Y (6, 6) scratch, its pr block (never read) holding ``S_ij R`` meanwhile.

    Written on flat indices and fixed-size views, so that LLVM unrolls the fixed 3- and 6-trip loops.
    """
    q = Ts[k, :3, 3]
    for c in range(6):  # shear K S K^T, K = [[I, -skew(q)], [0, I]]: -skew(q) a = a x q
        d = _cross(S[3, c], S[4, c], S[5, c], q)
        for m in range(3):
            S[m, c] += d[m]
    for r in range(3):  # rows 3-5 would be the pr block, never read
        d = _cross(S[r, 3], S[r, 4], S[r, 5], q)
        for m in range(3):
            S[r, m] += d[m]
    R, t = Ts[k, :3, :3], Y[3:, :3]  # Y_ij = R^T S_ij R on the distinct blocks, S_ij R meanwhile in t
    mat3_mul(S[:3, :3], R, t)
    mat3_mul(R.T, t, Y[:3, :3])
    mat3_mul(S[:3, 3:], R, t)
    mat3_mul(R.T, t, Y[:3, 3:])
    mat3_mul(S[3:, 3:], R, t)
    mat3_mul(R.T, t, Y[3:, 3:])


# --------------------------------------------------------------------------------- fourth order
@_inline
def _tr(S, r, c):  # pragma: no cover - compiled
    """The trace of the 3x3 block of S at (r, c)."""
    return S[r, c] + S[r + 1, c + 1] + S[r + 2, c + 2]


@_inline
def _op2_add(S1, a0, a1, S2, b0, b1, out, r, c):  # pragma: no cover - compiled
    """``out[r:r+3, c:c+3] += <<M, N>> = <<M>><<N>> + <<N M>>``, ``<<M>> = M - tr(M) I``, for the blocks
    ``M = S1[a0:a0+3, a1:a1+3]``, ``N = S2[b0:b0+3, b1:b1+3]``; each product summed left to right."""
    tm, tn, t = _tr(S1, a0, a1), _tr(S2, b0, b1), 0.0
    for i in range(3):
        for j in range(3):
            mn, nm = 0.0, 0.0
            for k in range(3):
                mn += (S1[a0 + i, a1 + k] - (tm if i == k else 0.0)) * (S2[b0 + k, b1 + j] - (tn if k == j else 0.0))
                nm += S2[b0 + i, b1 + k] * S1[a0 + k, a1 + j]
            out[r + i, c + j] += mn + nm
            t += nm if i == j else 0.0
    for i in range(3):
        out[r + i, c + i] -= t


@_inline
def _a_into(S, A):  # pragma: no cover - compiled
    """``A = [[<<S_pp>>, <<S_rp + S_pr>>], [0, <<S_pp>>]]`` (6, 6) of a covariance S (6, 6)."""
    td, te = _tr(S, 3, 3), _tr(S, 0, 3) + _tr(S, 3, 0)
    for i in range(3):
        for j in range(3):
            A[i, j] = A[3 + i, 3 + j] = S[3 + i, 3 + j] - (td if i == j else 0.0)
            A[i, 3 + j] = S[i, 3 + j] + S[3 + i, j] - (te if i == j else 0.0)
            A[3 + i, j] = 0.0


@_jit
def _fourth_terms(S, C, W):  # pragma: no cover - compiled
    """The upper triangle of the terms ``(A1 S2 + S2 A1^T + A2 S1 + S1 A2^T)/12 + B/4`` into W[0], for
    S1 = S (its upper triangle given, mirrored here) and S2 = C (Barfoot & Furgale 2014, sec. III;
    :mod:`.compound`'s equations); all arrays C-contiguous, W (5, 6, 6) scratch.

    The distinct blocks of B at (r, c) (offsets 0 for r, 3 for p) are sums over pairs of blocks,
    ``<<S1[a0, a1], S2[b0, b1]>>`` over ``a0 + b0 = c + 3`` and ``a1 + b1 = r + 3``, p before r:
    four pairs for B_rr, two for B_rp, one for B_pp.
    """
    for i in range(6):
        for j in range(i):
            S[i, j] = S[j, i]
    P, Q, B, A1, A2 = W[0], W[1], W[2], W[3], W[4]
    _a_into(S, A1)
    _a_into(C, A2)
    mat_mul(A1, C, P)
    mat_mul(A2, S, Q)
    B[:, :] = 0.0
    for r, c in ((0, 0), (0, 3), (3, 3)):
        for a0 in range(3, c - 1, -3):
            for a1 in range(3, r - 1, -3):
                _op2_add(S, a0, a1, C, c + 3 - a0, r + 3 - a1, B, r, c)
    for i in range(6):
        for j in range(i, 6):
            P[i, j] = (P[i, j] + Q[i, j] + P[j, i] + Q[j, i]) / 12.0 + B[i, j] / 4.0


# ------------------------------------------------------------------------------------- chains
@_inline
def chain_into(Ts, covs, first, fourth, T_out, S_out, W, Tw):  # pragma: no cover - compiled
    """Compound links ``first .. L-1`` of one chain Ts (L, 4, 4), covs (L, 6, 6) into T_out (4, 4),
    S_out (6, 6) (the last link's child frame), first or (``fourth``) fourth order; W (6, 6, 6) (W[5]
    only for the first order) and Tw (4, 4) are scratch; T_out and S_out must not alias the inputs.
    The result is exactly symmetric. First order: ``T = Ts[first] ... Ts[L-1]``,
    ``S <- Ad(T_k^-1) S Ad(T_k^-1)^T + C_k`` (thesis eq. 3.20-3.22).

    The one compiled body of the compound, for :func:`chains` and compiled callers in other modules
    (the estimator's tick); not validated here (:func:`.compound.compound_chain` validates). Inlined
    into its callers, it compiles with their flags (IEEE: the module docstring's rule).
    """
    _copy(Ts[first], T_out, 4)
    _copy(covs[first], S_out, 6)
    for k in range(first + 1, Ts.shape[0]):
        _transport(S_out, Ts, k, W[5])
        if fourth:
            _fourth_terms(W[5], covs[k], W)
        for i in range(6):  # S <- Y + C_k (+ the fourth-order terms) from the upper triangle, mirrored
            for j in range(i, 6):
                S_out[i, j] = S_out[j, i] = W[5, i, j] + covs[k, i, j] + (W[0, i, j] if fourth else 0.0)
        rigid_mul(T_out, Ts[k], Tw)  # pose: T <- T T_k
        _copy(Tw, T_out, 4)


@_jit
def chains(Ts, covs, fourth, T_out, S_out):  # pragma: no cover - compiled
    """N chains Ts (N, L, 4, 4), covs (N, L, 6, 6), C-contiguous, into T_out (N, 4, 4), S_out (N, 6, 6);
    first or (``fourth``) fourth order (:func:`.compound.compiled_chain` calls it on any leading axes)."""
    W, Tw = np.empty((6, 6, 6)), np.empty((4, 4))
    for n in range(Ts.shape[0]):  # the method as a constant in each inlined copy: no branch in the loop
        if fourth:
            chain_into(Ts[n], covs[n], 0, True, T_out[n], S_out[n], W, Tw)
        else:
            chain_into(Ts[n], covs[n], 0, False, T_out[n], S_out[n], W, Tw)


# ----------------------------------------------------------------------------- Monte-Carlo
@_jit
def sample_products(Ts, xi, linear, X):  # pragma: no cover - compiled
    """``X[i] <- X[i] prod_k Ts[k] D(xi[k, i])`` in place, D = :func:`exp_into` or (``linear``) ``I + hat(.)``.

    Ts (L, 4, 4), xi (L, n, 6) the perturbations ``[rho, phi]`` of each link in each sample (the
    caller's ``F_k z_k,i``), X (n, 4, 4) (the start poses, identities for the chain's samples).
    """
    D, XT = np.eye(4), np.empty((4, 4))
    for i in range(xi.shape[1]):
        for k in range(Ts.shape[0]):
            x = xi[k, i]
            if linear:  # I + hat(x)
                D[0, 1], D[0, 2], D[1, 2] = -x[5], x[4], -x[3]
                D[1, 0], D[2, 0], D[2, 1] = x[5], -x[4], x[3]
                D[0, 3], D[1, 3], D[2, 3] = x[0], x[1], x[2]
            else:
                exp_into(x, D)
            rigid_mul(X[i], Ts[k], XT)
            rigid_mul(XT, D, X[i])


def warm_up() -> None:
    """Compile (or load from the cache) every kernel signature once."""
    Ts, Cs = np.tile(np.eye(4), (1, 2, 1, 1)), np.tile(np.eye(6), (1, 2, 1, 1))
    chains(Ts, Cs, True, np.empty((1, 4, 4)), np.empty((1, 6, 6)))
    sample_products(Ts[0], np.zeros((2, 1, 6)), False, np.tile(np.eye(4), (1, 1, 1)))
