"""Matching-score model: the gain on the vision covariance and the "object not found" flag.

The matcher reports a score ``S`` in [0, 1], the fraction of model points matched (HALCON surface
matching). The thesis inflates the vision covariance by a scalar gain (eq. 2.10-2.12):

    Sigma_new = G(S) Sigma_old,    G(S) = 2 * 0.001^S + 1                       (thesis eq. 2.12)

so G(0) = 3, G(0.5) = 1.063, G(1) = 1.002; a score of 0 also raises "object not found". The mapping
is replaceable: :class:`InverseScoreGain` is ``G(S) = 1 / S``, what a least-squares argument gives
when the score is the fraction of the points that enter the fit (the variance of a fit to ``S N``
points is ``1 / S`` times that of ``N``). :class:`ThesisGain` is the default.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from shared_control.errors import InputError
from shared_control.models import datafiles
from shared_control.models.base import Parameter
from shared_control.uncertainty.pose import UncertainPose

PARAMETERS_FILE = "matching.toml"


def check_score(score: float) -> float:
    """``score`` as a float in [0, 1]."""
    try:
        s = float(score)
    except (TypeError, ValueError):
        raise InputError(f"score: expected a number in [0, 1], got {score!r}") from None
    if not 0.0 <= s <= 1.0:
        raise InputError(f"score: expected a number in [0, 1], got {score!r}")
    return s


class ScoreGain(Protocol):
    """A mapping from matching score to covariance gain (a scalar >= 1 for S in (0, 1])."""

    @property
    def name(self) -> str: ...

    def gain(self, score: float) -> float: ...


@dataclass(frozen=True)
class ThesisGain:
    """``G(S) = scale * base^S + offset`` (thesis eq. 2.12: 2, 0.001, 1)."""

    scale: float
    base: float
    offset: float
    name: str = "thesis eq. 2.12"

    @classmethod
    def from_file(cls, path: str | Path | None = None) -> ThesisGain:
        p = Path(path) if path is not None else datafiles.data_path(PARAMETERS_FILE)
        doc = datafiles.read_toml(p)
        return cls(
            datafiles.quantity(p, doc, "gain_scale", "-"),
            datafiles.quantity(p, doc, "gain_base", "-"),
            datafiles.quantity(p, doc, "gain_offset", "-"),
        )

    def gain(self, score: float) -> float:
        return self.scale * self.base ** check_score(score) + self.offset


@dataclass(frozen=True)
class InverseScoreGain:
    """``G(S) = 1 / S``, capped at ``cap`` (default 3, the thesis's G(0)) for small scores."""

    cap: float = 3.0
    name: str = "least squares 1/S"

    def gain(self, score: float) -> float:
        s = check_score(score)
        return self.cap if s <= 1.0 / self.cap else 1.0 / s


@dataclass(frozen=True)
class MatchingModel:
    """Applies a :class:`ScoreGain` to a vision pose; a score of 0 (or below ``min_score``) is "not found"."""

    mapping: ScoreGain
    min_score: float = 0.0
    name: str = "matching"
    source: str = "thesis 2.3.2, eq. 2.10-2.12"

    @classmethod
    def default(cls) -> MatchingModel:
        return cls(ThesisGain.from_file())

    def found(self, score: float) -> bool:
        """False for a score of 0 (thesis: "object not found") or below ``min_score``."""
        s = check_score(score)
        return s > 0.0 and s >= self.min_score

    def apply(self, pose: UncertainPose, score: float) -> UncertainPose:
        """``G(S) Sigma`` with the same mean; refuses a "not found" score."""
        if not self.found(score):
            raise InputError(f"score: {score!r} means the object was not found; there is no pose to inflate")
        return pose.scaled(self.mapping.gain(score))

    def pose(self, T, *, parent=None, child=None, **context: float) -> UncertainPose:
        """``T`` with zero covariance inflated by ``G``: only useful composed; see :meth:`apply`."""
        return self.apply(UncertainPose(T, parent=parent, child=child), context.get("score", 1.0))

    def parameters(self) -> tuple[Parameter, ...]:
        out = [Parameter("mapping", self.mapping.name, "-", self.source)]
        if isinstance(self.mapping, ThesisGain):
            m = self.mapping
            out += [Parameter("scale", m.scale, "-", "eq. 2.12"), Parameter("base", m.base, "-", "eq. 2.12"),
                    Parameter("offset", m.offset, "-", "eq. 2.12")]
        out.append(Parameter("not_found_score", 0.0, "-", "thesis 2.3.2"))
        return tuple(out)
