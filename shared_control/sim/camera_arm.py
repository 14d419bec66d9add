"""Arm 1's scripted camera path: hold a view of the hole, or approach it, under a joint servo.

The camera looks at the hole's entry from a fixed direction; :class:`CameraArm` solves the inverse
kinematics (:func:`shared_control.sim.kinematics.inverse`) once, at build time, for waypoints every
few centimetres of the straight approach line, and each tick writes the joint targets of MuJoCo
position actuators (joint PD, gains in :mod:`shared_control.sim.mjcf`) interpolated along a
minimum-jerk time profile (Flash & Hogan 1985: ``s = 10 u^3 - 15 u^4 + 6 u^5``). Gravity of arm 1 is
compensated by MuJoCo (``gravcomp`` on its bodies). No Python algebra runs per tick beyond the
interpolation of seven numbers.

Camera frame (optical, OpenCV convention): z along the line of sight, x right, y down in the image;
it equals the flange frame shifted ``CameraIntrinsics.offset_m`` along the flange z.
"""

from __future__ import annotations

import numpy as np

from shared_control.clock import whole_ticks
from shared_control.errors import InputError, ModelBuildError
from shared_control.sim.kinematics import forward, inverse
from shared_control.sim.params import CameraPath, Scene

#: Initial guess of arm 1's joints (elbow up, camera towards the board) [rad], for a view from
#: :data:`_SEED_DISTANCE_M`; the IK walks from there to the path's start.
CAMERA_SEED_Q = (-0.07, 0.02, 0.21, 1.6, -0.5, -1.36, -0.31)
_SEED_DISTANCE_M = 0.55
_WAYPOINT_SPACING_M = 0.02
_PRECOMPUTE_MAX_TICKS = 600_000  # moves up to 10 min at 1 kHz keep their per-tick targets (at most 34 MB)


def look_at(target: np.ndarray, direction: np.ndarray, distance: float) -> np.ndarray:
    """``T_world_cam`` (4, 4) of an optical frame ``distance`` from ``target`` along ``direction``.

    z points from the camera to the target; y is the world's -z made orthogonal to it (image "down").
    """
    u = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    z = -u
    down = np.array([0.0, 0.0, -1.0])
    y = down - (down @ z) * z
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = x, y, z
    T[:3, 3] = np.asarray(target, dtype=float) + distance * u
    return T


class CameraArm:
    """Joint targets of arm 1 along its :class:`~shared_control.sim.params.CameraPath`.

    ``base_position`` is arm 1's base in the world (its axes are the world's).
    """

    def __init__(self, scene: Scene, base_position: np.ndarray) -> None:
        path: CameraPath = scene.camera_path
        self.path = path
        hole = np.asarray(scene.hole_position_m, dtype=float)
        d_end = path.end_distance_m if path.kind == "approach" else path.start_distance_m
        n = max(2, int(np.ceil(abs(d_end - path.start_distance_m) / _WAYPOINT_SPACING_M)) + 1)
        distances = np.linspace(path.start_distance_m, d_end, n)
        T_flange_cam = np.eye(4)
        T_flange_cam[2, 3] = scene.camera.offset_m
        T_base_world = np.eye(4)
        T_base_world[:3, 3] = -np.asarray(base_position, dtype=float)
        def solve(dist: float, q: np.ndarray) -> np.ndarray:
            target = T_base_world @ look_at(hole, np.asarray(path.view_direction), dist)
            try:
                return inverse(target, q, T_flange_cam)
            except InputError as exc:
                raise ModelBuildError(
                    f"CameraPath: the camera pose {dist:.3f} m from the hole along {path.view_direction} "
                    f"is out of arm 1's reach ({exc})"
                ) from None

        # continuation from the seed's distance to the start, so the IK stays on one branch
        q = np.array(CAMERA_SEED_Q)
        steps = max(1, int(np.ceil(abs(path.start_distance_m - _SEED_DISTANCE_M) / _WAYPOINT_SPACING_M)))
        for dist in np.linspace(_SEED_DISTANCE_M, path.start_distance_m, steps + 1):
            q = solve(float(dist), q)
        self.waypoints_q = np.empty((n, 7))
        for i, dist in enumerate(distances):
            q = solve(float(dist), q)
            self.waypoints_q[i] = q
        self.waypoints_q.setflags(write=False)
        self._T_flange_cam = T_flange_cam
        self._start_tick = 0
        self._dt = scene.contact.timestep_s
        self._start_tick = whole_ticks("camera.start_s", path.start_s, self._dt, exact=False)
        self._ticks = whole_ticks("camera.duration_s", path.duration_s, self._dt, allow_zero=False, exact=False)
        # the targets of every tick of the move, computed once (the 1 kHz loop reads a row)
        self._q_path = None
        if path.kind != "hold" and self._ticks <= _PRECOMPUTE_MAX_TICKS:
            self._q_path = np.array([self._interpolate(self._start_tick + j) for j in range(self._ticks + 1)])
            self._q_path.setflags(write=False)

    def _interpolate(self, tick: int) -> np.ndarray:
        u = min(1.0, (tick - self._start_tick) / self._ticks)
        s = u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)
        f = s * (len(self.waypoints_q) - 1)
        i = min(int(f), len(self.waypoints_q) - 2)
        a = f - i
        return (1.0 - a) * self.waypoints_q[i] + a * self.waypoints_q[i + 1]

    def q_target(self, tick: int) -> np.ndarray:
        """Arm 1's joint targets (7,) [rad] at ``tick`` (integer physics ticks since the start); read-only."""
        if self.path.kind == "hold" or tick <= self._start_tick:
            return self.waypoints_q[0]
        j = tick - self._start_tick
        if j >= self._ticks:
            return self.waypoints_q[-1]
        if self._q_path is not None:
            return self._q_path[j]
        return self._interpolate(tick)

    def target_table(self) -> tuple[np.ndarray, int] | None:
        """Arm 1's targets as a table for a compiled loop: ``(q, start)`` with :meth:`q_target` ``(t)``
        equal to ``q[clip(t - start, 0, len(q) - 1)]`` bit for bit (read-only, (T, 7) [rad]); None when
        the move is too long to be tabled (then call :meth:`q_target`)."""
        if self.path.kind == "hold":
            return self.waypoints_q[:1], 0
        if self._q_path is None:
            return None
        return self._q_path, self._start_tick

    def T_base_cam(self, q: np.ndarray) -> np.ndarray:
        """The camera's optical frame in arm 1's base frame from its joints (DH model)."""
        return forward(q) @ self._T_flange_cam
