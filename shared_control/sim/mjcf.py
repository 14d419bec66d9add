"""The MJCF of the remote site, generated from validated :mod:`shared_control.sim.params`.

Bodies and frames (names used by :mod:`shared_control.sim.world`):

- ``a1_l1 .. a1_l7`` arm 1 (camera), ``a2_l1 .. a2_l7`` arm 2 (slave); body ``aK_li`` is DH frame
  ``i-1`` turned by ``q_i`` about its z axis, so the site ``aK_flange`` is DH frame 7 and forward
  kinematics equals :func:`shared_control.sim.kinematics.forward` (the test checks 1e-9 m).
- ``peg`` (child of ``a2_l7``, rigid): sites ``flange_ft`` (flange frame; force and torque sensors
  ``flange_force``/``flange_torque`` between flange and peg) and ``peg_tip`` (tip centre, flange
  axes: z along the peg, pointing out of the flange).
- ``taskboard`` (fixed to the world, turned -90 deg about z so that arm 2 reaches it with its wrist
  joints near mid-range): site ``hole`` (entry centre, z into the hole, x along world -y) and site
  ``board_ft`` with sensors ``board_force``/``board_torque`` (the world's support of the board).
- ``camera_mount`` (child of ``a1_l7``) with the MuJoCo camera ``camera`` looking along the flange z.

Dynamics: link masses and inertias are plausible, not identified: 15.5 kg of moving links, near the
LWR 4+ datasheet's 16 kg for the whole arm, in a split chosen here (2.7 kg for each of the five big
links, 1.7 and 0.3 kg for the wrist and flange; inertias of solid cylinders 60 mm in radius). Each joint has
an armature of 0.1 kg m^2 standing in for the reflected rotor inertia (plausible for a 1:160
harmonic drive) and 0.5 Nms/rad of viscous friction. Only peg and board geoms collide.

Geom groups (for ``mj_ray``'s ``geomgroup`` filter and the renderer): 0 the taskboard's collision
boxes (``floor``, ``wall0..3``, ``wall0..3_top``, ``chamfer0..3``), 1 the visuals (arms, camera
housing, deck, board stand; they do not collide), 2 the peg (``peg``).

Contact settings (defaults in :class:`~shared_control.sim.params.ContactSettings`) and the
measurements behind them (20 mm square peg, 0.15 mm clearance, 40 mm deep, inserted at 20 mm/s
with 3000 N/m, setpoint 5 mm below the floor: 15 N at rest; ``shared-control bench world
--insertion-grid`` and ``tests/test_world_contact.py`` measure the rest):

- 1 ms step, ``implicitfast``, elliptic friction cone, ``multiccd`` on (box-box pairs use
  MuJoCo's dedicated box-box collider, so it neither helps nor costs here; kept for other shapes).
- Peg/board ``solref = 0.004 1``, ``solimp = 0.95 0.99 0.001 0.5 2``: 16.8 um deepest penetration
  (at the 75 N impact on the floor), 0.47 um at rest, 15.00 N (error 0.01 %). MuJoCo's defaults
  (``solref 0.02 1``, ``solimp 0.9 0.95 0.001 0.5 2``) give 137 um at impact and 24 um at rest,
  comparable to the 75 um side gap.
- Friction (``ContactSettings.friction_model``): ``"bristle"`` by default, the peg/board geoms
  have ``condim 1`` (MuJoCo solves the normal force only) and the friction is the elasto-plastic
  bristle of :mod:`shared_control.sim.friction`, applied by :class:`~shared_control.sim.world.World`
  each tick; ``"native"``: MuJoCo's own friction rows (``condim 3``) (``shared-control bench
  contact`` measures both models). The native rows' known artefact, the reason for the default: a peg sliding
  along a wall chatters (44 % of the contact ticks of a 40 mm slide at 20 mm/s with 2.25 N on
  the wall are new contacts, one tick of ~10 N then 3-4 ticks off the wall; 75 % of the careful
  expert's contact ticks in lab_6dof, seed 1, no guidance). The friction rows, at the normal's
  reference, ask the main solve to stop the slip within a tick and the elliptic cone turns that
  into a normal kick (friction 0: no flicker). A slower friction reference
  (``ContactSettings.solreffriction``, explicit pairs) removes the kick but the friction then no
  longer arrests a slip already under way (noslip enforces the same slow reference): a peg that
  lands sliding skates on the board's top at 50 mm/s under a lateral force below mu x normal, and
  the joystick pressing on the board (tests/test_teleop_transparency.py) ends in a limit cycle of
  700-900 N impacts. The solimp/solref knobs alone, impratio 10, noslip 0, the pyramidal cone and
  ``implicit`` leave the slide's flicker at 36-46 %.
- ``noslip_iterations = 5`` (native friction only; with ``condim 1`` there are no friction rows
  for it): without it a peg wedged at 3 deg creeps into the hole at 0.4 mm/s
  under 120 N (the soft friction constraint slips); with it the wedge holds (drift < 1e-4 N/s).
  It costs about 10 % of ``mj_step`` in contact.
- ``margin = 0``: a margin makes the peg stand off what it touches (0.1 mm of margin left it
  0.2 mm short of the floor; 0.4 mm of margin at a 0.5 mm side gap hung it 0.74 mm above the entry
  at 137 N, a 461 N peak); :func:`~shared_control.sim.params.check_scene` refuses one at or above
  the side gap.
- Friction 0.3 (dry aluminium is 0.3-0.6).
"""

from __future__ import annotations

import numpy as np

from shared_control.sim.kinematics import LWR_DH
from shared_control.sim.params import GRAVITY, LWR_TORQUE_LIMITS_NM, Scene

#: Link masses [kg] of the LWR 4+ links 1..7 (plausible, 15.5 kg; the fixed base is not simulated).
LINK_MASS_KG = (2.7, 2.7, 2.7, 2.7, 2.7, 1.7, 0.3)
#: Centre of mass of each link in its body frame [m] (on the link's axis, see the module docstring).
LINK_COM_M = (
    (0.0, 0.0, 0.20),
    (0.0, 0.10, 0.0),
    (0.0, 0.0, 0.28),
    (0.0, -0.10, 0.0),
    (0.0, 0.0, 0.26),
    (0.0, 0.02, 0.0),
    (0.0, 0.0, 0.055),
)
#: Direction of each link's long axis in its body frame (for the cylinder inertia and the visuals).
_LINK_AXIS = ("z", "y", "z", "y", "z", "y", "z")
_LINK_LENGTH_M = (0.22, 0.2, 0.22, 0.2, 0.2, 0.1, 0.05)
ARMATURE = 0.1  # kg m^2
JOINT_DAMPING = 0.5  # Nm s/rad
_RADIUS_M = 0.06
#: Radii of the visual capsules and spheres of links 1..7 [m] (the LWR narrows towards the wrist).
_VISUAL_RADIUS_M = (0.06, 0.06, 0.055, 0.055, 0.05, 0.045, 0.035)


def _f(x: float) -> str:
    return repr(float(x))


def _v(xs) -> str:
    return " ".join(_f(x) for x in xs)


def _axis_angle_quat(axis: str, angle_rad: float) -> tuple[float, float, float, float]:
    c, s = np.cos(angle_rad / 2.0), np.sin(angle_rad / 2.0)
    return {"x": (c, s, 0.0, 0.0), "y": (c, 0.0, s, 0.0), "z": (c, 0.0, 0.0, s)}[axis]


def _cylinder_inertia(m: float, axis: str, length: float) -> tuple[float, float, float]:
    axial = 0.5 * m * _RADIUS_M**2
    trans = m * (3.0 * _RADIUS_M**2 + length**2) / 12.0
    return {"x": (axial, trans, trans), "y": (trans, axial, trans), "z": (trans, trans, axial)}[axis]


def _arm(prefix: str, base_pos, rgba: str, payload: str, gravcomp: bool) -> str:
    """Nested bodies of one LWR 4+ arm; ``payload`` goes into the last link."""
    gc = ' gravcomp="1"' if gravcomp else ""
    lines = [f'<body name="{prefix}_base" pos="{_v(base_pos)}">',
             f'<geom type="cylinder" size="0.07 0.05" pos="0 0 0.05" rgba="{rgba}" class="visual"/>']
    closing = ["</body>"]
    pos, quat = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)
    for i in range(7):
        lo, hi = np.degrees(LWR_DH.q_min[i]), np.degrees(LWR_DH.q_max[i])
        inertia = _cylinder_inertia(LINK_MASS_KG[i], _LINK_AXIS[i], _LINK_LENGTH_M[i])
        lines.append(f'<body name="{prefix}_l{i + 1}" pos="{_v(pos)}" quat="{_v(quat)}"{gc}>')
        lines.append(
            f'<joint name="{prefix}_j{i + 1}" type="hinge" axis="0 0 1" range="{_f(lo)} {_f(hi)}" limited="true" '
            f'armature="{_f(ARMATURE)}" damping="{_f(JOINT_DAMPING)}"/>'
        )
        lines.append(
            f'<inertial pos="{_v(LINK_COM_M[i])}" mass="{_f(LINK_MASS_KG[i])}" diaginertia="{_v(inertia)}"/>'
        )
        d = LWR_DH.d[i]
        if d > 0:
            lines.append(f'<geom type="capsule" fromto="0 0 0 0 0 {_f(d)}" size="{_f(_VISUAL_RADIUS_M[i])}" rgba="{rgba}" class="visual"/>')
        else:
            lines.append(f'<geom type="sphere" size="{_f(_VISUAL_RADIUS_M[i] + 0.005)}" rgba="{rgba}" class="visual"/>')
        closing.append("</body>")
        # child frame: Tz(d_i) Tx(a_i) Rx(alpha_i)
        pos = (LWR_DH.a[i], 0.0, d)
        quat = _axis_angle_quat("x", LWR_DH.alpha[i])
    lines.append(f'<site name="{prefix}_flange" pos="{_v(pos)}" quat="{_v(quat)}" size="0.005"/>')
    lines.append(payload.format(pos=_v(pos), quat=_v(quat)))
    return "\n".join(lines + closing[::-1])


def _box(name: str, pos, size, rgba: str, quat=None, cls: str = "hole") -> str:
    q = f' quat="{_v(quat)}"' if quat is not None else ""
    return f'<geom name="{name}" class="{cls}" type="box" pos="{_v(pos)}" size="{_v(size)}"{q} rgba="{rgba}"/>'


def _taskboard_geoms(scene: Scene) -> list[str]:
    """Walls, chamfers and floor in the board frame (origin at the entry centre, z up)."""
    tb = scene.taskboard
    w, t, H, ch, fl = 0.5 * tb.hole_side_m, tb.wall_m, tb.depth_m, tb.chamfer_m, tb.floor_m
    rgba = "0.75 0.75 0.78 1"
    out = [_box("floor", (0, 0, -H - 0.5 * fl), (w + t, w + t, 0.5 * fl), rgba)]
    for k, (sx, sy) in enumerate(((1, 0), (-1, 0), (0, 1), (0, -1))):
        along_x = sy != 0  # the +-y walls run along x
        lo = -H
        top = -ch if ch > 0 else 0.0
        # lower (or whole) wall: full thickness, from the floor up to the chamfer
        c = w + 0.5 * t
        half_len = (w + t) if not along_x else w
        pos = (sx * c, sy * c, 0.5 * (lo + top))
        size = (0.5 * t, half_len, 0.5 * (top - lo)) if not along_x else (half_len, 0.5 * t, 0.5 * (top - lo))
        out.append(_box(f"wall{k}", pos, size, rgba))
        if ch > 0:
            # upper part, set back by the chamfer
            c2 = w + ch + 0.5 * (t - ch)
            half_len2 = (w + t) if not along_x else (w + ch)
            pos = (sx * c2, sy * c2, -0.5 * ch)
            size = (0.5 * (t - ch), half_len2, 0.5 * ch) if not along_x else (half_len2, 0.5 * (t - ch), 0.5 * ch)
            out.append(_box(f"wall{k}_top", pos, size, rgba))
            # the bevel: a square bar rotated 45 deg about the wall's length; one face is the chamfer,
            # the diamond cross-section has corners (w, -ch), (w+ch, 0), (w+2ch, -ch), (w+ch, -2ch)
            half = ch / np.sqrt(2.0)
            pos = (sx * (w + ch), sy * (w + ch), -ch)
            if not along_x:
                size, quat = (half, w + ch, half), _axis_angle_quat("y", np.pi / 4)
            else:
                size, quat = (w + ch, half, half), _axis_angle_quat("x", np.pi / 4)
            out.append(_box(f"chamfer{k}", pos, size, "0.85 0.6 0.3 1", quat))
    return out


def build_mjcf(scene: Scene) -> str:
    """The MJCF text of ``scene`` (already validated by its dataclasses)."""
    tb, c, cam = scene.taskboard, scene.contact, scene.camera
    half = 0.5 * scene.arm_spacing_m
    hole = scene.hole_position_m
    peg_payload = (
        '<body name="peg" pos="{pos}" quat="{quat}">'
        f'<site name="flange_ft" size="0.004"/>'
        f'<inertial pos="0 0 {_f(0.5 * tb.peg_length_m)}" mass="{_f(tb.peg_mass_kg)}" '
        f'diaginertia="{_v(_peg_inertia(tb))}"/>'
        f'<geom name="peg" class="peg" type="box" pos="0 0 {_f(0.5 * tb.peg_length_m)}" '
        f'size="{_v((0.5 * tb.peg_side_m, 0.5 * tb.peg_side_m, 0.5 * tb.peg_length_m))}" rgba="0.2 0.4 0.9 1"/>'
        f'<site name="peg_tip" pos="0 0 {_f(tb.peg_length_m)}" size="0.003"/>'
        "</body>"
    )
    cam_payload = (
        '<body name="camera_mount" pos="{pos}" quat="{quat}">'
        '<geom type="box" size="0.03 0.08 0.02" pos="0 0 0.02" rgba="0.1 0.1 0.1 1" class="visual"/>'
        # MuJoCo cameras look along -z with y up: quat (0 1 0 0) = Rx(180 deg) makes the view
        # direction the flange z axis, and the camera frame's (x, -y, -z) the optical frame.
        f'<camera name="camera" pos="0 0 {_f(cam.offset_m)}" quat="0 1 0 0" fovy="{_f(cam.fovy_deg)}" '
        f'resolution="{cam.width_px} {cam.height_px}"/>'
        "</body>"
    )
    mu = tb.friction
    board_com_z = -tb.depth_m / 2
    board_geoms = _taskboard_geoms(scene)
    pairs, peg_col = "", 'contype="1" conaffinity="1"'
    condim = 1 if c.friction_model == "bristle" else 3  # bristle: MuJoCo carries the normal force only
    if tuple(c.solreffriction) != (0.0, 0.0):
        # explicit peg/board pairs carry solreffriction; the peg then takes no part in the dynamic collisions
        peg_col = 'contype="0" conaffinity="0"'
        names = [g.split('"')[1] for g in board_geoms if 'class="hole"' in g]
        pairs = "<contact>\n" + "\n".join(
            f'  <pair geom1="peg" geom2="{n}" condim="{condim}" friction="{_f(mu)} {_f(mu)} 0.005 0.0001 0.0001" '
            f'solref="{_v(c.solref)}" solimp="{_v(c.solimp)}" solreffriction="{_v(c.solreffriction)}" '
            f'margin="{_f(c.margin_m)}"/>' for n in names) + "\n</contact>"
    option = (f'<option timestep="{_f(c.timestep_s)}" integrator="{c.integrator}" cone="{c.cone}" '
              f'impratio="{_f(c.impratio)}" noslip_iterations="{c.noslip_iterations}" gravity="0 0 {_f(-GRAVITY)}">')
    xml = f"""<mujoco model="shared_control_remote_site">
<compiler angle="degree" autolimits="true"/>
{option}
  <flag multiccd="{'enable' if c.multiccd else 'disable'}"/>
</option>
<size memory="8M"/>
<visual><global offwidth="{max(cam.width_px, 640)}" offheight="{max(cam.height_px, 480)}"/></visual>
<default>
  <default class="visual"><geom contype="0" conaffinity="0" group="1" density="0"/></default>
  <default class="hole"><geom contype="1" conaffinity="1" condim="{condim}" friction="{_f(mu)} 0.005 0.0001"
     solref="{_v(c.solref)}" solimp="{_v(c.solimp)}" margin="{_f(c.margin_m)}" density="0"/></default>
  <default class="peg"><geom {peg_col} condim="{condim}" group="2" friction="{_f(mu)} 0.005 0.0001"
     solref="{_v(c.solref)}" solimp="{_v(c.solimp)}" margin="{_f(c.margin_m)}" density="0"/></default>
</default>
<worldbody>
<light pos="0.4 0 1.5" dir="0 0 -1" diffuse="0.8 0.8 0.8"/>
<geom name="deck" type="plane" size="1.5 1.5 0.01" rgba="0.35 0.35 0.38 1" class="visual"/>
{_arm("a1", (0.0, half, 0.0), "0.9 0.55 0.1 1", cam_payload, gravcomp=True)}
{_arm("a2", (0.0, -half, 0.0), "0.95 0.6 0.15 1", peg_payload, gravcomp=False)}
<body name="taskboard" pos="{_v(hole)}" quat="{_v(_axis_angle_quat("z", -np.pi / 2))}">
  <inertial pos="0 0 {_f(board_com_z)}" mass="{_f(tb.board_mass_kg)}" diaginertia="0.01 0.01 0.01"/>
  <site name="board_ft" size="0.004"/>
  <site name="hole" quat="0 1 0 0" size="0.003"/>
  {chr(10).join(board_geoms)}
  <geom type="box" class="visual" pos="0 0 {_f(-0.5 * (hole[2] + tb.depth_m + tb.floor_m))}"
     size="0.03 0.03 {_f(0.5 * (hole[2] - tb.depth_m - tb.floor_m))}" rgba="0.3 0.3 0.3 1"/>
</body>
</worldbody>
{pairs}
<actuator>
{_actuators("a2", "motor")}
{_actuators("a1", "position")}
</actuator>
<sensor>
  <force name="flange_force" site="flange_ft"/>
  <torque name="flange_torque" site="flange_ft"/>
  <force name="board_force" site="board_ft"/>
  <torque name="board_torque" site="board_ft"/>
</sensor>
</mujoco>
"""
    return xml


#: Joint servo gains of arm 1's position actuators [Nm/rad], [Nm s/rad] (stiff enough to hold a camera still).
CAMERA_KP = (2500.0, 2500.0, 1500.0, 1500.0, 800.0, 300.0, 300.0)
CAMERA_KV = (150.0, 150.0, 80.0, 80.0, 40.0, 15.0, 15.0)


def _actuators(prefix: str, kind: str) -> str:
    out = []
    for i, lim in enumerate(LWR_TORQUE_LIMITS_NM):
        j = f"{prefix}_j{i + 1}"
        if kind == "motor":
            out.append(f'<motor name="{prefix}_m{i + 1}" joint="{j}" ctrlrange="{_f(-lim)} {_f(lim)}"/>')
        else:
            lo, hi = np.degrees(LWR_DH.q_min[i]), np.degrees(LWR_DH.q_max[i])
            out.append(
                f'<position name="{prefix}_p{i + 1}" joint="{j}" kp="{_f(CAMERA_KP[i])}" kv="{_f(CAMERA_KV[i])}" '
                f'ctrlrange="{_f(lo)} {_f(hi)}" forcerange="{_f(-lim)} {_f(lim)}"/>'
            )
    return "\n".join(out)


def _peg_inertia(tb) -> tuple[float, float, float]:
    m, s, L = tb.peg_mass_kg, tb.peg_side_m, tb.peg_length_m
    trans = m * (s * s + L * L) / 12.0
    return (trans, trans, m * s * s / 6.0)
