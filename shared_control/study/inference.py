"""Statistical procedures on arrays: Holm's correction, the Wilson interval, the expanded percentile
bootstrap, the exact Wilcoxon signed-rank test with ties and the exact McNemar test.

Used by :mod:`shared_control.study.stats` (records to tables), which states the rules; each function
here is checked against scipy or a hand-worked example in ``tests/test_study_stats.py``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np

#: Fewest pairs for a test (below: ``p = None``).
MIN_PAIRS = 2
#: Fewest values for a bootstrap CI (below: ``None``): with 2-4 values the resampled statistic takes a
#: handful of values and its "interval" is the sample's range.
MIN_BOOT = 5
#: Most non-zero differences for the exact signed-rank p (above: normal approximation).
EXACT_MAX = 200


def holm(pvalues: Sequence[float | None]) -> list[float | None]:
    """Holm's step-down adjusted p-values (Holm 1979); ``None`` entries stay ``None`` and do not count.

    With the ``m`` p-values sorted ascending ``p_(1) <= ... <= p_(m)``:
    ``p~_(i) = min(1, max_{j <= i} (m - j + 1) p_(j))``.
    """
    present = [(i, p) for i, p in enumerate(pvalues) if p is not None]
    out: list[float | None] = [None] * len(pvalues)
    m = len(present)
    running = 0.0
    for rank, (i, p) in enumerate(sorted(present, key=lambda ip: ip[1])):
        running = max(running, min(1.0, (m - rank) * float(p)))
        out[i] = running
    return out


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float | None, float | None]:
    """Wilson score interval of a binomial proportion ``k / n`` (``(None, None)`` for ``n = 0``).

    ``(p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)``, ``z`` the normal quantile of
    ``1 - (1 - confidence)/2`` (Wilson 1927).
    """
    if n == 0:
        return None, None
    from scipy.stats import norm

    z = float(norm.ppf(0.5 + confidence / 2))
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z / den * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


@functools.lru_cache(maxsize=256)
def expanded_alpha(n: int, confidence: float) -> float:
    """Tail probability of the expanded percentile interval (Hesterberg 2015, "What teachers should know
    about the bootstrap", sec. 5): ``Phi(-sqrt(n/(n-1)) t_{n-1, 1-alpha/2})`` with ``alpha = 1 - confidence``.

    The plain percentile interval is too narrow for small ``n`` (it uses ``z`` for ``t`` and the
    ``(n-1)/n`` variance of the empirical distribution); expanding its levels corrects both.
    """
    from scipy.stats import norm, t

    return float(norm.sf(math.sqrt(n / (n - 1)) * t.ppf(0.5 + confidence / 2, n - 1)))


def bootstrap_ci(x: np.ndarray, stat: str, n_boot: int, confidence: float, rng: np.random.Generator,
                 strata: Sequence[str] | None = None) -> tuple[float | None, float | None]:
    """Expanded percentile bootstrap CI of ``mean`` or ``median`` of ``x`` (n,), ``None`` for n < :data:`MIN_BOOT`.

    ``n_boot`` resamples of ``x`` with replacement (one (n_boot, n) index draw), the statistic per resample,
    and its empirical quantiles at ``a`` and ``1 - a``, ``a`` = :func:`expanded_alpha` ``(n, confidence)``.
    ``strata`` (n,) labels (the operators of a pooled cell): each resample draws within each label as many
    values as it has (a stratified bootstrap: the operators are fixed by the design, not sampled); one label
    gives the plain draw.
    Coverage of the mean at 95 % measured over 1000 data sets: normal data 0.93 (n = 5), 0.95 (n = 10, 20,
    30); exponential (skewness 2) data 0.87 (n = 5), 0.90 (n = 10), 0.92 (n = 20), 0.93 (n = 30).
    """
    n = len(x)
    if n < MIN_BOOT:
        return None, None
    labels = np.zeros(n, dtype=np.int64) if strata is None else np.unique(np.asarray(strata), return_inverse=True)[1]
    parts = []
    for s in range(int(labels.max()) + 1):
        where = np.flatnonzero(labels == s)
        parts.append(where[rng.integers(0, len(where), size=(n_boot, len(where)))])
    res = x[np.concatenate(parts, axis=1)]
    b = res.mean(axis=1) if stat == "mean" else np.median(res, axis=1)
    a = expanded_alpha(n, confidence)
    lo, hi = np.quantile(b, [a, 1 - a])
    return float(lo), float(hi)


def signed_rank_exact_p(nz: np.ndarray) -> float:
    """Exact two-sided p of the signed-rank statistic of non-zero differences ``nz``, ties included.

    Under H0 each difference's sign is + or - with probability 1/2 independently, given the (average)
    ranks ``r_i`` of ``|nz|``; the null distribution of ``W+ = sum_{d_i > 0} r_i`` is built by convolution
    over the doubled ranks ``2 r_i`` (whole numbers, since average ranks are halves), and
    ``p = min(1, 2 min(P(W+ <= w), P(W+ >= w)))``. Equals ``scipy.stats.wilcoxon``'s exact p without ties
    and its exact permutation p with ties; costs O(n^3) (n = 200: ~8e6 operations).
    """
    from scipy.stats import rankdata

    r2 = np.rint(2 * rankdata(np.abs(nz))).astype(np.int64)
    prob = np.zeros(int(r2.sum()) + 1)
    prob[0] = 1.0
    for w in r2:
        new = 0.5 * prob
        new[w:] += 0.5 * prob[:-w]
        prob = new
    t = int(r2[nz > 0].sum())
    return float(min(1.0, 2.0 * min(prob[: t + 1].sum(), prob[t:].sum())))


def signed_rank(d: np.ndarray) -> tuple[float | None, float | None, float | None]:
    """``(W, p, r_rb)`` of the Wilcoxon signed-rank test on the paired differences ``d`` (module rules).

    ``W = min(W+, W-)`` over the non-zero differences (as scipy reports it); ``p`` exact
    (:func:`signed_rank_exact_p`) up to :data:`EXACT_MAX` non-zero differences, above that scipy's normal
    approximation with tie correction (``method="asymptotic"``).
    """
    if len(d) < MIN_PAIRS:
        return None, None, None
    nz = d[d != 0]
    if len(nz) == 0:
        return 0.0, 1.0, 0.0
    from scipy.stats import rankdata, wilcoxon

    r = rankdata(np.abs(nz))
    w_pos, w_neg = float(r[nz > 0].sum()), float(r[nz < 0].sum())
    p = signed_rank_exact_p(nz) if len(nz) <= EXACT_MAX else float(wilcoxon(nz, method="asymptotic").pvalue)
    return min(w_pos, w_neg), p, (w_pos - w_neg) / (w_pos + w_neg)


def mcnemar_exact(n_base_only: int, n_other_only: int) -> float:
    """Exact two-sided McNemar p: binomial test of ``n_other_only`` of the discordant pairs at p = 1/2."""
    n = n_base_only + n_other_only
    if n == 0:
        return 1.0
    from scipy.stats import binomtest

    return float(binomtest(n_other_only, n, 0.5).pvalue)
