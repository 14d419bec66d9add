"""Compiled tick of the estimator: the sources' ages and flags, covariance growth, first-order chain
compound, safeguarded precision.

The bookkeeping of :meth:`ChainEstimator.tick` over the sources' state rows (:mod:`.sources`), the
first-order compound of :func:`shared_control.uncertainty._kernels.first_order_into` (the one
compiled first-order compound; thesis eq. 3.20-3.22) and the precision of
:meth:`ChainEstimator.precision`, in one numba call so a tick costs a few microseconds and the same
number of operations whatever the inputs. The result equals the numpy path's to round-off (relative
1e-12 of the covariance's largest entry; tests/test_estimator.py). Compiled with ``cache=True`` on
first use.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from shared_control.estimation.sources import EVENTS, NONE, NOT_FOUND, STAMP
from shared_control.uncertainty._kernels import first_order_into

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
    ``block`` (n, >= 88): T (16 values, row-major), covariance (36), precision (36); returns the flag bits."""
    bits = read_sources(state, max_age, now, ages, ages_out)
    if bits & _MISSING:
        return bits
    w = block[row]
    tick_first_order(Ts, covs, ages, growth, floor, first, w[:16].reshape((4, 4)), w[16:52].reshape((6, 6)),
                     w[52:88].reshape((6, 6)))
    return bits


@nb.njit(cache=True, nogil=True)
def tick_chain_grown(Ts, covs, state, max_age, ages, ages_out, growth, floor, first, now, grow, var_t, var_r, block,
                     row):  # pragma: no cover - compiled
    """:func:`tick_chain` into row ``row`` of ``block`` (n, 160), then, with ``grow``, the output's
    covariance grown by :func:`grown_into` (``var_t``, ``var_r``) and its precision into columns 88-123
    and 124-159; returns the flag bits."""
    bits = tick_chain(Ts, covs, state, max_age, ages, ages_out, growth, floor, first, now, block, row)
    if grow and not bits & _MISSING:
        w = block[row]
        grown_into(w[16:52].reshape((6, 6)), var_t, var_r, floor, w[88:124].reshape((6, 6)), w[124:].reshape((6, 6)))
    return bits


@nb.njit(cache=True, nogil=True)
def tick_first_order(Ts, covs, ages, growth, floor, first, T_out, S_out, P_out):  # pragma: no cover - compiled
    """Links ``first..L-1`` of Ts (L, 4, 4), covs (L, 6, 6) grown by ``ages[k] * growth[k]``.

    Writes the chain's mean to T_out (4, 4), its first-order covariance (object frame) to S_out
    (6, 6) and ``(S + floor)^-1`` (symmetrised) to P_out (6, 6).
    """
    G = np.empty(covs.shape)
    for k in range(first, Ts.shape[0]):
        for i in range(6):
            for j in range(6):
                G[k, i, j] = covs[k, i, j] + ages[k] * growth[k, i, j]
    first_order_into(Ts, G, first, T_out, S_out)
    precision_into(S_out, floor, P_out)


@nb.njit(cache=True, nogil=True)
def precision_into(S, floor, P_out):  # pragma: no cover - compiled
    """The safeguarded precision ``(S + floor)^-1`` of a covariance ``S`` (6, 6), symmetrised, into ``P_out``."""
    P = np.linalg.inv(S + floor)
    for i in range(6):
        for j in range(6):
            P_out[i, j] = 0.5 * (P[i, j] + P[j, i])


@nb.njit(cache=True, nogil=True)
def grown_into(S, var_t, var_r, floor, S_out, P_out):  # pragma: no cover - compiled
    """An output's covariance ``S`` (6, 6) grown by an isotropic allowance, ``S + diag(var_t I_3, var_r I_3)``
    ([m^2], [rad^2]), into ``S_out``, and its safeguarded precision (:func:`precision_into`) into ``P_out``."""
    for i in range(6):
        for j in range(6):
            S_out[i, j] = S[i, j]
    for i in range(3):
        S_out[i, i] += var_t
        S_out[3 + i, 3 + i] += var_r
    precision_into(S_out, floor, P_out)
