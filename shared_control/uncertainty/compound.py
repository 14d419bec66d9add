"""Compounding uncertain poses: first order (thesis eq. 3.20-3.22) and fourth order (Barfoot 2014).

With right errors, ``T1 exp(xi1) T2 exp(xi2) = T1 T2 exp(Ad(T2^-1) xi1) exp(xi2)``. The compound's
error is ``xi = log(exp(a) exp(b))`` with ``a = Ad(T2^-1) xi1 ~ N(0, S1)``, ``S1 = J S_1 J^T``,
``J = Ad(T2^-1)`` (the thesis's J(T2), eq. 3.11), and ``b = xi2 ~ N(0, S2)``.

**First order** keeps ``xi = a + b``:

    T = T1 T2,    cov = J cov1 J^T + cov2                                        (3.20-3.22)

The mean is exact; what first order drops is the curvature of the rotational error (the banana).

**Fourth order** keeps the Baker-Campbell-Hausdorff series ``xi = a + b + [a, b]/2 +
([a,[a,b]] + [b,[b,a]])/12 + ...`` (``[x, y] = curly(x) y``) and takes ``E[xi xi^T]`` for
independent Gaussians up to fourth-order moments (Barfoot & Furgale 2014, sec. III, written there for
the left perturbation ``exp(a) T1 exp(b') T2``; the same product of two exponentials appears here
with the roles given above, and the result is symmetric in a and b to this order):

    cov = S1 + S2 + (A1 S2 + S2 A1^T + A2 S1 + S1 A2^T) / 12 + B / 4

    <<M>> = -tr(M) I + M,           <<M, N>> = <<M>> <<N>> + <<N M>>
    Ai    = [[<<Si_pp>>, <<Si_rp + Si_rp^T>>], [0, <<Si_pp>>]]
    B     = [[B_rr, B_rp], [B_rp^T, B_pp]]
    B_rr  = <<S1_pp, S2_rr>> + <<S1_rp^T, S2_rp>> + <<S1_rp, S2_rp^T>> + <<S1_rr, S2_pp>>
    B_rp  = <<S1_pp, S2_rp^T>> + <<S1_rp^T, S2_pp>>
    B_pp  = <<S1_pp, S2_pp>>

where ``r`` is the translational and ``p`` the rotational block (order [rho, phi], as here). The
mean stays ``T1 T2`` (``E[[a, b]] = 0``).

Reference: T. D. Barfoot and P. T. Furgale, "Associating Uncertainty With Three-Dimensional Poses
for Use in Estimation Problems", IEEE T-RO 30(3), 679-693, 2014, sec. III (compounding poses, fourth-order covariance).

Everything here works on single elements or stacks with leading batch axes. First order is numpy
here (the reference) and compiled in :mod:`shared_control.uncertainty._kernels` (faster, the same to
round-off); fourth order has its one body there, checked against pytransform3d and Monte-Carlo.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared_control import checks
from shared_control.errors import InputError, InputTypeError
from shared_control.uncertainty import se3
from shared_control.uncertainty.pose import UncertainPose

Array = NDArray[np.float64]
Method = Literal["first_order", "fourth_order"]
METHODS: tuple[str, ...] = ("first_order", "fourth_order")


def _check_method(method: str) -> None:
    if method not in METHODS:
        raise InputError(f"method: unknown compounding method {method!r}; allowed: {', '.join(map(repr, METHODS))}")


# ------------------------------------------------------------------------------------ first order
def compound_first_order(T1: Array, cov1: Array, T2: Array, cov2: Array) -> tuple[Array, Array]:
    """First-order compound of (T1, cov1) then (T2, cov2); single (4,4)/(6,6) or stacks (N,...).

    Arrays are not validated here (a kernel); use :func:`compose` for checked poses.
    """
    J = se3.adjoint_inv(T2)
    return T1 @ T2, J @ cov1 @ np.swapaxes(J, -1, -2) + cov2


def compound_chain_first_order(Ts: Array, covs: Array) -> tuple[Array, Array]:
    """First-order compound of a chain ``Ts[0] @ Ts[1] @ ... @ Ts[-1]``.

    Parameters
    ----------
    Ts : array, shape (L, 4, 4) or (N, L, 4, 4)
        The links in order, or N chains of L links each.
    covs : array, shape (L, 6, 6) or (N, L, 6, 6)
        Each link's covariance in its own child frame.

    Returns
    -------
    T, cov : arrays, shapes (4, 4) and (6, 6), or (N, 4, 4) and (N, 6, 6)
        The chain's mean and the covariance in the last link's child frame.
    """
    T = Ts[..., 0, :, :]
    cov = covs[..., 0, :, :]
    for k in range(1, Ts.shape[-3]):
        T, cov = compound_first_order(T, cov, Ts[..., k, :, :], covs[..., k, :, :])
    return T, cov


# ----------------------------------------------------------------------------------- fourth order
def compiled_chain(Ts: Array, covs: Array, method: str = "fourth_order") -> tuple[Array, Array]:
    """The compiled chain of either method (:func:`._kernels.chains`) over any leading axes: Ts
    (..., L, 4, 4), covs (..., L, 6, 6) -> (..., 4, 4), (..., 6, 6). Not validated (a kernel;
    :func:`compound_chain` validates)."""
    from shared_control.uncertainty import _kernels

    lead, L = Ts.shape[:-3], Ts.shape[-3]
    T, cov = np.empty(lead + (4, 4)), np.empty(lead + (6, 6))
    _kernels.chains(np.ascontiguousarray(Ts, dtype=float).reshape(-1, L, 4, 4),
                    np.ascontiguousarray(covs, dtype=float).reshape(-1, L, 6, 6), method == "fourth_order",
                    T.reshape(-1, 4, 4), cov.reshape(-1, 6, 6))
    return T, cov


def fourth_order_terms(S1: Array, S2: Array) -> Array:
    """The terms beyond ``S1 + S2`` of ``cov(log(exp(a) exp(b)))``, a ~ N(0, S1), b ~ N(0, S2).

    Barfoot & Furgale (2014), sec. III, in the order [rho, phi] (the module docstring's equations);
    shapes (..., 6, 6) -> (..., 6, 6). The compound of two identity links, less ``S1 + S2``.
    """
    S1, S2 = np.broadcast_arrays(np.asarray(S1, dtype=float), np.asarray(S2, dtype=float))
    Ts = np.broadcast_to(np.eye(4), S1.shape[:-2] + (2, 4, 4))
    return compiled_chain(Ts, np.stack([S1, S2], axis=-3))[1] - S1 - S2


def compound_fourth_order(T1: Array, cov1: Array, T2: Array, cov2: Array) -> tuple[Array, Array]:
    """Fourth-order compound of (T1, cov1) then (T2, cov2); single or stacks (N, ...).

    ``S1 = Ad(T2^-1) cov1 Ad(T2^-1)^T``, ``S2 = cov2``, ``cov = S1 + S2 + fourth_order_terms(S1, S2)``;
    the mean is ``T1 T2``. Not validated (a kernel); use :func:`compose` for checked poses.
    """
    T1, T2 = np.broadcast_arrays(np.asarray(T1, dtype=float), np.asarray(T2, dtype=float))
    cov1, cov2 = np.broadcast_arrays(np.asarray(cov1, dtype=float), np.asarray(cov2, dtype=float))
    return compiled_chain(np.stack([T1, T2], axis=-3), np.stack([cov1, cov2], axis=-3))


def compound_chain_fourth_order(Ts: Array, covs: Array) -> tuple[Array, Array]:
    """Fourth-order compound of a chain, left to right, one pair at a time (compiled).

    Shapes as :func:`compound_chain_first_order`: (L, ...) or (N, L, ...). The result is the
    covariance in the last link's child frame.
    """
    return compiled_chain(np.asarray(Ts, dtype=float), np.asarray(covs, dtype=float))


_PAIR = {"first_order": compound_first_order, "fourth_order": compound_fourth_order}
#: The chain compounding of each method, unchecked (:func:`compound_chain` checks): ``f(Ts, covs) -> (T, cov)``.
CHAIN_METHODS = {"first_order": compound_chain_first_order, "fourth_order": compound_chain_fourth_order}


# -------------------------------------------------------------------------- checked, batched entry
def compound_chain(
    Ts: ArrayLike, covs: ArrayLike, method: Method = "first_order", backend: Literal["numpy", "numba"] = "numpy"
) -> tuple[Array, Array]:
    """Compound one chain (L, 4, 4)/(L, 6, 6) or N chains (N, L, 4, 4)/(N, L, 6, 6), validated.

    Parameters
    ----------
    Ts : array, shape (L, 4, 4) or (N, L, 4, 4)
        Mean links, each in SE(3); the chain is ``Ts[..., 0] @ ... @ Ts[..., L-1]``.
    covs : array, shape (L, 6, 6) or (N, L, 6, 6)
        Covariance of each link's right error in its child frame [m^2, m rad, rad^2].
    method : {"first_order", "fourth_order"}
        Thesis eq. 3.20-3.22, or Barfoot & Furgale (2014) adapted to the right perturbation.
    backend : {"numpy", "numba"}
        First order: the numpy reference, or the compiled kernel of :mod:`._kernels` (same result
        to round-off). Fourth order is compiled in both.

    Returns
    -------
    T, cov : arrays, shape (4, 4) and (6, 6), or (N, 4, 4) and (N, 6, 6)
        The chain's mean and its covariance in the last link's child frame.

    Raises
    ------
    InputError
        Unknown method or backend, wrong shapes, a link outside SE(3), a covariance that is not
        symmetric PSD or not finite. For N chains the index in the message counts links over the
        flattened (N * L) stack: ``Ts[i]`` is chain ``i // L``, link ``i % L``.
    """
    _check_method(method)
    T_arr = np.array(Ts, dtype=float, copy=True)
    C_arr = np.array(covs, dtype=float, copy=True)
    if T_arr.ndim not in (3, 4) or T_arr.shape[-2:] != (4, 4) or T_arr.shape[-3] < 1:
        raise InputError(f"Ts: expected shape (L, 4, 4) or (N, L, 4, 4) with L >= 1, got {T_arr.shape}")
    if C_arr.shape != T_arr.shape[:-2] + (6, 6):
        raise InputError(f"covs: expected shape {T_arr.shape[:-2] + (6, 6)} to match Ts, got {C_arr.shape}")
    checks.check_transforms("Ts", checks.as_float_array("Ts", T_arr.reshape(-1, 4, 4), (None, 4, 4)))
    C_flat = checks.as_covariances("covs", C_arr.reshape(-1, 6, 6))
    C_arr = C_flat.reshape(C_arr.shape)
    if backend == "numpy":
        return CHAIN_METHODS[method](T_arr, C_arr)
    if backend == "numba":
        return compiled_chain(T_arr, C_arr, method)
    raise InputError(f"backend: unknown backend {backend!r}; allowed: 'numpy', 'numba'")


# ---------------------------------------------------------------------------- uncertain poses
def compose(a: UncertainPose, b: UncertainPose, method: Method = "first_order") -> UncertainPose:
    """``T_a_b`` then ``T_b_c`` -> ``T_a_c``; frames are checked when named.

    ``method="first_order"`` is thesis eq. 3.20-3.22, ``"fourth_order"`` Barfoot & Furgale (2014).
    """
    _check_method(method)
    for name, p in (("a", a), ("b", b)):
        if not isinstance(p, UncertainPose):
            raise InputTypeError(f"{name}: expected an UncertainPose, got {type(p).__name__}")
    a.check_chains_to(b)
    T, cov = _PAIR[method](a.T, a.cov, b.T, b.cov)
    return UncertainPose(T, cov, a.parent, b.child)


def compose_chain(poses: Sequence[UncertainPose], method: Method = "first_order") -> UncertainPose:
    """Compound a chain of poses, left to right, by ``method`` (see :func:`compose`)."""
    _check_method(method)
    if len(poses) == 0:
        raise InputError("poses: a chain needs at least one pose, got none")
    for k, p in enumerate(poses):
        if not isinstance(p, UncertainPose):
            raise InputTypeError(f"poses[{k}]: expected an UncertainPose, got {type(p).__name__}")
    for a, b in zip(poses[:-1], poses[1:]):
        a.check_chains_to(b)
    Ts = np.stack([p.T for p in poses])
    covs = np.stack([p.cov for p in poses])
    T, cov = CHAIN_METHODS[method](Ts, covs)
    return UncertainPose(T, cov, poses[0].parent, poses[-1].child)
