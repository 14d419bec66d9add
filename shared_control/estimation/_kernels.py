"""Compiled tick of the estimator: the sources' ages and flags, covariance growth, first-order chain
compound, safeguarded precision.

The same maths as :func:`shared_control.estimation.estimator._compound_first_order` and
:meth:`ChainEstimator.precision`, and the bookkeeping of :meth:`ChainEstimator.tick` over the
sources' state rows (:mod:`.sources`), in one numba call that does the same number of operations
whatever the inputs. Compiled with ``cache=True`` on first use.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from shared_control.estimation.sources import EVENTS, NONE, NOT_FOUND, STAMP
from shared_control.uncertainty._kernels import fma


# The small products below replace numba's ``@`` (a BLAS call and a fresh array per product). They
# follow the FMA chains of the OpenBLAS kernels numpy's ``@`` reaches (dgemm: an FMA chain over k
# from the first product; for ``R^T p``, dgemv transposed: the same chain). OpenBLAS picks its
# kernels by CPU, so the results equal ``@`` bit for bit only where it picks those kernels
# (tests/test_vision.py checks it against ``@``).
@nb.njit(cache=True, nogil=True)
def mat_mul(A, B, out):  # pragma: no cover - compiled
    """``out = A @ B`` (n, m) @ (m, p), m >= 1; ``out`` must not alias ``A`` or ``B``."""
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            s = A[i, 0] * B[0, j]
            for k in range(1, A.shape[1]):
                s = fma(A[i, k], B[k, j], s)
            out[i, j] = s


@nb.njit(cache=True, nogil=True)
def mat_t_vec(A, x, out):  # pragma: no cover - compiled
    """``out = A^T @ x`` for A (m, n), x (m,); ``out`` must not alias ``x``."""
    for i in range(A.shape[1]):
        s = A[0, i] * x[0]
        for k in range(1, A.shape[0]):
            s = fma(A[k, i], x[k], s)
        out[i] = s

# Flag bits (sources.Flag), as plain ints for the compiled code
_MISSING, _STALE, _NOT_FOUND = 1, 2, 4


@nb.njit(cache=True, nogil=True)
def read_sources(state, max_age, now, ages, ages_out):  # pragma: no cover - compiled
    """The bookkeeping of one estimator tick over the sources' state rows ``state`` (L, STATE_WIDTH).

    Returns the flag bits: the event bits of every source (then cleared), ``MISSING`` when a source
    never had a valid pose, ``STALE`` when a source's age ``now - stamp`` exceeds ``max_age[k]``
    (-1: never stale), ``NOT_FOUND`` when a source with a pose reports not found. Writes each age to
    ``ages_out`` (L,) int64 (-1 when missing) and, for the sources with a pose, to ``ages`` (L,) float.
    """
    bits = 0
    for k in range(state.shape[0]):
        bits |= state[k, EVENTS]
        state[k, EVENTS] = 0
        if state[k, STAMP] == NONE:
            bits |= _MISSING
            ages_out[k] = -1
            continue
        age = now - state[k, STAMP]
        ages_out[k] = age
        ages[k] = age
        if max_age[k] >= 0 and age > max_age[k]:
            bits |= _STALE
        if state[k, NOT_FOUND] != 0:
            bits |= _NOT_FOUND
    return bits


@nb.njit(cache=True, nogil=True)
def tick_chain(Ts, covs, state, max_age, ages, ages_out, growth, floor, first, now, block, row):  # pragma: no cover - compiled
    """:func:`read_sources`, then, unless ``MISSING``, :func:`tick_first_order` into row ``row`` of
    ``block`` (n, 88): T (16 values, row-major), covariance (36), precision (36); returns the flag bits."""
    bits = read_sources(state, max_age, now, ages, ages_out)
    if bits & _MISSING:
        return bits
    w = block[row]
    tick_first_order(Ts, covs, ages, growth, floor, first, w[:16].reshape((4, 4)), w[16:52].reshape((6, 6)),
                     w[52:].reshape((6, 6)))
    return bits


@nb.njit(cache=True, nogil=True)
def tick_first_order(Ts, covs, ages, growth, floor, first, T_out, S_out, P_out):  # pragma: no cover - compiled
    """Links ``first..L-1`` of Ts (L, 4, 4), covs (L, 6, 6) grown by ``ages[k] * growth[k]``.

    Writes the chain's mean to T_out (4, 4), its covariance (object frame) to S_out (6, 6) and
    ``(S + floor)^-1`` to P_out (6, 6).
    """
    L = Ts.shape[0]
    M = np.eye(4)  # suffix product T_{k+1} ... T_{L-1}
    Mn = np.empty((4, 4))
    A = np.zeros((6, 6))
    G = np.empty((6, 6))
    AG = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            S_out[i, j] = 0.0
    for k in range(L - 1, first - 1, -1):
        for i in range(6):
            for j in range(6):
                G[i, j] = covs[k, i, j] + ages[k] * growth[k, i, j]
        # A = Ad(M^-1) = [[R^T, -R^T skew(p)], [0, R^T]]
        for i in range(3):
            for j in range(3):
                r = M[j, i]
                A[i, j] = r
                A[i + 3, j + 3] = r
                A[i + 3, j] = 0.0
        p0, p1, p2 = M[0, 3], M[1, 3], M[2, 3]
        for i in range(3):
            a0, a1, a2 = M[0, i], M[1, i], M[2, i]  # row i of R^T
            # row i of -R^T skew(p): -(a^T skew(p)) = -(p x a)^T ... (a^T skew(p))_j = (a x p)_j
            A[i, 3] = -(a1 * p2 - a2 * p1)
            A[i, 4] = -(a2 * p0 - a0 * p2)
            A[i, 5] = -(a0 * p1 - a1 * p0)
        for i in range(6):
            for j in range(6):
                s = 0.0
                for m in range(6):
                    s += A[i, m] * G[m, j]
                AG[i, j] = s
        for i in range(6):
            for j in range(6):
                s = 0.0
                for m in range(6):
                    s += AG[i, m] * A[j, m]
                S_out[i, j] += s
        # M <- T_k M
        mat_mul(Ts[k], M, Mn)
        M[:, :] = Mn
    for i in range(4):
        for j in range(4):
            T_out[i, j] = M[i, j]
    for i in range(6):
        for j in range(i + 1, 6):
            s = 0.5 * (S_out[i, j] + S_out[j, i])
            S_out[i, j] = s
            S_out[j, i] = s
    P = np.linalg.inv(S_out + floor)
    for i in range(6):
        for j in range(6):
            P_out[i, j] = 0.5 * (P[i, j] + P[j, i])
