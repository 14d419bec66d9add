"""Guidance policies: from the estimate's covariance to the dimensionless gain scale ``S``.

A policy maps the estimate's covariance (and the peg's depth, the state the fixture sees) to the
scale matrix ``S`` (6, 6) of the nominal gains, ``K = K_nom^(1/2) S K_nom^(1/2)``,
``D = D_nom^(1/2) S D_nom^(1/2)`` (:mod:`.gains`, :mod:`.fixture`). It is named by a *spec*::

    NAME[@G][~F]        e.g.  none  fixed  fixed@0.3  precision  precision~2  p_within@0.5  arbitration

``G`` > 0 (default 1) scales the whole result (``S <- G S``; for ``fixed`` it is the gain itself as
a fraction of the nominal one), ``F`` > 0 (default 1) inflates the covariance the policy sees,
``Sigma <- F^2 Sigma`` (``F`` is a factor on the standard deviations: a policy told that the
estimator's sigma is ``F`` times too small). ``G`` and ``F`` are the free parameters a study tunes on
training seeds (:mod:`shared_control.study.tuning`).

Notation (as in :mod:`.gains`): ``Sigma_e = A_s Sigma A_s^T`` the target's covariance in the fixture's
coordinates at depth ``s`` (:func:`~shared_control.guidance.gains.fixture_covariance`), ``W =
diag(1/t)`` with the tolerance ``t``, ``Z = W Sigma_e W`` (dimensionless), ``Z_g`` its block on the
guided directions ``g`` (the unguided ones marginalised out) with eigen-decomposition
``Z_g = V diag(lambda_k) V^T``. Every ``S`` below is zero off the guided block, symmetric, and
``0 <= S <= G I``; each is a function ``f(lambda)`` applied in ``Z_g``'s eigenbasis
(``S = G V diag(f(lambda_k)) V^T``), except ``fixed``, ``none`` and the scalar ``arbitration``.

- ``none``: ``S = 0``.
- ``fixed@G``: ``S = G I_g``, whatever the covariance (the nominal gains at ``G = 1``).
- ``precision``: ``f = 1 / (1 + lambda)``: ``S = G (I + Z_g)^-1``, the precision of "estimate error
  plus tolerance" normalised to ``I`` at ``Sigma = 0`` (:mod:`.gains`; compiled,
  :func:`~shared_control.guidance._kernels.precision_scale_unchecked`).
- ``thesis``: ``f = min(1, 1 / lambda)`` on the full 6x6 ``Z`` (no marginalisation, as the thesis
  writes it, section 4.3.1): proportional to the precision matrix where looser than the tolerance,
  nominal where tighter.
- ``p_within``: ``f = P(|e_k| < 1) = erf(1 / sqrt(2 lambda_k))`` with ``e_k ~ N(0, lambda_k)`` the
  target's error along principal direction ``k`` in tolerance units: the gain of each direction is
  the probability that the estimate is within tolerance along it (1 at ``Sigma = 0``, 0.683 at
  ``sigma = t``, 0.13 at ``sigma = 6 t``, about ``0.8 t / sigma`` past it: it fades as ``1/sigma``,
  where ``precision`` fades as ``1/sigma^2``).
- ``arbitration``: policy blending (Dragan & Srinivasa 2013, "A policy-blending formalism for shared
  control", IJRR 32(7)): the command is ``u = alpha u_robot + (1 - alpha) u_user`` with an
  arbitration ``alpha`` that grows with the confidence ``c`` in the robot's prediction. Here the
  confidence is the probability that the target lies within the tolerance box in every guided
  principal direction, ``c = prod_k erf(1 / sqrt(2 lambda_k))``, and ``alpha`` is their linear ramp
  between two thresholds, ``alpha = clip((c - c_lo) / (c_hi - c_lo), 0, 1)``, ``c_lo = 0.1``,
  ``c_hi = 0.9`` (:data:`ARBITRATION_THRESHOLDS`; "timid" below ``c_lo``, full assistance above
  ``c_hi``). ``S = G alpha I_g``: one scalar for every direction. Our reading: the operator's
  command reaches the slave through the bilateral coupling and is not attenuated (a haptic shared
  controller cannot take the handle from the hand); the blend acts on the guidance's share, the
  fixture's wrench being ``alpha`` times the nominal one, so ``alpha = 0`` is the operator alone and
  ``alpha = 1`` full guidance (as in Dragan & Srinivasa's extremes).
- ``poe``: stiffness from a product of experts of covariances (after Muehlbauer et al. 2025,
  "A unified framework for probabilistic dynamic-, trajectory- and vision-based virtual fixtures",
  arXiv:2506.10239, and Muehlbauer et al., RA-L 9(6) 2024, whose fixtures fuse Gaussian experts and
  set the stiffness from the product's precision). Two Gaussian experts on where the peg should
  go: the vision fixture ``N(mu_est, Sigma_e + Sigma_tol)`` (the hole as estimated, widened by the
  tolerance it must be reached to) and the operator ``N(x, Sigma_h)``, ``Sigma_h = h^2 Sigma_tol``
  (the hand's own aim, ``h`` = :data:`POE_OPERATOR_SPREAD` tolerances). Their product has the mean
  ``mu = x + Sigma_p Sigma_1^-1 (mu_est - x)``, ``Sigma_p = (Sigma_1^-1 + Sigma_h^-1)^-1``; a nominal
  spring from the peg to ``mu`` is ``K_nom Sigma_p Sigma_1^-1 (mu_est - x)``, so in tolerance units
  ``S = (I + Z_1 / h^2)^-1 = h^2 ((1 + h^2) I + Z_g)^-1``, ``f = h^2 / (1 + h^2 + lambda)``. It keeps
  ``h^2 / (1 + h^2)`` of the gain at ``Sigma = 0`` (0.8 at ``h = 2``: the operator's share of a sure
  target) and fades as ``1 / sigma^2`` past ``sigma = h t``. Our reading of the paper (its
  formulation fuses several fixtures and a learned trajectory; here one vision fixture and the
  operator are the experts); stated, not claimed as its implementation.

All are continuous in ``Sigma`` and ``0 <= S <= G I`` (tested, with the monotonicity of each ``f``);
the fixture rate-limits ``S`` and fades it on an invalid estimate the same way for every policy
(:mod:`.fixture`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shared_control.errors import InputError, InputTypeError
from shared_control.guidance import _kernels as K

Array = NDArray[np.float64]
Index = NDArray[np.int64]

#: The policies' names (the ``NAME`` of a spec).
POLICIES = ("none", "fixed", "precision", "thesis", "p_within", "arbitration", "poe")
#: One line each, for ``--help`` and reports.
DESCRIPTIONS = {
    "none": "no guidance",
    "fixed": "constant gains G x nominal whenever the estimate is valid",
    "precision": "G (I + Z)^-1, Z the covariance in tolerance units",
    "thesis": "G clip(Z^-1, <= I), the thesis's precision law (4.3.1)",
    "p_within": "G P(|e| < t) per principal direction",
    "arbitration": "G alpha I, alpha a ramp of the confidence P(within tolerance) (Dragan & Srinivasa 2013)",
    "poe": "product of experts: fixture N(est, Sigma + tol^2) x operator N(x, (h tol)^2) (Muehlbauer et al. 2025)",
}
#: ``(c_lo, c_hi)`` of ``arbitration``'s ramp.
ARBITRATION_THRESHOLDS = (0.1, 0.9)
#: ``h`` of ``poe``: the operator expert's standard deviation in tolerances.
POE_OPERATOR_SPREAD = 2.0
_SPEC = re.compile(r"^(?P<name>[a-z_]+)(?:@(?P<gain>[^~@]+))?(?:~(?P<infl>[^~@]+))?$")


def _positive(text: str, what: str, spec: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0.0):
        raise InputError(f"{spec!r}: {what} {text!r} is not a finite number > 0")
    return v


@dataclass(frozen=True)
class Policy:
    """A parsed policy spec ``NAME[@G][~F]`` (module docstring): ``name``, gain scale ``gain`` = G,
    covariance inflation ``inflation`` = F (a factor on the standard deviations)."""

    name: str
    gain: float = 1.0
    inflation: float = 1.0

    def __post_init__(self) -> None:
        if self.name not in POLICIES:
            raise InputError(f"{self.name!r}: unknown; allowed: {', '.join(POLICIES)} "
                             "(optionally NAME@G for a gain scale G, NAME~F for a covariance inflation F)")
        for key in ("gain", "inflation"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0.0):
                raise InputError(f"{self.name!r}: {key} {v!r} is not a finite number > 0")
        if self.name == "none" and (self.gain != 1.0 or self.inflation != 1.0):
            raise InputError("'none': takes no gain or inflation (it never guides)")
        if self.name == "fixed" and self.inflation != 1.0:
            raise InputError("'fixed': ignores the covariance, so an inflation ~F means nothing")

    @property
    def spec(self) -> str:
        """The canonical spec (``fixed@0.3``, ``precision~2``; defaults left out)."""
        out = self.name
        if self.gain != 1.0:
            out += f"@{self.gain:g}"
        if self.inflation != 1.0:
            out += f"~{self.inflation:g}"
        return out

    @property
    def uses_covariance(self) -> bool:
        """False for ``none`` and ``fixed``."""
        return self.name not in ("none", "fixed")


def parse_policy(spec: object) -> Policy:
    """``"fixed@0.3"`` -> ``Policy("fixed", 0.3)``; raises :class:`InputError` naming what is allowed
    (its message starts with the spec, for the caller to prefix with where it came from)."""
    if not isinstance(spec, str):
        raise InputTypeError(f"{spec!r}: expected a guidance policy, a string NAME[@G][~F]")
    m = _SPEC.match(spec.strip())
    if m is None:
        raise InputError(f"{spec!r}: expected a guidance policy NAME[@G][~F] with NAME one of {', '.join(POLICIES)}, "
                         "G a gain scale > 0 and F a covariance inflation > 0 (e.g. fixed@0.3, precision~2)")
    gain = _positive(m["gain"], "gain scale", spec) if m["gain"] is not None else 1.0
    infl = _positive(m["infl"], "inflation", spec) if m["infl"] is not None else 1.0
    return Policy(m["name"], gain, infl)


def _eig_scale(Z: Array, f, idx: Index, S: Array) -> None:
    """``S[idx, idx] = V diag(f(lambda)) V^T`` of the symmetric ``Z`` (n, n); zeros elsewhere."""
    S[:] = 0.0
    if idx.size == 0:
        return
    lam, V = np.linalg.eigh(0.5 * (Z + Z.T))
    block = (V * f(np.maximum(lam, 0.0))) @ V.T
    S[np.ix_(idx, idx)] = 0.5 * (block + block.T)


def p_within_1d(lam: Array) -> Array:
    """``P(|e| < 1)`` for ``e ~ N(0, lam)`` (elementwise; 1 at ``lam = 0``)."""
    from scipy.special import erf

    lam = np.asarray(lam, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return np.where(lam > 0.0, erf(1.0 / np.sqrt(2.0 * np.where(lam > 0.0, lam, 1.0))), 1.0)


def arbitration_confidence(lam: Array) -> float:
    """``c = prod_k P(|e_k| < 1)`` over the guided principal directions' variances ``lam`` in tolerance
    units (module docstring, ``arbitration``); 1 for no guided direction."""
    return float(np.prod(p_within_1d(lam)))


def arbitration_alpha(lam: Array) -> float:
    """``alpha = clip((c - c_lo) / (c_hi - c_lo), 0, 1)``, ``c`` = :func:`arbitration_confidence` (module
    docstring)."""
    c = arbitration_confidence(lam)
    lo, hi = ARBITRATION_THRESHOLDS
    return min(1.0, max(0.0, (c - lo) / (hi - lo)))


def guided_eigenvalues(C: Array, depth_m: float, w: Array, idx: Index, inflation: float = 1.0) -> Array:
    """The eigenvalues ``lambda_k`` (ascending, >= 0) of ``Z_g``, the hole covariance ``C`` (6, 6, hole
    frame, SI) inflated by ``inflation`` (``C <- F^2 C``) in the fixture's coordinates at depth ``depth_m``
    [m] and tolerance units (``w = 1 / tolerance``, (6,)), on the guided directions ``idx`` (module
    docstring's notation)."""
    from shared_control.guidance.gains import fixture_covariance

    if idx.size == 0:
        return np.zeros(0)
    Z = fixture_covariance(C * (inflation * inflation), depth_m) * np.outer(w, w)
    Zg = Z[np.ix_(idx, idx)]
    return np.maximum(np.linalg.eigvalsh(0.5 * (Zg + Zg.T)), 0.0)


def target_scale(policy: Policy, C: Array, depth_m: float, w: Array, idx: Index, S: Array) -> None:
    """The target scale ``S`` (6, 6) of ``policy`` for the hole covariance ``C`` (6, 6, checked by
    the caller) at depth ``depth_m`` [m]; ``w = 1 / tolerance`` (6,), ``idx`` the guided directions
    (int64). Written into ``S``. The one body of every policy's formula (module docstring)."""
    name, G = policy.name, policy.gain
    if name == "none":
        S[:] = 0.0
        return
    if name == "fixed":
        S[:] = 0.0
        S[idx, idx] = G
        return
    if policy.inflation != 1.0:
        C = C * (policy.inflation * policy.inflation)
    if name == "precision":
        K.precision_scale_unchecked(np.ascontiguousarray(C), float(depth_m), w, idx, S)
    else:
        from shared_control.guidance.gains import fixture_covariance

        Z = fixture_covariance(C, depth_m) * np.outer(w, w)
        if name == "thesis":
            full = np.arange(6, dtype=np.int64)
            _eig_scale(Z, lambda lam: 1.0 / np.maximum(lam, 1.0), full, S)
        elif name == "p_within":
            _eig_scale(Z[np.ix_(idx, idx)], p_within_1d, idx, S)
        elif name == "poe":
            h2 = POE_OPERATOR_SPREAD ** 2
            _eig_scale(Z[np.ix_(idx, idx)], lambda lam: h2 / (1.0 + h2 + lam), idx, S)
        else:  # arbitration
            S[:] = 0.0
            S[idx, idx] = arbitration_alpha(guided_eigenvalues(C, depth_m, w, idx))
    if G != 1.0:
        S *= G
