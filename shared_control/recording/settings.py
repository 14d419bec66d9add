"""What a trial recording holds and at which rates: :class:`RecordSettings` (frozen, validated).

Rates are given in Hz and become integer tick counts when a recording starts
(:meth:`RecordSettings.periods`): each must divide the trial's tick rate exactly (1 kHz: 1000,
500, 250, 200, 100, 50, ... Hz), otherwise the recorder refuses to start and says which setting.

Ellipsoid probabilities. A 3D Gaussian's constant-probability ellipsoid
``(x - mu)^T Sigma^-1 (x - mu) <= k^2`` holds probability ``P`` when ``k^2`` is the ``P`` quantile
of chi-square with 3 degrees of freedom: ``k = 1.878`` for 68.27 %, ``2.795`` for 95 % (thesis
digest, erratum 9.3: the thesis's "1 sigma or 68.27 %" holds in 1D only; a 3D 1-sigma ellipsoid
holds 19.9 %). :func:`sigma_scale` computes ``k`` from the chi-square quantile (never a table); the
cone around the hole axis uses 2 degrees of freedom (the axis's two tilts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from shared_control.clock import whole_ticks
from shared_control.errors import InputError, InputTypeError


def sigma_scale(probability: float, dof: int) -> float:
    """Scale ``k`` of the standard deviations at which a ``dof``-dimensional Gaussian's ellipsoid holds ``probability``.

    ``k = sqrt(chi2.ppf(probability, dof))`` (Mahalanobis radius); ``sigma_scale(0.95, 3) = 2.795``.
    Chi-square with ``dof`` degrees of freedom is Gamma(``dof / 2``, scale 2), so its quantile is
    ``2 gammaincinv(dof / 2, probability)`` (``scipy.special``; equal to ``scipy.stats.chi2.ppf``, which the
    tests check, without the ~2 s import of ``scipy.stats``).
    """
    from scipy.special import gammaincinv

    p = float(probability)
    if not 0.0 < p < 1.0:
        raise InputError(f"probability: expected a number in (0, 1), got {probability!r}")
    if int(dof) != dof or dof < 1:
        raise InputError(f"dof: expected a whole number >= 1, got {dof!r}")
    return float(math.sqrt(2.0 * gammaincinv(0.5 * int(dof), p)))


def _rate(name: str, value: object, allow_zero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputTypeError(f"RecordSettings.{name}: expected a number [Hz], got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        raise InputError(f"RecordSettings.{name}: expected a finite rate {'>= 0' if allow_zero else '> 0'} Hz, got {value!r}")
    return v


@dataclass(frozen=True)
class RecordSettings:
    """What a :class:`~shared_control.recording.recorder.TrialRecorder` records, and how often.

    Parameters
    ----------
    images : bool
        Render the camera's image with MuJoCo (``MUJOCO_GL=egl`` headless); without an OpenGL
        backend the camera view shows the projected geometry only. About 30-50 ms a frame at 320 px
        with software OpenGL (shadows off): keep the rate low.
    image_rate_hz : float
        Camera images per simulated second.
    image_width_px : int
        Width of the rendered image [px]; the height follows the camera's aspect ratio. At most the
        model's offscreen buffer (640 px).
    jpeg_quality : int
        JPEG quality of the images, 1..100.
    signal_rate_hz : float
        Rate of the time-series signals (every ``1 / (rate tick_s)``-th tick is sent; 1000 = every tick).
    pose_rate_hz : float
        Rate of the bodies' poses in the 3D scene (arms, peg, camera), the force arrows, the
        estimate (pose, ellipsoids, cone) and its time series.
    probabilities : tuple of float
        Probabilities of the estimate's position ellipsoids (one ellipsoid each, chi-square 3 dof);
        the orientation cone is drawn at the largest (chi-square 2 dof: the axis's two tilts).
    block_s : int
        Simulated seconds per streamed block (sent and flushed together; a trial killed mid-way
        loses at most its last block). Whole seconds: the trial loop reports progress once a second.
        Default 8: each block has a fixed cost in Rerun calls whatever its length (one chunk per
        entity, built on the loop's thread and encoded again by Rerun's writer), so longer blocks
        cost less per simulated second (``shared-control bench recording`` measures it); the price
        is what a killed trial can lose, up to 8 simulated seconds.
    """

    images: bool = True
    image_rate_hz: float = 1.0
    image_width_px: int = 320
    jpeg_quality: int = 75
    signal_rate_hz: float = 200.0
    pose_rate_hz: float = 50.0
    probabilities: tuple[float, ...] = (0.6827, 0.95)
    block_s: int = 8

    def __post_init__(self) -> None:
        if not isinstance(self.images, bool):
            raise InputTypeError(f"RecordSettings.images: expected True or False, got {self.images!r}")
        object.__setattr__(self, "image_rate_hz", _rate("image_rate_hz", self.image_rate_hz))
        object.__setattr__(self, "signal_rate_hz", _rate("signal_rate_hz", self.signal_rate_hz))
        object.__setattr__(self, "pose_rate_hz", _rate("pose_rate_hz", self.pose_rate_hz))
        for name, lo, hi in (("image_width_px", 16, 640), ("jpeg_quality", 1, 100), ("block_s", 1, 3600)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise InputTypeError(f"RecordSettings.{name}: expected a whole number, got {v!r}")
            if not lo <= v <= hi:
                raise InputError(f"RecordSettings.{name}: expected {lo}..{hi}, got {v}")
        try:
            probs = tuple(float(p) for p in self.probabilities)
        except (TypeError, ValueError):
            raise InputTypeError(f"RecordSettings.probabilities: expected a sequence of numbers, got {self.probabilities!r}") from None
        if not probs:
            raise InputError("RecordSettings.probabilities: expected at least one probability, got ()")
        for p in probs:
            if not 0.0 < p < 1.0:
                raise InputError(f"RecordSettings.probabilities: expected numbers in (0, 1), got {p!r}")
        if len(set(probs)) != len(probs):
            raise InputError(f"RecordSettings.probabilities: expected distinct values, got {probs}")
        object.__setattr__(self, "probabilities", tuple(sorted(probs)))

    def periods(self, tick_s: float) -> dict[str, int]:
        """The rates as whole tick counts for a trial ticking every ``tick_s`` seconds.

        Returns ``{"signal": n, "pose": n, "image": n}``; raises :class:`InputError` naming the
        setting when ``1 / (rate tick_s)`` is not a whole number of ticks (or is below one tick),
        by :func:`shared_control.clock.whole_ticks`.
        """
        return {key: whole_ticks(f"RecordSettings.{name}", getattr(self, name), tick_s, unit="Hz")
                for key, name in (("signal", "signal_rate_hz"), ("pose", "pose_rate_hz"), ("image", "image_rate_hz"))}

    def to_dict(self) -> dict[str, object]:
        """JSON-ready dict of the settings."""
        return {"images": self.images, "image_rate_hz": self.image_rate_hz, "image_width_px": self.image_width_px,
                "jpeg_quality": self.jpeg_quality, "signal_rate_hz": self.signal_rate_hz,
                "pose_rate_hz": self.pose_rate_hz, "probabilities": list(self.probabilities), "block_s": self.block_s}
