"""Compiled tick of the estimator: the sources' ages and flags, covariance growth, first-order chain
compound, safeguarded precision.

The bookkeeping of :meth:`ChainEstimator.tick` over the sources' state rows (:mod:`.sources`), the
first-order compound of :func:`shared_control.uncertainty._kernels.chain_into` (the one
compiled compound; thesis eq. 3.20-3.22) and the precision of
:meth:`ChainEstimator.precision`, in one numba call so a tick costs a few microseconds and the same
number of operations whatever the inputs. The result equals the numpy path's to round-off (relative
1e-12 of the covariance's largest entry; tests/test_estimator.py). Compiled with ``cache=True`` on
first use.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from shared_control.estimation.sources import EVENTS, NONE, NOT_FOUND, STAMP
from shared_control.uncertainty._kernels import chain_into

# Flag bits (sources.Flag), as plain ints for the compiled code
_MISSING, _STALE, _NOT_FOUND = 1, 2, 4


@nb.njit(cache=True, nogil=True)
def read_sources(state, max_age, now, ages):  # pragma: no cover - compiled
    """The bookkeeping of one estimator tick over the sources' state rows ``state`` (L, STATE_WIDTH).

    Returns the flag bits: the event bits of every source (then cleared), ``MISSING`` when a source
    never had a valid pose, ``STALE`` when a source's age ``now - stamp`` exceeds ``max_age[k]``
    (-1: never stale), ``NOT_FOUND`` when a source with a pose reports not found. Writes each age to
    ``ages`` (L,) int64 (-1 when missing).
    """
    bits = 0
    for k in range(state.shape[0]):
        bits |= state[k, EVENTS]
        state[k, EVENTS] = 0
        if state[k, STAMP] == NONE:
            bits |= _MISSING
            ages[k] = -1
            continue
        ages[k] = now - state[k, STAMP]
        if max_age[k] >= 0 and ages[k] > max_age[k]:
            bits |= _STALE
        if state[k, NOT_FOUND] != 0:
            bits |= _NOT_FOUND
    return bits


@nb.njit(cache=True, nogil=True)
def tick_chain(Ts, covs, state, max_age, ages, growth, floor, first, now, grow, var_t, var_r, block,
               row):  # pragma: no cover - compiled
    """:func:`read_sources`, then, unless ``MISSING``, into row ``row`` of ``block`` (n, 160): the first-order
    compound of links ``first..L-1`` of Ts (L, 4, 4), covs (L, 6, 6) grown by ``ages[k] * growth[k]``
    (its mean T, 16 values row-major, then its covariance in the object frame, 36) and its precision
    ``(S + floor)^-1`` (:func:`precision_into`, 36); with ``grow``, the covariance grown by
    :func:`grown_into` (``var_t``, ``var_r``) and its precision into columns 88-123 and 124-159.
    Returns the flag bits."""
    bits = read_sources(state, max_age, now, ages)
    if not bits & _MISSING:
        G = np.empty(covs.shape)
        for k in range(first, Ts.shape[0]):
            for i in range(6):
                for j in range(6):
                    G[k, i, j] = covs[k, i, j] + ages[k] * growth[k, i, j]
        w = block[row]
        S = w[16:52].reshape((6, 6))
        chain_into(Ts, G, first, False, w[:16].reshape((4, 4)), S, np.empty((6, 6, 6)), np.empty((4, 4)))
        precision_into(S, floor, w[52:88].reshape((6, 6)))
        if grow:
            grown_into(S, var_t, var_r, floor, w[88:124].reshape((6, 6)), w[124:].reshape((6, 6)))
    return bits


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
    S_out[:, :] = S + np.diag(np.array([var_t, var_t, var_t, var_r, var_r, var_r]))
    precision_into(S_out, floor, P_out)
