"""The fixed-rate propagation block: compound the latest link poses into the object's pose.

Chain (thesis eq. 1.1 / 3.36), written from the output frame to the object:

    Grip_T_Knob = Grip_T_Tool2 . Tool2_T_Base2 . Base2_T_Base1 . Base1_T_Tool1 . Tool1_T_Cam . Cam_T_Knob

Every link has a :class:`~shared_control.estimation.sources.Source`. On each of its ticks (every
``period`` ticks of the 1 kHz clock, 10 at the default 100 Hz) the estimator reads each source's latest
valid sample and does the same fixed work whatever arrived: L covariance growths, one compound of
the chain (:mod:`shared_control.uncertainty.compound`'s first order, thesis eq. 3.20-3.22, or its
fourth order), one regularised inverse.

Staleness and growth (documented rule). A sample measured at tick ``s`` describes the link then;
read at tick ``n`` it is ``age = n - s`` ticks old. Its covariance is grown as a random walk,

    Sigma_used = Sigma + (age / 1000 Hz) * Q,                        Q: the link's growth rate [.../s]

(Q = 0 for static calibrations), and the link is flagged ``STALE`` once ``age > max_age``. A link
that never had a valid sample makes the output ``MISSING``: no pose, zero precision. A vision
"not found" keeps the last valid pose, ageing as above, and flags ``NOT_FOUND``. Rejected
deliveries (out of order, duplicated, from the future) are flagged on the next output. Nothing is
reused without its age counted. Each output is an :class:`Estimate`; :attr:`Estimate.valid` states
which outputs count as valid (a pose, no link stale).

Precision with a safeguard. The guidance gain is the precision ``Sigma^-1``; a covariance with a
(near-)zero direction (a link with no rotational variance, say) would give an unbounded gain. The
estimator returns

    P = (Sigma + Sigma_floor)^-1,   Sigma_floor = diag(s_t^2 I3, s_r^2 I3)

(``s_t`` = 1 um, ``s_r`` = 1 urad by default): P is finite and no direction's precision exceeds
``1 / s^2``; for covariances well above the floor it equals ``Sigma^-1`` to relative ``s^2 / lambda``.

Deterministic: the outputs are a function of the deliveries and their ticks only.

Cost: with the numba backend a tick is one compiled call (:func:`._kernels.tick_chain`: the sources'
ages and flags from their state rows, the compound, the precision; with :meth:`ChainEstimator.tick_grown`
also the grown copy); the arrays of the outputs are views of preallocated read-only blocks
(:data:`OUTPUT_BLOCK` outputs each), so a tick allocates only the output object and its views.
``shared-control bench estimator`` measures it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared_control import checks
from shared_control.clock import CLOCK_HZ, whole_ticks
from shared_control.errors import InputError
from shared_control.estimation.sources import STATE_WIDTH, Flag, Sample, Source
from shared_control.uncertainty.compound import compound_chain_first_order, compound_chain_fourth_order
from shared_control.uncertainty.pose import UncertainPose

Array = NDArray[np.float64]
_MISSING, _STALE, _NOT_FOUND = int(Flag.MISSING), int(Flag.STALE), int(Flag.NOT_FOUND)
#: The flags that make an estimate invalid (:attr:`Estimate.valid`).
_INVALID = Flag.MISSING | Flag.STALE
_INVALID_BITS = int(_INVALID)  # the same as a plain int (an IntFlag's ``&`` builds a new member)
#: Outputs whose arrays are made at once (:meth:`ChainEstimator._new_block`).
OUTPUT_BLOCK = 128
#: Values of an output's row: T (16, row-major), covariance (36), precision (36), and the grown
#: covariance and its precision (36 each, :meth:`ChainEstimator.tick_grown`).
BLOCK_WIDTH = 160
#: Every combination of the flag bits as a Flag (``Flag(bits)`` costs a microsecond a call).
_FLAGS = tuple(Flag(b) for b in range(2 * max(int(f) for f in Flag)))


@dataclass(frozen=True, eq=False)
class LinkSpec:
    """One link ``T_parent_child`` of the chain.

    Parameters
    ----------
    name : str
        Source name (``"camera"``, ``"robot1"``, ...).
    parent, child : str
        Frames.
    max_age_ticks : int or None
        Age past which the link is ``STALE``; None for a static link (never stale).
    growth : array, shape (6, 6)
        Covariance growth rate Q [m^2/s, m rad/s, rad^2/s], child frame; zero by default.
    """

    name: str
    parent: str
    child: str
    max_age_ticks: int | None = None
    growth: Array = field(default_factory=lambda: np.zeros((6, 6)))

    def __post_init__(self) -> None:
        g = checks.as_covariance(f"{self.name}.growth", self.growth)
        g.setflags(write=False)
        object.__setattr__(self, "growth", g)
        if self.max_age_ticks is not None and (int(self.max_age_ticks) != self.max_age_ticks or self.max_age_ticks < 0):
            raise InputError(f"{self.name}.max_age_ticks: expected a whole number >= 0 or None, got {self.max_age_ticks!r}")


@dataclass(frozen=True, eq=False)
class Estimate:
    """One output of the estimator: the hole in the peg frame, its uncertainty and how it stands.

    The chain's object frame (``object_frame``, the hole in a trial) in its output frame
    (``frame``, the peg), as the estimator compounded it at ``tick``.

    Attributes
    ----------
    T_peg_hole_est : array (4, 4) or None
        ``T_frame_object``, the estimated pose [m]; None when ``MISSING``.
    cov_hole : array (6, 6) or None
        Covariance of its right error in the object (hole) frame,
        ``T_peg_hole_true = T_peg_hole_est exp(hat(xi))``, ``xi = [rho, phi]`` [m^2, m rad, rad^2];
        None when ``MISSING``.
    precision : array (6, 6)
        The safeguarded inverse ``(cov_hole + Sigma_floor)^-1`` (module docstring); zeros when
        ``MISSING``.
    flags : Flag
        The union of the links' conditions at ``tick``.
    tick : int
        The clock tick of the output.
    ages : tuple of int
        Each link's age in ticks (-1: never received).
    frame, object_frame : str
        The output and object frames (default ``"peg"`` and ``"hole"``).

    Arrays are validated (shape, finite; the pose rigid, the covariance symmetric PSD) and read-only;
    the pose and covariance are present exactly when ``MISSING`` is not set.
    """

    T_peg_hole_est: Array | None
    cov_hole: Array | None
    precision: Array
    flags: Flag
    tick: int
    ages: tuple[int, ...] = ()
    frame: str = "peg"
    object_frame: str = "hole"

    def __post_init__(self) -> None:
        if isinstance(self.tick, bool) or not isinstance(self.tick, (int, np.integer)):
            raise InputError(f"tick: expected an integer tick count, got {self.tick!r}")
        try:
            flags = Flag(self.flags)
        except (TypeError, ValueError):
            raise InputError(f"flags: expected estimator Flag bits, got {self.flags!r}") from None
        missing = bool(flags & Flag.MISSING)
        T, C = self.T_peg_hole_est, self.cov_hole
        if missing != (T is None) or missing != (C is None):
            raise InputError(f"T_peg_hole_est, cov_hole: expected both None exactly when MISSING is flagged, got "
                             f"flags {flags!r}, T_peg_hole_est {'None' if T is None else 'given'}, "
                             f"cov_hole {'None' if C is None else 'given'}")
        if T is not None and C is not None:
            T = checks.as_transform("T_peg_hole_est", T)
            C = checks.as_covariance("cov_hole", C)
        P = checks.as_float_array("precision", self.precision, (6, 6))
        for a in (T, C, P):
            if a is not None:
                a.setflags(write=False)
        ages = tuple(self.ages)
        if not all(isinstance(a, (int, np.integer)) and not isinstance(a, bool) and a >= -1 for a in ages):
            raise InputError(f"ages: expected whole numbers of ticks >= -1, got {self.ages!r}")
        for name in ("frame", "object_frame"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise InputError(f"{name}: expected a frame name, got {getattr(self, name)!r}")
        for name, value in (("T_peg_hole_est", T), ("cov_hole", C), ("precision", P), ("flags", flags),
                            ("tick", int(self.tick)), ("ages", tuple(int(a) for a in ages))):
            object.__setattr__(self, name, value)

    @classmethod
    def _trusted(cls, T_peg_hole_est: Array | None, cov_hole: Array | None, precision: Array, flags: Flag,
                 tick: int, ages: tuple[int, ...], frame: str, object_frame: str) -> Estimate:
        """The same value without the checks (a few us a call on the 100 Hz path), for read-only arrays
        the estimator has just made and shares with nobody."""
        out = object.__new__(cls)
        out.__dict__.update(T_peg_hole_est=T_peg_hole_est, cov_hole=cov_hole, precision=precision, flags=flags,
                            tick=tick, ages=ages, frame=frame, object_frame=object_frame)
        return out

    @property
    def valid(self) -> bool:
        """The one validity rule: there is a pose (no link ``MISSING``) and no link is ``STALE``.

        A camera reporting ``NOT_FOUND`` (its last pose kept, ageing) or a rejected delivery does not
        make an estimate invalid; a stale link does, until it is fresh again. The guidance takes only
        valid estimates (it fades otherwise) and a trial's ``est_valid`` signal is this property.
        """
        return not (self.flags._value_ & _INVALID_BITS)

    @property
    def stale(self) -> bool:
        """True when some link is older than its limit (``STALE``)."""
        return bool(self.flags & Flag.STALE)

    @property
    def pose(self) -> UncertainPose | None:
        """The estimate as a validated :class:`UncertainPose` ``frame -> object_frame``, or None."""
        if self.T_peg_hole_est is None or self.cov_hole is None:
            return None
        return UncertainPose(self.T_peg_hole_est, self.cov_hole, self.frame, self.object_frame)


class ChainEstimator:
    """Fixed-rate compounding of a chain of sources.

    Parameters
    ----------
    links : sequence of LinkSpec
        From the chain's first frame to the object, each child the next one's parent.
    rate_hz : float
        Output rate; must divide the 1 kHz clock (default 100 Hz, period 10 ticks).
    output_frame : str, optional
        A parent frame of the chain: the output is ``T_output_object`` (default: the first frame).
    method : {"first_order", "fourth_order"}
    backend : {"numba", "numpy"}
        The compiled tick (:mod:`._kernels`, first order: the uncertainty layer's compiled compound)
        or the numpy reference (:mod:`shared_control.uncertainty.compound`); the two agree to
        round-off (relative 1e-12 of the covariance's largest entry), not bit for bit. Fourth order
        uses the uncertainty layer's compiled or numpy compound likewise.
    floor_translation, floor_rotation : float
        The precision safeguard's ``s_t`` [m] and ``s_r`` [rad].
    """

    def __init__(
        self,
        links: Sequence[LinkSpec],
        rate_hz: float = 100.0,
        output_frame: str | None = None,
        method: str = "first_order",
        backend: str = "numba",
        floor_translation: float = 1e-6,
        floor_rotation: float = 1e-6,
    ) -> None:
        if len(links) == 0:
            raise InputError("links: the chain needs at least one link")
        for a, b in zip(links[:-1], links[1:]):
            if a.child != b.parent:
                raise InputError(f"links: {a.name} ends in frame {a.child!r} but {b.name} starts in {b.parent!r}")
        names = [lk.name for lk in links]
        if len(set(names)) != len(names):
            raise InputError(f"links: source names must be unique, got {names}")
        parents = [lk.parent for lk in links]
        frame = parents[0] if output_frame is None else output_frame
        if frame not in parents:
            raise InputError(f"output_frame: {frame!r} is not a frame of the chain; allowed: {', '.join(parents)}")
        if method not in ("first_order", "fourth_order"):
            raise InputError(f"method: unknown propagation {method!r}; allowed: 'first_order', 'fourth_order'")
        if backend not in ("numba", "numpy"):
            raise InputError(f"backend: unknown backend {backend!r}; allowed: 'numba', 'numpy'")
        checks.as_positive("floor_translation", floor_translation)
        checks.as_positive("floor_rotation", floor_rotation)
        self.period = whole_ticks("rate_hz", rate_hz, unit="Hz")
        self.method = method
        self.backend = backend
        self.links = tuple(links)
        self.first = parents.index(frame)
        self.output_frame = frame
        self.object_frame = links[-1].child
        n = len(links)
        self._Ts = np.tile(np.eye(4), (n, 1, 1))
        self._covs = np.zeros((n, 6, 6))
        self._ages_i = np.zeros(n, dtype=np.int64)
        self._state = np.zeros((n, STATE_WIDTH), dtype=np.int64)  # the sources' state rows (views)
        self._src = [Source(lk.name, lk.parent, lk.child, self._Ts[k], self._covs[k], self._state[k])
                     for k, lk in enumerate(links)]
        self.sources = {s.name: s for s in self._src}
        self._growth = np.ascontiguousarray(np.stack([lk.growth for lk in links]) / CLOCK_HZ)  # per tick
        self._max_age = np.array([-1 if lk.max_age_ticks is None else int(lk.max_age_ticks) for lk in links],
                                 dtype=np.int64)
        self._floor = np.diag([floor_translation**2] * 3 + [floor_rotation**2] * 3)
        self._block: Array
        self._slot: int
        self._new_block()
        from shared_control.estimation import _kernels as EK

        self._read = EK.read_sources
        self._grow = EK.grown_into
        self._kernel = None
        if backend == "numba" and method == "first_order":
            self._kernel = EK.tick_chain
            self._kernel_args = (self._Ts, self._covs, self._state, self._max_age, self._ages_i,
                                 self._growth, self._floor, self.first)

    def publish(self, name: str, sample: Sample, now: int) -> Flag:
        """Deliver a sample to source ``name`` at tick ``now``."""
        try:
            src = self.sources[name]
        except KeyError:
            raise InputError(f"name: no source {name!r}; sources are {', '.join(self.sources)}") from None
        return src.publish(sample, now)

    def due(self, now: int) -> bool:
        """True on the estimator's ticks (multiples of its period)."""
        return now % self.period == 0

    def tick(self, now: int) -> Estimate:
        """Compound the latest samples as of tick ``now`` (call on :meth:`due` ticks)."""
        i = self._next_row()
        if self._kernel is not None:  # the sources' bookkeeping and the compound in one compiled call
            bits = self._kernel(*self._kernel_args, now, False, 0.0, 0.0, self._block, i)
        else:
            bits = self._tick_numpy(now, i)
        return self._output(bits, now, i)

    def tick_grown(self, now: int, var_t: float, var_r: float) -> tuple[Estimate, Estimate]:
        """:meth:`tick`'s output at ``now`` and the same output grown as by :meth:`grown`
        (``diag(var_t I_3, var_r I_3)``, [m^2], [rad^2], both >= 0); the second is the first itself when
        both are 0 or the output has no pose.

        The numba first-order backend does both in one compiled call
        (:func:`~shared_control.estimation._kernels.tick_chain`), with the same arithmetic as
        :meth:`tick` then :meth:`grown`.
        """
        grow = var_t > 0.0 or var_r > 0.0
        if self._kernel is None:
            out = self.tick(now)
            return out, (self.grown(out, var_t, var_r) if grow else out)
        i = self._next_row()
        bits = self._kernel(*self._kernel_args, now, grow, float(var_t), float(var_r), self._block, i)
        out = self._output(bits, now, i)
        if not grow or bits & _MISSING:
            return out, out
        return out, Estimate._trusted(out.T_peg_hole_est, self._views_grown_cov[i], self._views_grown_P[i], out.flags,
                                      now, out.ages, self.output_frame, self.object_frame)

    def _next_row(self) -> int:
        """The block row of the next output (a new block when this one is full)."""
        i = self._slot
        if i == OUTPUT_BLOCK:
            self._new_block()
            i = 0
        self._slot = i + 1
        return i

    def _tick_numpy(self, now: int, i: int) -> int:
        """The tick of the numpy backend and of the fourth order into row ``i``; returns the flag bits."""
        bits = self._read(self._state, self._max_age, now, self._ages_i)
        if not bits & _MISSING:
            f = self.first
            grown = self._covs[f:] + self._ages_i[f:, None, None] * self._growth[f:]
            if self.method == "first_order":
                T, cov = compound_chain_first_order(self._Ts[f:], grown)
                cov = 0.5 * (cov + cov.T)
            else:  # compiled, whatever the backend
                T, cov = compound_chain_fourth_order(self._Ts[f:], grown)
            w = self._block[i]
            w[:16], w[16:52], w[52:88] = T.ravel(), cov.ravel(), self.precision(cov).ravel()
        return bits

    def _output(self, bits: int, now: int, i: int) -> Estimate:
        """The output of flag bits ``bits`` at ``now`` from block row ``i``."""
        ages = tuple(self._ages_i.tolist())
        if bits & _MISSING:
            P = np.zeros((6, 6))
            P.setflags(write=False)
            return Estimate._trusted(None, None, P, _FLAGS[bits], now, ages, self.output_frame, self.object_frame)
        return Estimate._trusted(self._views_T[i], self._views_cov[i], self._views_P[i], _FLAGS[bits], now, ages,
                                 self.output_frame, self.object_frame)

    def _new_block(self) -> None:
        """Room for the next OUTPUT_BLOCK outputs: one (OUTPUT_BLOCK, BLOCK_WIDTH) array written only
        by :meth:`tick` and :meth:`tick_grown`, each row once, and read-only views of every row's T
        (OUTPUT_BLOCK, 4, 4), cov, P, grown cov and grown P (OUTPUT_BLOCK, 6, 6), made here rather
        than allocated and locked one by one on every tick (an output's arrays index them: views
        too). An output keeps its block alive; a row is never written again once it is handed out."""
        W = np.empty((OUTPUT_BLOCK, BLOCK_WIDTH))
        R = W.view()
        R.setflags(write=False)
        self._block = W
        self._slot = 0
        n = OUTPUT_BLOCK
        self._views_T = R[:, :16].reshape(n, 4, 4)
        self._views_cov, self._views_P = R[:, 16:52].reshape(n, 6, 6), R[:, 52:88].reshape(n, 6, 6)
        self._views_grown_cov, self._views_grown_P = R[:, 88:124].reshape(n, 6, 6), R[:, 124:].reshape(n, 6, 6)

    def grown(self, out: Estimate, var_t: float, var_r: float) -> Estimate:
        """``out`` with its covariance grown by ``diag(var_t I_3, var_r I_3)`` (its object frame,
        [m^2], [rad^2]) and the precision of the grown covariance; ``out`` itself when it has no pose.

        The numba backend grows it and inverts in one compiled call
        (:func:`~shared_control.estimation._kernels.grown_into`, the precision of the compiled tick),
        the numpy backend with :meth:`precision`; the arrays are fresh and read-only.
        """
        C0 = out.cov_hole
        if C0 is None:
            return out
        W = np.empty((2, 6, 6))
        if self.backend == "numba":
            self._grow(C0, float(var_t), float(var_r), self._floor, W[0], W[1])
        else:
            W[0] = C0
            W[0][(0, 1, 2), (0, 1, 2)] += var_t
            W[0][(3, 4, 5), (3, 4, 5)] += var_r
            W[1] = self.precision(W[0])
        W.setflags(write=False)
        return Estimate._trusted(out.T_peg_hole_est, W[0], W[1], out.flags, out.tick, out.ages, out.frame,
                                 out.object_frame)

    def precision(self, cov: ArrayLike) -> Array:
        """``(Sigma + Sigma_floor)^-1`` via Cholesky (see the module docstring)."""
        L = np.linalg.cholesky(np.asarray(cov) + self._floor)
        Li = np.linalg.inv(L)
        return Li.T @ Li
