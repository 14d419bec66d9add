"""The remote site as Rerun primitives: the MuJoCo model's geoms once, the bodies' poses as columns.

Every geom of the model becomes a primitive of its type (box -> ``Boxes3D``, capsule ->
``Capsules3D``, cylinder -> ``Cylinders3D``, sphere and ellipsoid -> ``Ellipsoids3D``, plane ->
a thin box), with MuJoCo's colour, grouped per body and type under ``/world/bodies/<body>/<type>``
and placed in the body's frame (MuJoCo's ``geom_pos``, ``geom_quat``). Bodies welded to the world
(the deck, the arm bases, the taskboard) get a static transform; the moving ones (the links of both
arms, the peg, the camera mount) a ``Transform3D`` column of their world pose, computed from the
recorded joint positions on a private ``MjData`` (``mj_kinematics``: the scene is fully posed by
``qpos``, the peg being rigid on arm 2's flange and the board fixed). MuJoCo quaternions are
``[w, x, y, z]``, Rerun's ``[x, y, z, w]``: :func:`xyzw` converts.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
#: A MuJoCo camera looks along -z with y up; the optical frame (z forward, y down) is that turned by Rx(180 deg).
RX180 = np.diag([1.0, -1.0, -1.0])
#: Half-thickness [m] of the box that stands in for a plane geom.
PLANE_HALF_THICKNESS_M = 0.0005


def xyzw(q_wxyz: Array) -> Array:
    """Quaternions ``[w, x, y, z]`` (..., 4) -> ``[x, y, z, w]``."""
    q = np.asarray(q_wxyz, dtype=float)
    return q[..., [1, 2, 3, 0]]


def _rgba(c: Array) -> Array:
    return np.round(np.clip(c, 0.0, 1.0) * 255).astype(np.uint8)


def _quat_mul(a: Array, b: Array) -> Array:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


class SceneModel:
    """The model's bodies and geoms as Rerun primitives; the bodies' poses from joint positions.

    Parameters
    ----------
    model : mujoco.MjModel
        The world's model (:class:`~shared_control.sim.world.World`'s ``model``); only read.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.data = mujoco.MjData(model)  # private: posed from recorded qpos, never stepped
        m = model
        self.body_names = [m.body(b).name or f"body{b}" for b in range(m.nbody)]
        with_geoms = sorted({int(b) for b in m.geom_bodyid})
        self.moving = [b for b in with_geoms if m.body_weldid[b] != 0]
        self.fixed = [b for b in with_geoms if m.body_weldid[b] == 0]
        self.cam_id = m.camera("camera").id
        mujoco.mj_kinematics(m, self.data)

    def entity(self, body: int) -> str:
        return f"world/bodies/{self.body_names[body]}"

    # ---------------------------------------------------------------- static geometry
    def log_static(self, rec) -> None:
        """Log every geom (static, once) and the fixed bodies' transforms."""
        import rerun as rr

        m, G = self.model, mujoco.mjtGeom
        for b in sorted(set(self.moving) | set(self.fixed)):
            gs = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b]
            groups: dict[str, list[int]] = {}
            for g in gs:
                t = int(m.geom_type[g])
                kind = {int(G.mjGEOM_BOX): "boxes", int(G.mjGEOM_PLANE): "boxes", int(G.mjGEOM_CAPSULE): "capsules",
                        int(G.mjGEOM_CYLINDER): "cylinders", int(G.mjGEOM_SPHERE): "ellipsoids",
                        int(G.mjGEOM_ELLIPSOID): "ellipsoids"}.get(t)
                if kind is not None:  # meshes, height fields, lines: none in this model
                    groups.setdefault(kind, []).append(g)
            base = self.entity(b)
            for kind, ids in groups.items():
                pos = m.geom_pos[ids]
                quat = m.geom_quat[ids]
                size = m.geom_size[ids]
                colors = _rgba(m.geom_rgba[ids])
                if kind == "boxes":
                    half = size.copy()
                    plane = m.geom_type[ids] == int(G.mjGEOM_PLANE)
                    half[plane, 2] = PLANE_HALF_THICKNESS_M
                    arch = rr.Boxes3D(half_sizes=half, centers=pos, quaternions=xyzw(quat), colors=colors,
                                      fill_mode="solid")
                elif kind == "ellipsoids":
                    half = np.where(m.geom_type[ids, None] == int(G.mjGEOM_SPHERE), size[:, :1], size)
                    arch = rr.Ellipsoids3D(half_sizes=half, centers=pos, quaternions=xyzw(quat), colors=colors,
                                           fill_mode="solid")
                elif kind == "capsules":  # MuJoCo: centred on pos along local z; Rerun: from the origin along +z
                    R = np.array([self._quat_R(q) for q in quat])
                    start = pos - R[:, :, 2] * size[:, 1:2]
                    arch = rr.Capsules3D(lengths=2 * size[:, 1], radii=size[:, 0], translations=start,
                                         quaternions=xyzw(quat), colors=colors, fill_mode="solid")
                else:
                    arch = rr.Cylinders3D(lengths=2 * size[:, 1], radii=size[:, 0], centers=pos,
                                          quaternions=xyzw(quat), colors=colors, fill_mode="solid")
                rec.log(f"{base}/{kind}", arch, static=True)
        d = self.data
        for b in self.fixed:
            rec.log(self.entity(b), rr.Transform3D(translation=d.xpos[b], quaternion=xyzw(d.xquat[b])), static=True)

    @staticmethod
    def _quat_R(q: Array) -> Array:
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, np.asarray(q, dtype=float))
        return R.reshape(3, 3)

    # ---------------------------------------------------------------- poses from joint positions
    def poses(self, qpos: Array) -> tuple[Array, Array, Array]:
        """World poses of the moving bodies and the camera for each row of ``qpos`` (N, nq).

        Returns ``xpos`` (N, B, 3), ``xquat`` (N, B, 4) ``[x, y, z, w]`` for the bodies of
        :attr:`moving`, and ``T_world_camera`` (N, 4, 4) (the optical frame: z forward, y down).
        """
        m, d = self.model, self.data
        qpos = np.asarray(qpos, dtype=float)
        n, B = len(qpos), len(self.moving)
        xp, xq, Tc = np.empty((n, B, 3)), np.empty((n, B, 4)), np.tile(np.eye(4), (n, 1, 1))
        idx = np.asarray(self.moving, dtype=int)
        for i in range(n):
            d.qpos[:] = qpos[i]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_camlight(m, d)
            xp[i] = d.xpos[idx]
            xq[i] = d.xquat[idx]
            Tc[i, :3, :3] = d.cam_xmat[self.cam_id].reshape(3, 3) @ RX180
            Tc[i, :3, 3] = d.cam_xpos[self.cam_id]
        return xp, xyzw(xq), Tc

    def pose_data(self, qpos: Array) -> mujoco.MjData:
        """The private ``MjData`` posed at ``qpos`` (nq,) (kinematics and camera), e.g. for rendering."""
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        return self.data

    def send_poses(self, rec, times: Array, qpos: Array) -> Array:
        """Send the moving bodies' and the camera's poses at ``times`` [s]; returns ``T_world_camera`` (N, 4, 4)."""
        import rerun as rr

        xp, xq, Tc = self.poses(qpos)
        tcol = rr.TimeColumn("sim_time", duration=times)
        for j, b in enumerate(self.moving):
            rec.send_columns(self.entity(b), indexes=[tcol],
                             columns=rr.Transform3D.columns(translation=xp[:, j], quaternion=xq[:, j]))
        from shared_control.uncertainty import se3

        qc = xyzw(se3.rotation_to_quaternion(Tc[:, :3, :3]))
        rec.send_columns("world/camera", indexes=[tcol], columns=rr.Transform3D.columns(translation=Tc[:, :3, 3],
                                                                                          quaternion=qc))
        return Tc
