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

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from shared_control.errors import DataFileError, InputError
from shared_control.teleop import _kernels as K

_EYE9 = np.eye(3).ravel()
_EYE9.setflags(write=False)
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


class Joystick1Dof:
    """A 1-DoF force-reflecting joystick (INTERACT style).

    ``m x'' = sat(F_cmd) + F_hand - b x' - f_c`` with ``|sat(F)| <= max_force_N``, Coulomb friction
    ``f_c`` (implicit, stick-slip), inelastic end stops at ``range_m`` and an encoder of resolution
    ``encoder_m``. The tick is the compiled :func:`shared_control.teleop._kernels.joystick_step`
    (compiled loops call it too).
    """

    def __init__(self, params: JoystickParams, tick_s: float = HAPTIC_TICK_S, x0_m: float = 0.0) -> None:
        self.params = params
        self.tick_s = float(tick_s)
        self._axis = ExactAxis(params.mass_kg, tick_s)
        lo, hi = params.range_m
        if not lo <= x0_m <= hi:
            raise InputError(f"x0_m: expected a start inside range_m {list(params.range_m)}, got {x0_m!r}")
        self.position_m = float(x0_m)
        self.velocity_m_s = 0.0
        self.force_applied_N = 0.0  #: motor force after saturation, held over the last tick
        self.hand_force_N = 0.0  #: force of the hand on the handle at the end of the last tick
        self.friction_N = 0.0
        self.saturated = False
        self.at_limit = False

    @property
    def position_measured(self) -> float:
        """Encoder reading [m]: the position rounded to ``encoder_m`` (unchanged if 0)."""
        q = self.params.encoder_m
        return round(self.position_m / q) * q if q > 0.0 else self.position_m

    def step(self, force_command_N: float, hand: Hand = LET_GO) -> None:
        """Advance one tick with the motor force ``force_command_N`` held, the hand as given."""
        p = self.params
        pxx, pxv, pvx, pvv, gx, gv = self._axis.coefficients(hand.stiffness, p.damping_Ns_per_m + hand.damping)
        lo, hi = p.range_m
        (self.position_m, self.velocity_m_s, self.friction_N, self.force_applied_N, self.hand_force_N, self.saturated,
         self.at_limit) = K.joystick_step(pxx, pxv, pvx, pvv, gx, gv, self.position_m, self.velocity_m_s,
                                          force_command_N, hand.force, hand.anchor, hand.stiffness, hand.damping,
                                          float(p.coulomb_N), float(p.max_force_N), float(lo), float(hi))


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


class Impedance6Dof:
    """A 6-DoF impedance-type master: ``m p'' = F``, ``J w' = tau`` (isotropic), in its base frame.

    Translation per axis as :class:`Joystick1Dof` (no dry friction); rotation with the angular
    velocity ``w`` in the base frame, ``R+ = exp(dtheta) R`` with ``dtheta`` the exact rotation of the
    damped inertia under the held torque (the hand's rotational spring is sampled at the tick).
    The tick runs in the compiled kernel :func:`shared_control.teleop._kernels.master6_tick`; the
    state lives in one vector (layout ``M_*`` there) and the attributes below read it.
    """

    def __init__(self, params: Impedance6Params, tick_s: float = HAPTIC_TICK_S) -> None:
        self.params = params
        self.tick_s = float(tick_s)
        self._lin = ExactAxis(params.mass_kg, tick_s)
        self._rot = ExactAxis(params.inertia_kgm2, tick_s)
        S = np.zeros(K.M_SIZE)
        S[K.M_R:K.M_R + 9] = np.eye(3).ravel()
        S[K.M_RM:K.M_RM + 9] = np.eye(3).ravel()
        S[K.M_SHAPE] = WORKSPACE_SHAPES.index(params.workspace)
        S[K.M_WS:K.M_WS + len(params.workspace_m)] = params.workspace_m
        S[K.M_ANG:K.M_ANG + 3] = params.angle_limits_rad
        S[K.M_FMAX], S[K.M_TMAX] = params.max_force_N, params.max_torque_Nm
        S[K.M_RES], S[K.M_RESR] = params.resolution_m, params.resolution_rad
        self._S = S
        self._hand_key: Hand6 | None = None
        self._H = np.zeros(K.H_SIZE)
        self._C = np.zeros(K.C_SIZE)
        self._hand_b = 0.0
        self._coef_key: tuple | None = None
        self._zero = np.zeros(3)

    # state, read from the vector (copies)
    position_m = property(lambda self: self._S[K.M_P:K.M_P + 3].copy(), doc="Position [m], base frame (3,).")
    velocity_m_s = property(lambda self: self._S[K.M_V:K.M_V + 3].copy(), doc="Velocity [m/s] (3,).")
    R = property(lambda self: self._S[K.M_R:K.M_R + 9].reshape(3, 3).copy(), doc="Handle orientation (3, 3).")
    omega_rad_s = property(lambda self: self._S[K.M_W:K.M_W + 3].copy(), doc="Angular velocity [rad/s], base frame.")
    force_applied_N = property(lambda self: self._S[K.M_F:K.M_F + 3].copy(), doc="Motor force after saturation.")
    torque_applied_Nm = property(lambda self: self._S[K.M_T:K.M_T + 3].copy(), doc="Motor torque after saturation.")
    hand_force_N = property(lambda self: self._S[K.M_HF:K.M_HF + 3].copy(), doc="Force of the hand on the handle.")
    force_saturated = property(lambda self: bool(self._S[K.M_FLAGS]))
    torque_saturated = property(lambda self: bool(self._S[K.M_FLAGS + 1]))
    at_workspace_limit = property(lambda self: bool(self._S[K.M_FLAGS + 2]))
    at_angle_limit = property(lambda self: bool(self._S[K.M_FLAGS + 3]))

    def pose_measured(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(p, R)`` as the encoders report them: position per axis and rotation vector rounded."""
        S = self._S
        return S[K.M_PM:K.M_PM + 3].copy(), S[K.M_RM:K.M_RM + 9].reshape(3, 3).copy()

    def _pack_hand(self, hand: Hand6 | None) -> None:
        """Hand vector and step coefficients; every slot of ``H`` is written, ``C`` only when the gains change."""
        H, C = self._H, self._C
        if hand is None:
            H[:] = 0.0
            H[K.H_R:K.H_R + 9] = _EYE9
            k = b = br = 0.0
        else:
            H[K.H_F:K.H_F + 3] = hand.force
            H[K.H_T:K.H_T + 3] = hand.torque
            H[K.H_P:K.H_P + 3] = hand.anchor_p
            H[K.H_R:K.H_R + 9] = np.asarray(hand.anchor_R, dtype=float).ravel()
            H[K.H_KR] = hand.rot_stiffness
            k, b, br = hand.stiffness, hand.damping, hand.rot_damping
        key = (k, b, br)
        if key != self._coef_key:  # the operator hands a new Hand6 each tick, mostly with the same gains
            p = self.params
            C[0:6] = self._lin.coefficients(k, p.damping_Ns_per_m + b)
            C[6:12] = self._rot.coefficients(0.0, p.damping_Nms_per_rad + br)
            C[12] = k
            self._coef_key = key
        self._hand_b = b
        self._hand_key = hand

    def step(self, force_N: NDArray[np.float64], torque_Nm: NDArray[np.float64], hand: Hand6 | None = None) -> None:
        """Advance one tick with motor ``force_N`` (3,) and ``torque_Nm`` (3,) held, base frame.

        The hand is packed for the kernel only when a different ``Hand6`` object is passed.
        """
        if hand is not self._hand_key or self._hand_key is None:
            self._pack_hand(hand)
        K.master6_tick(self._S, self._C, np.asarray(force_N, dtype=np.float64),
                       np.asarray(torque_Nm, dtype=np.float64), self._H, self._hand_b)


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
                angle_limits_rad=tuple(math.radians(a) for a in d["angle_limits_deg"]),
                max_force_N=d["max_force_N"], max_torque_Nm=d["max_torque_Nm"], resolution_m=d["resolution_m"],
                resolution_rad=math.radians(d["resolution_deg"]), name=key,
            )
    except KeyError as exc:
        raise DataFileError(f"{name}: preset {key!r} lacks key {exc.args[0]!r}") from None
    return out


def preset(name: str) -> JoystickParams | Impedance6Params:
    """One preset by name; an unknown name is refused with the list of known ones."""
    presets = load_presets()
    if name not in presets:
        raise InputError(f"master preset: unknown name {name!r}; allowed: {', '.join(sorted(presets))}")
    return presets[name]
