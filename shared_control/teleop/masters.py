"""Master devices: a 1-DoF force-reflecting joystick and a 6-DoF impedance-type device.

Both are integrated at the haptic rate (1 kHz default) with the exact sampled-data propagation of
:mod:`shared_control.teleop._axis`: the motor force (or torque) commanded at a tick is held until
the next one, the device's mass and damping and the operator's hand impedance are integrated
exactly over the tick, Coulomb friction implicitly (stick-slip without ``sign(0)``).

The operator's hand couples to the handle through a force (:class:`Hand`): a spring-damper towards
an anchor plus a feed-forward force. A scripted operator can hold (stiffness and damping around the
anchor), push (feed-forward force) or let go (:data:`LET_GO`).

Limits, as documented per device:

- motor force saturation: the commanded force is clipped to ``max_force_N`` (for the 6-DoF
  device the force *vector* is scaled down to that norm, keeping its direction; torque likewise);
- range / workspace limits are inelastic mechanical stops: the position is projected back onto the
  range (box, sphere or cylinder) and the velocity's outward normal component is removed;
- angle limits (6-DoF): each component of the wrist's rotation vector ``log(R)`` is held within
  +- its limit, the angular velocity about that axis is zeroed when it points outwards (gimbal stops
  approximated on the rotation vector);
- encoder quantisation: ``position_measured`` is the true position rounded to the resolution.

Presets (:func:`load_presets`) live in ``presets/masters.toml`` with their sources; numbers that
no data sheet gives are labelled there as estimates.
"""

from __future__ import annotations

import functools
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from shared_control.errors import DataFileError, InputError
from shared_control.record import RecordBlock
from shared_control.teleop import _kernels as K
from shared_control.teleop._axis import ExactAxis

#: Default haptic tick [s] (1 kHz).
HAPTIC_TICK_S = 1e-3


class Hand(NamedTuple):
    """The operator's hand on a 1-DoF handle for one tick: ``F = force + k (anchor - x) - b x'``.

    ``force`` [N], ``anchor`` [m], ``stiffness`` [N/m] >= 0, ``damping`` [N s/m] >= 0.
    """

    force: float = 0.0
    anchor: float = 0.0
    stiffness: float = 0.0
    damping: float = 0.0


#: The hand is off the handle.
LET_GO = Hand()


def hold(anchor: float, stiffness: float, damping: float, force: float = 0.0) -> Hand:
    """A hand holding the handle around ``anchor`` with an impedance, optionally pushing."""
    return Hand(float(force), float(anchor), float(stiffness), float(damping))


@dataclass(frozen=True)
class JoystickParams:
    """Parameters of a 1-DoF joystick, linear-equivalent at the grip (SI)."""

    mass_kg: float
    damping_Ns_per_m: float
    coulomb_N: float = 0.0
    range_m: tuple[float, float] = (-math.inf, math.inf)
    max_force_N: float = math.inf
    encoder_m: float = 0.0
    name: str = "custom"

    def __post_init__(self) -> None:
        if not (self.mass_kg > 0 and math.isfinite(self.mass_kg)):
            raise InputError(f"mass_kg: expected a finite number > 0, got {self.mass_kg!r}")
        for key in ("damping_Ns_per_m", "coulomb_N", "encoder_m"):
            v = getattr(self, key)
            if not (v >= 0 and math.isfinite(v)):
                raise InputError(f"{key}: expected a finite number >= 0, got {v!r}")
        if not self.max_force_N > 0:
            raise InputError(f"max_force_N: expected a number > 0, got {self.max_force_N!r}")
        lo, hi = self.range_m
        if not lo < hi:
            raise InputError(f"range_m: expected [low, high] with low < high, got {list(self.range_m)}")


class Joystick1Dof(RecordBlock):
    """A 1-DoF force-reflecting joystick (INTERACT style).

    ``m x'' = sat(F_cmd) + F_hand - b x' - f_c`` with ``|sat(F)| <= max_force_N``, Coulomb friction
    ``f_c`` (implicit, stick-slip), inelastic end stops at ``range_m`` and an encoder of resolution
    ``encoder_m``. The state is one record (``JOYSTICK`` of :mod:`shared_control.teleop._kernels`); the
    tick is :func:`~shared_control.teleop._kernels.joystick_record_step` on it.
    """

    DTYPE = K.JOYSTICK

    def __init__(self, params: JoystickParams, tick_s: float = HAPTIC_TICK_S, x0_m: float = 0.0,
                 v0_m_s: float = 0.0) -> None:
        self.params = params
        self.tick_s = float(tick_s)
        self.axis = ExactAxis(params.mass_kg, tick_s)
        lo, hi = params.range_m
        if not lo <= x0_m <= hi:
            raise InputError(f"x0_m: expected a start inside range_m {list(params.range_m)}, got {x0_m!r}")
        self._new_record()
        j = self.rec
        j["x"], j["v"] = x0_m, v0_m_s
        j["coulomb"], j["max_force"], j["lo"], j["hi"] = params.coulomb_N, params.max_force_N, lo, hi
        j["encoder"] = params.encoder_m
        self._gains: tuple[float, float] | None = None

    position_m = property(lambda self: float(self.rec["x"]), doc="Position [m].")
    velocity_m_s = property(lambda self: float(self.rec["v"]), doc="Velocity [m/s].")
    friction_N = property(lambda self: float(self.rec["friction"]), doc="Coulomb friction over the last tick [N].")
    force_applied_N = property(lambda self: float(self.rec["f"]), doc="Motor force after saturation, held over the last tick [N].")
    hand_force_N = property(lambda self: float(self.rec["f_hand"]), doc="Force of the hand on the handle at the end of the last tick [N].")
    saturated = property(lambda self: bool(self.rec["saturated"]))
    at_limit = property(lambda self: bool(self.rec["at_limit"]))

    @property
    def position_measured(self) -> float:
        """Encoder reading [m]: the position rounded to ``encoder_m`` (unchanged if 0)."""
        return float(K.quantize(self.rec["x"], self.rec["encoder"]))

    def hold(self, hand: Hand) -> None:
        """The exact step's coefficients for the hand's gains (recomputed only when they change)."""
        gains = (hand.stiffness, hand.damping)
        if gains != self._gains:
            self.rec["lin"] = self.axis.coefficients(hand.stiffness, self.params.damping_Ns_per_m + hand.damping)
            self._gains = gains

    def step(self, force_command_N: float, hand: Hand = LET_GO) -> None:
        """Advance one tick with the motor force ``force_command_N`` held, the hand as given."""
        self.hold(hand)
        K.joystick_record_step(self.rec, float(force_command_N), float(hand.force), float(hand.anchor),
                               float(hand.stiffness), float(hand.damping))


class Hand6(NamedTuple):
    """The operator's hand on a 6-DoF handle: translational and rotational spring-dampers + wrench.

    ``force`` (3,) [N] and ``torque`` (3,) [N m] in the device base frame; ``anchor_p`` (3,) [m] and
    ``anchor_R`` (3, 3) the hand's rest pose in the base frame; translational stiffness [N/m] and
    damping [N s/m], rotational stiffness [N m/rad] and damping [N m s/rad].
    """

    force: NDArray[np.float64]
    torque: NDArray[np.float64]
    anchor_p: NDArray[np.float64]
    anchor_R: NDArray[np.float64]
    stiffness: float = 0.0
    damping: float = 0.0
    rot_stiffness: float = 0.0
    rot_damping: float = 0.0


def let_go6() -> Hand6:
    """The hand off a 6-DoF handle."""
    z = np.zeros(3)
    return Hand6(z, z, z, np.eye(3))


WORKSPACE_SHAPES = ("box", "sphere", "cylinder")


@dataclass(frozen=True)
class Impedance6Params:
    """Parameters of a 6-DoF impedance-type device (sigma.7 / omega class), SI.

    ``workspace`` is ``"box"`` (``workspace_m`` = 3 half-extents), ``"sphere"`` ([radius]) or
    ``"cylinder"`` about z ([radius, half-height]), centred on the home position.
    ``angle_limits_rad`` (3,) bound each component of the rotation vector ``log(R)``.
    """

    mass_kg: float
    inertia_kgm2: float
    damping_Ns_per_m: float
    damping_Nms_per_rad: float
    workspace: str
    workspace_m: tuple[float, ...]
    angle_limits_rad: tuple[float, float, float]
    max_force_N: float
    max_torque_Nm: float
    resolution_m: float = 0.0
    resolution_rad: float = 0.0
    name: str = "custom"

    def __post_init__(self) -> None:
        for key in ("mass_kg", "inertia_kgm2"):
            v = getattr(self, key)
            if not (v > 0 and math.isfinite(v)):
                raise InputError(f"{key}: expected a finite number > 0, got {v!r}")
        for key in ("damping_Ns_per_m", "damping_Nms_per_rad", "max_force_N", "max_torque_Nm",
                    "resolution_m", "resolution_rad"):
            v = getattr(self, key)
            if not v >= 0:
                raise InputError(f"{key}: expected a number >= 0, got {v!r}")
        want = {"box": 3, "sphere": 1, "cylinder": 2}
        if self.workspace not in want:
            raise InputError(f"workspace: unknown shape {self.workspace!r}; allowed: {', '.join(WORKSPACE_SHAPES)}")
        if len(self.workspace_m) != want[self.workspace] or not all(w > 0 for w in self.workspace_m):
            raise InputError(
                f"workspace_m: a {self.workspace} needs {want[self.workspace]} positive sizes, got {list(self.workspace_m)}"
            )
        if len(self.angle_limits_rad) != 3 or not all(0 < a <= math.pi for a in self.angle_limits_rad):
            raise InputError(f"angle_limits_rad: expected 3 limits in (0, pi], got {list(self.angle_limits_rad)}")


class Impedance6Dof(RecordBlock):
    """A 6-DoF impedance-type master: ``m p'' = F``, ``J w' = tau`` (isotropic), in its base frame.

    Translation per axis as :class:`Joystick1Dof` (no dry friction); rotation with the angular
    velocity ``w`` in the base frame, ``R+ = exp(dtheta) R`` with ``dtheta`` the exact rotation of the
    damped inertia under the held torque (the hand's rotational spring is sampled at the tick).
    The state, the hand held and the step's coefficients are one record (``MASTER6`` of
    :mod:`shared_control.teleop._kernels`); the tick is
    :func:`~shared_control.teleop._kernels.master6_step` on it.
    """

    DTYPE = K.MASTER6

    def __init__(self, params: Impedance6Params, tick_s: float = HAPTIC_TICK_S) -> None:
        self.params = params
        self.tick_s = float(tick_s)
        self._lin = ExactAxis(params.mass_kg, tick_s)
        self._rot = ExactAxis(params.inertia_kgm2, tick_s)
        self._new_record()
        m = self.rec
        m["R"] = m["R_meas"] = np.eye(3)
        m["workspace"] = WORKSPACE_SHAPES.index(params.workspace)
        m["workspace_m"][:len(params.workspace_m)] = params.workspace_m
        m["angle_limits"] = params.angle_limits_rad
        m["max_force"], m["max_torque"] = params.max_force_N, params.max_torque_Nm
        m["resolution_m"], m["resolution_rad"] = params.resolution_m, params.resolution_rad
        self._gains: tuple[float, float, float] | None = None
        self._hand: Hand6 | None = None
        self.hold(None)

    # state, read from the record (copies)
    position_m = property(lambda self: self.rec["p"].copy(), doc="Position [m], base frame (3,).")
    velocity_m_s = property(lambda self: self.rec["v"].copy(), doc="Velocity [m/s] (3,).")
    R = property(lambda self: self.rec["R"].copy(), doc="Handle orientation (3, 3).")
    omega_rad_s = property(lambda self: self.rec["w"].copy(), doc="Angular velocity [rad/s], base frame.")
    force_applied_N = property(lambda self: self.rec["f"].copy(), doc="Motor force after saturation.")
    torque_applied_Nm = property(lambda self: self.rec["t"].copy(), doc="Motor torque after saturation.")
    hand_force_N = property(lambda self: self.rec["f_hand"].copy(), doc="Force of the hand on the handle.")
    force_saturated = property(lambda self: bool(self.rec["force_saturated"]))
    torque_saturated = property(lambda self: bool(self.rec["torque_saturated"]))
    at_workspace_limit = property(lambda self: bool(self.rec["at_workspace_limit"]))
    at_angle_limit = property(lambda self: bool(self.rec["at_angle_limit"]))

    def pose_measured(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(p, R)`` as the encoders report them: position per axis and rotation vector rounded."""
        return self.rec["p_meas"].copy(), self.rec["R_meas"].copy()

    def hold(self, hand: Hand6 | None) -> None:
        """The hand on the handle from now on (``None``: let go): its wrench, anchor and gains into the
        record, the exact step's coefficients recomputed when the gains change."""
        h = self.rec["hand"]
        if hand is None:
            z = np.zeros(3)
            K.master6_set_hand(self.rec, z, z, z, np.eye(3), 0.0)
            gains = (0.0, 0.0, 0.0)
        else:
            K.master6_set_hand(self.rec, np.asarray(hand.force, dtype=float), np.asarray(hand.torque, dtype=float),
                               np.asarray(hand.anchor_p, dtype=float), np.asarray(hand.anchor_R, dtype=float),
                               float(hand.rot_stiffness))
            gains = (float(hand.stiffness), float(hand.damping), float(hand.rot_damping))
        if gains != self._gains:
            k, b, br = gains
            p = self.params
            h["k"], h["b"], h["b_rot"] = k, b, br
            self.rec["lin"] = self._lin.coefficients(k, p.damping_Ns_per_m + b)
            self.rec["rot"] = self._rot.coefficients(0.0, p.damping_Nms_per_rad + br)
            self._gains = gains
        self._hand = hand

    @property
    def hand_gains(self) -> tuple[float, float, float] | None:
        """``(stiffness, damping, rot_damping)`` of the hand whose coefficients the record holds."""
        return self._gains

    def step(self, force_N: NDArray[np.float64], torque_Nm: NDArray[np.float64], hand: Hand6 | None = None) -> None:
        """Advance one tick with motor ``force_N`` (3,) and ``torque_Nm`` (3,) held, base frame, the hand
        as given (taken with :meth:`hold` when it is another object than the last)."""
        if hand is not self._hand or hand is None:
            self.hold(hand)
        K.master6_step(self.rec, np.asarray(force_N, dtype=np.float64), np.asarray(torque_Nm, dtype=np.float64))


def load_presets() -> dict[str, JoystickParams | Impedance6Params]:
    """All presets of ``presets/masters.toml`` by name (``"interact"``, ``"sigma7"``, ``"omega6"``)."""
    name = "presets/masters.toml"
    text = resources.files("shared_control.teleop").joinpath(name).read_text()
    data = tomllib.loads(text)
    out: dict[str, JoystickParams | Impedance6Params] = {}
    try:
        for key, d in data.get("joystick", {}).items():
            out[key] = JoystickParams(
                mass_kg=d["mass_kg"], damping_Ns_per_m=d["damping_Ns_per_m"], coulomb_N=d["coulomb_N"],
                range_m=tuple(d["range_m"]), max_force_N=d["max_force_N"], encoder_m=d["encoder_m"], name=key,
            )
        for key, d in data.get("impedance6", {}).items():
            out[key] = Impedance6Params(
                mass_kg=d["mass_kg"], inertia_kgm2=d["inertia_kgm2"], damping_Ns_per_m=d["damping_Ns_per_m"],
                damping_Nms_per_rad=d["damping_Nms_per_rad"], workspace=d["workspace"],
                workspace_m=tuple(d["workspace_m"]),
                angle_limits_rad=(math.radians(d["angle_limits_deg"][0]), math.radians(d["angle_limits_deg"][1]),
                                  math.radians(d["angle_limits_deg"][2])),
                max_force_N=d["max_force_N"], max_torque_Nm=d["max_torque_Nm"], resolution_m=d["resolution_m"],
                resolution_rad=math.radians(d["resolution_deg"]), name=key,
            )
    except KeyError as exc:
        raise DataFileError(f"{name}: preset {key!r} lacks key {exc.args[0]!r}") from None
    return out


@functools.cache
def _package_presets() -> dict[str, JoystickParams | Impedance6Params]:
    """:func:`load_presets` read once per process (package data; the values are frozen)."""
    return load_presets()


def preset(name: str) -> JoystickParams | Impedance6Params:
    """One preset by name; an unknown name is refused with the list of known ones."""
    presets = _package_presets()
    if name not in presets:
        raise InputError(f"master preset: unknown name {name!r}; allowed: {', '.join(sorted(presets))}")
    return presets[name]
