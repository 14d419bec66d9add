"""Monte-Carlo validation of chain compounding: sample the chain, estimate its moments, score a prediction.

Each link k of a chain is a mean pose ``T_k`` with a right error ``xi_k ~ N(0, cov_k)`` in its child
frame. A sample of the chain is

    T = prod_k T_k exp(hat(xi_k))          (method "exp", the model's meaning)
    T = prod_k T_k (I + hat(xi_k))         (method "linear", the thesis's linearised form, eq. 3.4)

The statistics are taken in two spaces:

- exponential coordinates of the final pose about the nominal chain ``T_nom = prod_k T_k``:
  ``xi = log(T_nom^-1 T)`` (6,), the space compounding predicts a covariance in;
- Cartesian position of the final frame's origin in the chain's base frame, ``T[:3, 3]`` (3,),
  where the thesis's Table 3.1 is written.

A prediction is scored by per-axis sigma ratios (predicted / Monte-Carlo) and by the mean NEES of
the samples under the predicted covariance, with its two-sided chi-square bounds
(:mod:`.consistency`). All draws come from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared_control import checks
from shared_control.errors import InputError, InputTypeError
from shared_control.uncertainty import se3
from shared_control.uncertainty.consistency import nees, nees_bounds

Array = NDArray[np.float64]
SampleMethod = Literal["exp", "linear"]

#: Directions with variance below this fraction of the largest are treated as zero.
SUPPORT_RTOL = 1e-12



def check_chain(Ts: ArrayLike, covs: ArrayLike) -> tuple[Array, Array]:
    """Validated copies of a chain: Ts (L, 4, 4) in SE(3), covs (L, 6, 6) symmetric PSD, L >= 1."""
    T_arr = checks.as_transforms("Ts", Ts)
    if T_arr.shape[0] < 1:
        raise InputError("Ts: a chain needs at least one link, got none")
    C_arr = checks.as_float_array("covs", covs, (None, 6, 6))
    if C_arr.shape[0] != T_arr.shape[0]:
        raise InputError(f"covs: expected {T_arr.shape[0]} covariances (one per link), got {C_arr.shape[0]}")
    return T_arr, checks.as_covariances("covs", C_arr)


def error_factors(covs: Array) -> Array:
    """``F_k`` with ``F_k F_k^T = cov_k`` (eigendecomposition, exact for singular cov); (L, 6, 6)."""
    w, V = np.linalg.eigh(covs)
    return V * np.sqrt(np.clip(w, 0.0, None))[:, None, :]


def sample_chain(
    Ts: ArrayLike,
    covs: ArrayLike,
    n: int,
    rng: np.random.Generator,
    method: SampleMethod = "exp",
    backend: Literal["numpy", "numba"] = "numpy",
) -> Array:
    """Draw ``n`` samples of the chain's final pose, shape (n, 4, 4), in the chain's base frame.

    Parameters
    ----------
    Ts : array, shape (L, 4, 4)
        Mean links ``T_0 ... T_{L-1}``.
    covs : array, shape (L, 6, 6)
        Covariance of each link's right error ``[dx dy dz dthx dthy dthz]`` in its child frame.
    n : int
        Number of samples.
    rng : numpy.random.Generator
        Source of every draw; link k's errors are drawn after link k-1's.
    method : {"exp", "linear"}
        ``T_k exp(hat(xi_k))`` or the linearised ``T_k (I + hat(xi_k))``.
    backend : {"numpy", "numba"}
        Batched numpy products (the reference) or the compiled loop of :mod:`._kernels`; both use
        the same draws (``rng.standard_normal((L, n, 6))``), so they agree to round-off.
    """
    if not isinstance(rng, np.random.Generator):
        raise InputTypeError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise InputError(f"n: expected a whole number >= 1, got {n!r}")
    if method not in ("exp", "linear"):
        raise InputError(f"method: unknown sampling method {method!r}; allowed: 'exp', 'linear'")
    if backend not in ("numpy", "numba"):
        raise InputError(f"backend: unknown backend {backend!r}; allowed: 'numpy', 'numba'")
    T_arr, C_arr = check_chain(Ts, covs)
    F = error_factors(C_arr)
    xi = rng.standard_normal((T_arr.shape[0], int(n), 6)) @ np.swapaxes(F, -1, -2)  # F_k z_k,i
    X = np.broadcast_to(np.eye(4), (int(n), 4, 4)).copy()
    if backend == "numba":
        from shared_control.uncertainty import _kernels

        _kernels.sample_products(np.ascontiguousarray(T_arr), xi, method == "linear", X)
        return X
    for k in range(T_arr.shape[0]):
        D = se3.exp(xi[k]) if method == "exp" else np.eye(4) + se3.hat(xi[k])
        X = X @ (T_arr[k] @ D)
    return X


@dataclass(frozen=True, eq=False)
class ChainSamples:
    """Monte-Carlo samples of a chain's final pose and their moments.

    Attributes
    ----------
    T_nominal : (4, 4)   the nominal chain ``prod_k T_k`` (base frame to final frame)
    xi : (n, 6)          ``log(T_nominal^-1 T)``, exponential coordinates in the final frame [m, rad]
    position : (n, 3)    final origin in the base frame [m]
    method : str         "exp" or "linear" sampling
    """

    T_nominal: Array
    xi: Array
    position: Array
    method: str

    def __post_init__(self) -> None:
        for name in ("T_nominal", "xi", "position"):
            object.__setattr__(self, name, checks.read_only(getattr(self, name)))

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.xi.shape[0])

    @property
    def xi_mean(self) -> Array:
        """Sample mean of ``xi`` (6,)."""
        return self.xi.mean(axis=0)

    @property
    def xi_cov(self) -> Array:
        """Sample covariance of ``xi`` about its sample mean (ddof=1), (6, 6), final frame."""
        return np.cov(self.xi, rowvar=False)

    @property
    def xi_second_moment(self) -> Array:
        """``E[xi xi^T]`` about the nominal (what compounding predicts when its mean is exact), (6, 6)."""
        return self.xi.T @ self.xi / self.n

    @property
    def position_mean(self) -> Array:
        """Sample mean of the final position in the base frame (3,) [m]."""
        return self.position.mean(axis=0)

    @property
    def position_cov(self) -> Array:
        """Sample covariance of the final position in the base frame (3, 3) [m^2]."""
        return np.cov(self.position, rowvar=False)

    def _space(self, space: str) -> Array:
        if space not in ("xi", "position"):
            raise InputError(f"space: expected 'xi' or 'position', got {space!r}")
        return self.xi if space == "xi" else self.position

    def variance_standard_errors(self, space: Literal["xi", "position"] = "xi") -> Array:
        """Standard error of each sample variance, distribution-free: ``std((x - m)^2) / sqrt(n)``."""
        x = self._space(space)
        d2 = (x - x.mean(axis=0)) ** 2
        return d2.std(axis=0, ddof=1) / np.sqrt(self.n)

    def sigma_standard_errors(self, space: Literal["xi", "position"] = "xi") -> Array:
        """Standard error of each sample standard deviation (delta method: se(var) / (2 sigma))."""
        x = self._space(space)
        s = x.std(axis=0, ddof=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(s > 0, self.variance_standard_errors(space) / (2.0 * np.where(s > 0, s, 1.0)), 0.0)


def monte_carlo_chain(
    Ts: ArrayLike,
    covs: ArrayLike,
    n: int,
    rng: np.random.Generator,
    method: SampleMethod = "exp",
    backend: Literal["numpy", "numba"] = "numpy",
) -> ChainSamples:
    """Sample a chain (see :func:`sample_chain`) and keep ``xi`` and the position of every sample.

    10,000 samples of a 100-link chain take about 0.5 s with numpy and 0.2 s with numba on one
    core (``shared-control bench propagation`` measures it).
    """
    T_arr, C_arr = check_chain(Ts, covs)
    X = sample_chain(T_arr, C_arr, n, rng, method, backend)
    T_nom = T_arr[0].copy()
    for k in range(1, T_arr.shape[0]):
        T_nom = T_nom @ T_arr[k]
    rel = se3.inv(T_nom) @ X
    if method == "linear":
        # (I + hat) products leave SO(3); log needs a rotation: project onto SO(3) (polar factor)
        U, _, Vt = np.linalg.svd(rel[:, :3, :3])
        rel = rel.copy()
        rel[:, :3, :3] = U @ Vt
    return ChainSamples(T_nom, se3.log(rel), X[:, :3, 3], method)


@dataclass(frozen=True)
class Score:
    """How a predicted covariance compares with Monte-Carlo.

    Attributes
    ----------
    sigma_ratio : (d,)   predicted sigma / Monte-Carlo sigma per axis (nan where MC sigma is 0)
    nees_mean : float    mean NEES of the samples under the prediction, on the Monte-Carlo support
                         (inf if the prediction is singular where the samples spread)
    nees_bounds : (2,)   two-sided 95 % chi-square bounds of the mean NEES for ``dof`` and n
    dof : int            dimension of the Monte-Carlo support (directions with nonzero variance)
    consistent : bool    ``nees_bounds[0] <= nees_mean <= nees_bounds[1]``
    """

    sigma_ratio: tuple[float, ...]
    nees_mean: float
    nees_bounds: tuple[float, float]
    dof: int
    consistent: bool


def score(
    samples: ChainSamples,
    cov_pred: ArrayLike,
    mean_pred: ArrayLike | None = None,
    space: Literal["xi", "position"] = "xi",
    probability: float = 0.95,
) -> Score:
    """Score a predicted covariance (and mean) against Monte-Carlo samples.

    Parameters
    ----------
    samples : ChainSamples
    cov_pred : array, shape (6, 6) for ``space="xi"`` (final frame) or (3, 3) for ``"position"``
        (base frame).
    mean_pred : array, shape (6,) or (3,), optional
        Predicted mean; default zero in ``xi`` (the nominal) and the nominal position otherwise.
    space : {"xi", "position"}
    probability : float
        Coverage of the NEES bounds.

    Notes
    -----
    NEES is computed on the support of the samples (eigen-directions of their covariance with
    variance above :data:`SUPPORT_RTOL` of the largest), so a chain with deterministic directions
    (e.g. a planar banana) is scored on the directions it actually spreads in.
    """
    if not isinstance(samples, ChainSamples):
        raise InputTypeError(f"samples: expected ChainSamples, got {type(samples).__name__}")
    if space not in ("xi", "position"):
        raise InputError(f"space: expected 'xi' or 'position', got {space!r}")
    d = 6 if space == "xi" else 3
    P = checks.as_covariance("cov_pred", cov_pred, dim=d)
    x = samples.xi if space == "xi" else samples.position
    if mean_pred is None:
        m = np.zeros(6) if space == "xi" else samples.T_nominal[:3, 3]
    else:
        m = checks.as_float_array("mean_pred", mean_pred, (d,))
    C = np.cov(x, rowvar=False)
    sig_mc = np.sqrt(np.clip(np.diag(C), 0.0, None))
    sig_pr = np.sqrt(np.clip(np.diag(P), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(sig_mc > 0, sig_pr / np.where(sig_mc > 0, sig_mc, 1.0), np.nan)
    w, U = np.linalg.eigh(C)
    U = U[:, w > SUPPORT_RTOL * max(float(w.max()), np.finfo(float).tiny)]
    dof = U.shape[1]
    lo, hi = nees_bounds(dof, samples.n, probability)
    Pu = U.T @ P @ U
    wp = np.linalg.eigvalsh(Pu)
    if wp[0] <= SUPPORT_RTOL * max(float(wp[-1]), np.finfo(float).tiny):
        nm = float("inf")
    else:
        nm = float(np.mean(nees((x - m) @ U, Pu)))
    return Score(tuple(float(r) for r in ratio), nm, (lo, hi), dof, bool(lo <= nm <= hi))
