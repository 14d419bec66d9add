"""Validated, frozen parameters of the remote site: taskboard, contact settings, camera, layout.

Everything is SI (m, rad, N, s, kg). Each dataclass checks itself when built and raises
:class:`~shared_control.errors.ModelBuildError` naming the parameter, the value received and what is
allowed, so an impossible model is refused before MuJoCo sees it. :func:`check_scene` adds the
checks that need more than one dataclass (the peg must be reachable at the hole floor, the contact
margin must stay below the side gap).

Conventions of the taskboard (frame ``hole``): origin at the centre of the hole's entry (the top
face of the walls), z pointing *into* the hole (the insertion direction), x and y along the walls.
``clearance_m`` is the hole width minus the peg width, so the gap on each side of a centred peg is
``clearance_m / 2``. The chamfer is a 45-degree bevel of ``chamfer_m`` on the hole's top edges.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from shared_control.errors import ModelBuildError
from shared_control.sim.kinematics import LWR_DH

#: KUKA LWR 4+ joint torque limits [Nm], joints 1..7: the datasheet values (KUKA "LWR 4+" product
#: specification, max. torque per axis), as commonly cited, e.g. in Jubien, Gautier & Janot, IFAC 2014.
LWR_TORQUE_LIMITS_NM = (176.0, 176.0, 100.0, 100.0, 100.0, 38.0, 38.0)
#: Standard gravity [m/s^2] used by the model.
GRAVITY = 9.81


def _positive(name: str, value: float, *, allow_zero: bool = False, unit: str = "") -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelBuildError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        raise ModelBuildError(f"{name}: must be a finite number {'>= 0' if allow_zero else '> 0'}{unit}, got {value!r}")
    return v


@dataclass(frozen=True)
class Taskboard:
    """The peg and the hole (square peg in a square hole built from boxes).

    Parameters
    ----------
    peg_side_m : side of the square peg cross-section [m] (default 20 mm).
    clearance_m : hole width minus peg width [m], > 0 (INTERACT: 0.15 mm; default 0.5 mm).
    chamfer_m : 45-degree chamfer on the hole's top edges [m], >= 0, at most half the wall and half
        the depth (it is built from boxes rotated 45 degrees that must fit inside the wall).
    depth_m : depth of the hole [m] (INTERACT: 40 mm of insertion; default 40 mm).
    wall_m : thickness of the walls around the hole [m].
    floor_m : thickness of the floor under the hole [m].
    peg_length_m : length of the peg from the flange to its tip [m]; must exceed ``depth_m``.
    peg_mass_kg, board_mass_kg : masses [kg] (peg default: 20 x 20 x 60 mm of aluminium, 65 g).
    friction : Coulomb friction coefficient peg/hole (dry aluminium on aluminium with an oxide
        layer is 0.3-0.6; 0.3 by default).
    """

    peg_side_m: float = 0.020
    clearance_m: float = 0.0005
    chamfer_m: float = 0.0
    depth_m: float = 0.040
    wall_m: float = 0.020
    floor_m: float = 0.010
    peg_length_m: float = 0.060
    peg_mass_kg: float = 0.065
    board_mass_kg: float = 2.0
    friction: float = 0.3

    def __post_init__(self) -> None:
        for name in ("peg_side_m", "depth_m", "wall_m", "floor_m", "peg_length_m", "peg_mass_kg", "board_mass_kg"):
            object.__setattr__(self, name, _positive(f"Taskboard.{name}", getattr(self, name)))
        c = float(self.clearance_m) if isinstance(self.clearance_m, (int, float)) else self.clearance_m
        if not isinstance(c, float) or not math.isfinite(c) or c <= 0.0:
            raise ModelBuildError(
                f"Taskboard.clearance_m: must be > 0 (the hole wider than the peg), got {self.clearance_m!r}"
            )
        object.__setattr__(self, "clearance_m", c)
        ch = _positive("Taskboard.chamfer_m", self.chamfer_m, allow_zero=True)
        object.__setattr__(self, "chamfer_m", ch)
        if 2.0 * ch > self.wall_m:
            raise ModelBuildError(
                f"Taskboard.chamfer_m: {ch:g} m is larger than the wall allows: the 45-deg chamfer needs "
                f"2 * chamfer_m <= wall_m = {self.wall_m:g} m"
            )
        if 2.0 * ch > self.depth_m:
            raise ModelBuildError(
                f"Taskboard.chamfer_m: {ch:g} m is larger than the hole allows: the 45-deg chamfer needs "
                f"2 * chamfer_m <= depth_m = {self.depth_m:g} m"
            )
        if self.peg_length_m <= self.depth_m:
            raise ModelBuildError(
                f"Taskboard.peg_length_m: {self.peg_length_m:g} m must exceed depth_m = {self.depth_m:g} m "
                "(the flange would hit the board before the peg reaches the floor)"
            )
        mu = _positive("Taskboard.friction", self.friction, allow_zero=True)
        object.__setattr__(self, "friction", mu)

    @property
    def hole_side_m(self) -> float:
        """Width of the square hole [m]."""
        return self.peg_side_m + self.clearance_m

    @property
    def side_gap_m(self) -> float:
        """Gap on each side of a centred peg [m]: ``clearance_m / 2``."""
        return 0.5 * self.clearance_m


@dataclass(frozen=True)
class ContactSettings:
    """Simulation and peg/hole contact settings (MuJoCo names; see the MuJoCo docs, "Solver parameters").

    Defaults and the measurements behind them are in :mod:`shared_control.sim.mjcf`.
    """

    timestep_s: float = 0.001
    solref: tuple[float, float] = (0.004, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.95, 0.99, 0.001, 0.5, 2.0)
    #: MuJoCo's ``solreffriction`` of the peg/board pairs (the reference of the friction rows);
    #: ``(0, 0)``: the same as ``solref`` (the geoms then collide as any two geoms do, no explicit pairs).
    solreffriction: tuple[float, float] = (0.0, 0.0)
    margin_m: float = 0.0
    impratio: float = 1.0
    noslip_iterations: int = 5
    integrator: str = "implicitfast"
    cone: str = "elliptic"
    multiccd: bool = True
    #: Peg/board friction: ``"native"`` (MuJoCo's own friction rows, ``condim`` 3 with the cone, solref and
    #: noslip above) or ``"bristle"`` (MuJoCo's normal contact, ``condim`` 1, with the elasto-plastic bristle
    #: friction of :mod:`shared_control.sim.friction`, the default: the native rows make a sliding contact
    #: chatter, see :mod:`shared_control.sim.mjcf`).
    friction_model: str = "bristle"
    #: The bristle's stiffness per unit normal force ``sigma0`` [1/m] (presliding ``mu / sigma0`` at the onset of sliding).
    bristle_stiffness_per_m: float = 1e5
    #: The bristle's damping ratio (1: critically damped with the patch's effective mass).
    bristle_damping_ratio: float = 1.0

    def __post_init__(self) -> None:
        _positive("ContactSettings.timestep_s", self.timestep_s)
        direct = len(self.solref) == 2 and float(self.solref[0]) < 0.0
        if direct:  # MuJoCo's direct form (-stiffness, -damping), per unit of constraint mass
            if not (math.isfinite(float(self.solref[0])) and math.isfinite(float(self.solref[1]))
                    and float(self.solref[1]) <= 0.0):
                raise ModelBuildError(
                    f"ContactSettings.solref: the direct form is (-stiffness, -damping) with stiffness > 0 "
                    f"[1/s^2] and damping >= 0 [1/s], both finite, got {self.solref!r}"
                )
        else:
            if len(self.solref) != 2 or not 2 * self.timestep_s <= float(self.solref[0]):
                raise ModelBuildError(
                    f"ContactSettings.solref: expected (timeconst, dampratio) with timeconst >= 2 * timestep_s "
                    f"= {2 * self.timestep_s:g} s, or (-stiffness, -damping), got {self.solref!r}"
                )
            _positive("ContactSettings.solref[1]", self.solref[1])
        srf = tuple(float(x) for x in self.solreffriction) if len(self.solreffriction) == 2 else None
        if srf is None or not all(math.isfinite(x) for x in srf) or not (
                srf == (0.0, 0.0) or 2 * self.timestep_s <= srf[0] and srf[1] > 0 or srf[0] < 0 and srf[1] <= 0):
            raise ModelBuildError(
                f"ContactSettings.solreffriction: expected (0, 0) (as solref), (timeconst, dampratio) with timeconst "
                f">= 2 * timestep_s = {2 * self.timestep_s:g} s, or (-stiffness, -damping), got {self.solreffriction!r}"
            )
        if len(self.solimp) != 5 or not (0.0 < self.solimp[0] <= self.solimp[1] < 1.0):
            raise ModelBuildError(
                f"ContactSettings.solimp: expected (dmin, dmax, width, midpoint, power) with "
                f"0 < dmin <= dmax < 1, got {self.solimp!r}"
            )
        _positive("ContactSettings.margin_m", self.margin_m, allow_zero=True)
        _positive("ContactSettings.impratio", self.impratio)
        if not isinstance(self.noslip_iterations, int) or not 0 <= self.noslip_iterations <= 100:
            raise ModelBuildError(
                f"ContactSettings.noslip_iterations: expected an integer in [0, 100], got {self.noslip_iterations!r}"
            )
        if self.integrator not in ("implicitfast", "implicit", "Euler", "RK4"):
            raise ModelBuildError(
                f"ContactSettings.integrator: {self.integrator!r}; allowed: implicitfast, implicit, Euler, RK4"
            )
        if self.cone not in ("elliptic", "pyramidal"):
            raise ModelBuildError(f"ContactSettings.cone: {self.cone!r}; allowed: elliptic, pyramidal")
        if self.friction_model not in ("bristle", "native"):
            raise ModelBuildError(f"ContactSettings.friction_model: {self.friction_model!r}; allowed: bristle, native")
        _positive("ContactSettings.bristle_stiffness_per_m", self.bristle_stiffness_per_m, unit=" [1/m]")
        _positive("ContactSettings.bristle_damping_ratio", self.bristle_damping_ratio, allow_zero=True)


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole camera on arm 1, standing in for the stereo sensor and the operator's video camera.

    Square pixels, principal point at the image centre: ``fy = (height/2) / tan(fovy/2) = fx``,
    ``cx = width/2``, ``cy = height/2`` (MuJoCo's camera model).
    """

    width_px: int = 640
    height_px: int = 480
    fovy_deg: float = 45.0
    offset_m: float = 0.05  # along the flange z axis (thesis: Tool1_T_Cam = trans(0, 0, 0.05))

    def __post_init__(self) -> None:
        for name in ("width_px", "height_px"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 16 or v > 4096:
                raise ModelBuildError(f"CameraIntrinsics.{name}: expected an integer in [16, 4096], got {v!r}")
        f = _positive("CameraIntrinsics.fovy_deg", self.fovy_deg)
        if f >= 170.0:
            raise ModelBuildError(f"CameraIntrinsics.fovy_deg: must be < 170, got {f!r}")
        _positive("CameraIntrinsics.offset_m", self.offset_m, allow_zero=True)

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 intrinsic matrix ``K`` [px] (OpenCV convention: x right, y down, z forward)."""
        fy = 0.5 * self.height_px / math.tan(math.radians(self.fovy_deg) / 2.0)
        K = np.array([[fy, 0.0, 0.5 * self.width_px], [0.0, fy, 0.5 * self.height_px], [0.0, 0.0, 1.0]])
        K.setflags(write=False)
        return K


@dataclass(frozen=True)
class CameraPath:
    """Arm 1's scripted camera motion: hold at ``start_distance_m`` or approach the hole.

    The camera looks at the hole's entry from the direction ``view_direction`` (world frame, from the
    hole towards the camera; normalised). ``"approach"`` moves it on the straight line from
    ``start_distance_m`` to ``end_distance_m`` with a minimum-jerk profile between ``start_s`` and
    ``start_s + duration_s``; ``"hold"`` stays at ``start_distance_m``.

    Reach: along the default direction (from above, behind the hole, on arm 1's side) the LWR 4+
    places the camera between 0.13 and 0.92 m from the hole (its wrist joint 6 reaches its 120 deg
    limit beyond); the thesis's 1.5 m (Fig. 4.9) is out of this layout's reach. A path outside the
    reach is refused with a :class:`~shared_control.errors.ModelBuildError` when the world is built.
    """

    kind: str = "hold"
    start_distance_m: float = 0.9
    end_distance_m: float = 0.35
    start_s: float = 0.0
    duration_s: float = 10.0
    view_direction: tuple[float, float, float] = (-0.45, 0.3, 0.84)

    def __post_init__(self) -> None:
        if self.kind not in ("hold", "approach"):
            raise ModelBuildError(f"CameraPath.kind: {self.kind!r}; allowed: hold, approach")
        _positive("CameraPath.start_distance_m", self.start_distance_m)
        _positive("CameraPath.end_distance_m", self.end_distance_m)
        _positive("CameraPath.start_s", self.start_s, allow_zero=True)
        _positive("CameraPath.duration_s", self.duration_s)
        v = np.asarray(self.view_direction, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) < 1e-9:
            raise ModelBuildError(f"CameraPath.view_direction: expected a non-zero 3-vector, got {self.view_direction!r}")


@dataclass(frozen=True)
class Scene:
    """The whole remote site: two LWR 4+ arms ``arm_spacing_m`` apart along world y, the taskboard in front.

    World frame: origin on the deck midway between the arm bases, z up, x towards the taskboard.
    Arm 2 (the slave, holding the peg) stands at ``y = -arm_spacing_m / 2``, arm 1 (the camera) at
    ``+arm_spacing_m / 2``. ``hole_position_m`` is the hole's entry centre in the world frame.
    ``start_height_m`` is the peg tip's starting height above the hole entry (peg pointing down,
    centred), which is also the slave's first setpoint.
    """

    taskboard: Taskboard = field(default_factory=Taskboard)
    contact: ContactSettings = field(default_factory=ContactSettings)
    camera: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    camera_path: CameraPath = field(default_factory=CameraPath)
    arm_spacing_m: float = 0.5
    hole_position_m: tuple[float, float, float] = (0.55, 0.0, 0.12)
    start_height_m: float = 0.02

    def __post_init__(self) -> None:
        _positive("Scene.arm_spacing_m", self.arm_spacing_m)
        _positive("Scene.start_height_m", self.start_height_m, allow_zero=True)
        p = np.asarray(self.hole_position_m, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ModelBuildError(f"Scene.hole_position_m: expected 3 finite numbers, got {self.hole_position_m!r}")
        check_scene(self)


def check_scene(scene: Scene) -> None:
    """Checks across dataclasses: reach of the peg at the hole floor and the contact margin."""
    tb, c = scene.taskboard, scene.contact
    if c.margin_m >= tb.side_gap_m:
        raise ModelBuildError(
            f"ContactSettings.margin_m: {c.margin_m:g} m must be below the side gap clearance_m / 2 = "
            f"{tb.side_gap_m:g} m (a larger margin makes the peg hover on contacts that do not touch)"
        )
    # Peg vertical, tip on the hole floor: the wrist centre (joints 5-7 axes meet there) sits
    # peg_length + d7 above the tip and must be within d3 + d5 of the shoulder (joints 1-3 meet there).
    hole = np.asarray(scene.hole_position_m, dtype=float)
    shoulder = np.array([0.0, -0.5 * scene.arm_spacing_m, LWR_DH.d[0]])
    for what, tip_z in (("the hole floor", hole[2] - tb.depth_m), ("the start", hole[2] + scene.start_height_m)):
        wrist = np.array([hole[0], hole[1], tip_z + tb.peg_length_m + LWR_DH.d[6]])
        dist = float(np.linalg.norm(wrist - shoulder))
        reach = float(LWR_DH.d[2] + LWR_DH.d[4])
        if dist > 0.98 * reach:
            raise ModelBuildError(
                f"Taskboard.peg_length_m: {tb.peg_length_m:g} m puts the wrist {dist:.3f} m from the shoulder "
                f"with the peg tip at {what}; allowed: {0.98 * reach:.3f} m (98 % of the LWR 4+'s {reach:.3f} m "
                "reach, kept from the stretched-out singularity)"
            )
    # Arm 1: the camera looks at the hole along -u; its wrist centre is (distance + offset + d7) u from it.
    path = scene.camera_path
    u = np.asarray(path.view_direction, dtype=float)
    u = u / np.linalg.norm(u)
    shoulder1 = np.array([0.0, 0.5 * scene.arm_spacing_m, LWR_DH.d[0]])
    for name, dist in (("start_distance_m", path.start_distance_m), ("end_distance_m", path.end_distance_m)):
        if name == "end_distance_m" and path.kind == "hold":
            continue
        wrist = hole + (dist + scene.camera.offset_m + LWR_DH.d[6]) * u
        reach_needed = float(np.linalg.norm(wrist - shoulder1))
        if reach_needed > 0.98 * (LWR_DH.d[2] + LWR_DH.d[4]):
            raise ModelBuildError(
                f"CameraPath.{name}: {dist:g} m from the hole along {path.view_direction} puts arm 1's wrist "
                f"{reach_needed:.3f} m from its shoulder; allowed: {0.98 * (LWR_DH.d[2] + LWR_DH.d[4]):.3f} m "
                f"(98 % of the LWR 4+'s {LWR_DH.d[2] + LWR_DH.d[4]:.3f} m reach)"
            )
