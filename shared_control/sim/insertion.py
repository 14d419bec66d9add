"""A scripted peg-in-hole insertion on the world API: the physics check of the taskboard.

The slave's setpoint (stiffness 3000 N/m, 250 Nm/rad, critically damped) moves the peg tip to a
lateral offset along the hole's x axis and a tilt about the hole's y axis, ``start_height_m`` above
the entry; then descends along the hole axis at ``speed_m_s`` (twist fed forward) to
``overshoot_m`` below the hole floor, and holds. The outcome is read from the truth and the sensors:
the final insertion depth, the axial force, the deepest penetration, the impact peak, the
steady-state force noise (standard deviation over the last ``window_s`` about a straight-line
fit, per axis, the largest) and the drift (the largest slope of that fit).

Geometry decides the outcome of an aligned peg: it inserts when the offset is within the side gap
(``clearance / 2``) plus the chamfer and rests on the wall top otherwise; a tilted peg in a tight
hole wedges part-way in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared_control.sim.params import Scene
from shared_control.sim.world import World

#: Stiffness of the insertion script [N/m, Nm/rad] (3000 N/m translational as specified; the thesis's 250 Nm/rad).
INSERTION_STIFFNESS = (3000.0, 3000.0, 3000.0, 250.0, 250.0, 250.0)


@dataclass(frozen=True)
class InsertionResult:
    """What an insertion did (SI units).

    ``outcome`` is ``"inserted"`` (tip within 0.5 mm of the floor), ``"on_top"`` (tip within
    0.2 mm of the entry plane: resting on the wall top), or ``"jammed"`` (anything between).
    """

    offset_m: float
    tilt_rad: float
    depth_m: float
    final_depth_m: float
    axial_force_N: float
    max_penetration_m: float
    peak_force_N: float
    force_noise_N: float
    force_drift_N_s: float
    outcome: str


def run_insertion(
    scene: Scene,
    offset_m: float = 0.0,
    tilt_rad: float = 0.0,
    *,
    speed_m_s: float = 0.02,
    overshoot_m: float = 0.005,
    align_s: float = 0.3,
    settle_s: float = 0.5,
    window_s: float = 0.2,
    feed_forward: bool = True,
    world: World | None = None,
) -> InsertionResult:
    """Run one insertion in a fresh :class:`World` of ``scene`` (or in ``world``, already built).

    ``feed_forward=False`` leaves the setpoint's twist out of the damping term (for comparison).
    """
    w = World(scene) if world is None else world
    w.set_stiffness(INSERTION_STIFFNESS, immediately=True)
    tb = scene.taskboard
    dt = w.dt_s
    T_wh = w.T_world_hole_true()
    z = T_wh[:3, 2]
    c, s = np.cos(tilt_rad), np.sin(tilt_rad)
    R_hp = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # tilt about the hole's y axis
    T_start = w.T_world_peg_true()
    T_goal = T_wh.copy()
    T_goal[:3, :3] = T_wh[:3, :3] @ R_hp
    T_goal[:3, 3] = T_wh[:3, :3] @ np.array([offset_m, 0.0, -scene.start_height_m]) + T_wh[:3, 3]
    # 1) align: minimum-jerk from the start to the offset/tilted pose above the entry
    n_align = int(round(align_s / dt))
    T = T_start.copy()
    for k in range(1, n_align + 1):
        u = k / n_align
        a = u * u * u * (10 - 15 * u + 6 * u * u)
        T[:3, 3] = (1 - a) * T_start[:3, 3] + a * T_goal[:3, 3]
        T[:3, :3] = _slerp(T_start[:3, :3], T_goal[:3, :3], a)
        w.set_setpoint(T)
        w.step()
    w.step(int(round(0.1 / dt)))
    # 2) descend along the hole axis at constant speed, the twist fed forward
    travel = scene.start_height_m + tb.depth_m + overshoot_m
    n_move = int(round(travel / speed_m_s / dt))
    twist = np.zeros(6)
    twist[:3] = speed_m_s * z
    max_pen, peak = 0.0, 0.0
    T = T_goal.copy()
    for k in range(1, n_move + 1):
        T[:3, 3] = T_goal[:3, 3] + (travel * k / n_move) * z
        w.set_setpoint(T, twist if (feed_forward and k < n_move) else None)
        w.step()
        max_pen = max(max_pen, w.penetration_m())
        peak = max(peak, float(np.linalg.norm(w.environment_wrench()[:3])))
    # 3) settle, then measure
    n_settle, n_win = int(round(settle_s / dt)), int(round(window_s / dt))
    forces = np.empty((n_win, 3))
    for k in range(n_settle + n_win):
        w.step()
        max_pen = max(max_pen, w.penetration_m())
        f = w.environment_wrench()[:3]
        peak = max(peak, float(np.linalg.norm(f)))
        if k >= n_settle:
            forces[k - n_settle] = f
    depth = w.insertion_depth_m()
    axial = float(np.mean(forces @ -z))  # the environment pushes the peg back out of the hole
    # noise: what is left after a straight line through the window (a settling drift is not noise)
    t = np.arange(n_win) * dt
    coef = np.polyfit(t, forces, 1)
    noise = float(np.max(np.std(forces - (np.outer(t, coef[0]) + coef[1]), axis=0)))
    drift = float(np.max(np.abs(coef[0])))
    if depth > tb.depth_m - 0.0005:
        outcome = "inserted"
    elif abs(depth) < 0.0002:
        outcome = "on_top"
    else:
        outcome = "jammed"
    return InsertionResult(offset_m, tilt_rad, tb.depth_m, depth, axial, max_pen, peak, noise, drift, outcome)


def expected_outcome(scene: Scene, offset_m: float) -> str:
    """What geometry says an aligned peg at ``offset_m`` does: inserts within gap + chamfer, else rests on top."""
    tb = scene.taskboard
    return "inserted" if abs(offset_m) < tb.side_gap_m + tb.chamfer_m else "on_top"


def _slerp(R0: np.ndarray, R1: np.ndarray, a: float) -> np.ndarray:
    from shared_control.uncertainty.se3 import so3_exp, so3_log

    return R0 @ so3_exp(a * so3_log(R0.T @ R1))
