"""The remote site as Rerun primitives: the MuJoCo model's geoms once, the moving ones' poses as columns.

Every geom of the model becomes a primitive of its type (box -> ``Boxes3D``, capsule ->
``Capsules3D``, cylinder -> ``Cylinders3D``, sphere and ellipsoid -> ``Ellipsoids3D``, plane ->
a thin box), with MuJoCo's colour. Geoms of bodies welded to the world (the deck, the arm bases, the
taskboard) are logged once in their body's frame (``geom_pos``, ``geom_quat``) with the body's static
transform; the moving ones (both arms' links, the peg, the camera mount) per chain and type, their
world poses per pose row computed from the recorded joint positions on a private ``MjData``
(``mj_kinematics``: the scene is fully posed by ``qpos``, the peg being rigid on arm 2's flange and
the board fixed). MuJoCo quaternions are ``[w, x, y, z]``, Rerun's ``[x, y, z, w]``: :func:`xyzw`
converts.

Timing: the loop's ``qpos`` row of tick ``k`` is after the step's integration, while MuJoCo's
positions read during the tick (the peg tip ``p_peg``) are those of the step's start, so the bodies
drawn lead the tip signals by one tick (0.02 mm at 20 mm/s).
"""

from __future__ import annotations

import hashlib
import threading
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
#: A MuJoCo camera looks along -z with y up; the optical frame (z forward, y down) is that turned by Rx(180 deg).
RX180 = np.diag([1.0, -1.0, -1.0])
#: Half-thickness [m] of the box that stands in for a plane geom.
PLANE_HALF_THICKNESS_M = 0.0005
#: Largest change [m, quaternion units] of a body's pose over a block for which it is not sent again.
STILL = 1e-9
#: Private ``MjData`` of released scenes (:meth:`SceneModel.release`) by model structure, for the next
#: scene of that structure (allocating one, with the model's arena, is most of a scene's setup).
_SPARE: dict[tuple[int, int, int], mujoco.MjData] = {}
_SPARE_LOCK = threading.Lock()
SPARE_KEPT = 4


def _structure(model: mujoco.MjModel) -> tuple[int, int, int]:
    """What an ``MjData`` must match to serve ``model``: MuJoCo's compilation signature (the one
    ``mj_copyData`` checks) and the sizes of its buffer and arena."""
    return int(model.signature), int(model.nbuffer), int(model.narena)


def _private_data(model: mujoco.MjModel) -> mujoco.MjData:
    """A fresh ``MjData`` of ``model``: a released one of the same structure reset to the model's
    defaults (``mj_resetData``, as a new one is made), else a new one."""
    with _SPARE_LOCK:
        d = _SPARE.pop(_structure(model), None)
    if d is None:
        return mujoco.MjData(model)
    mujoco.mj_resetData(model, d)
    return d


def xyzw(q_wxyz: Array) -> Array:
    """Quaternions ``[w, x, y, z]`` (..., 4) -> ``[x, y, z, w]``."""
    q = np.asarray(q_wxyz, dtype=float)
    return q[..., [1, 2, 3, 0]]


_RX180_Q = np.array([0.0, 1.0, 0.0, 0.0])  # [w, x, y, z] of RX180


def quat_xyzw(R: Array) -> Array:
    """Unit quaternions ``[x, y, z, w]`` (..., 4) of rotation matrices (..., 3, 3), vectorised and cheap.

    ``|q_i| = sqrt(max(0, 1 +- R00 +- R11 +- R22)) / 2`` with the signs of the vector part from the
    skew part of ``R`` (float32 display precision; a rotation of exactly 180 deg may flip an axis's sign,
    which draws the same frame).
    """
    R = np.asarray(R, dtype=float)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    w = 0.5 * np.sqrt(np.maximum(0.0, 1.0 + m00 + m11 + m22))
    x = np.copysign(0.5 * np.sqrt(np.maximum(0.0, 1.0 + m00 - m11 - m22)), R[..., 2, 1] - R[..., 1, 2])
    y = np.copysign(0.5 * np.sqrt(np.maximum(0.0, 1.0 - m00 + m11 - m22)), R[..., 0, 2] - R[..., 2, 0])
    z = np.copysign(0.5 * np.sqrt(np.maximum(0.0, 1.0 - m00 - m11 + m22)), R[..., 1, 0] - R[..., 0, 1])
    q = np.stack([x, y, z, w], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def rotvec_xyzw(r: Array) -> Array:
    """Unit quaternions ``[x, y, z, w]`` (..., 4) of rotation vectors ``r = theta u`` (..., 3) [rad]."""
    r = np.asarray(r, dtype=float)
    th = np.linalg.norm(r, axis=-1, keepdims=True)
    s = np.where(th > 1e-12, np.sin(0.5 * th) / np.where(th > 1e-12, th, 1.0), 0.5)
    return np.concatenate([s * r, np.cos(0.5 * th)], axis=-1)


def quat_to_R(q: Array) -> Array:
    """Rotation matrices (..., 3, 3) of unit quaternions ``[w, x, y, z]`` (..., 4)."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                     np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                     np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)


def quat_mul(a: Array, b: Array) -> Array:
    """Hamilton products ``a b`` of quaternions ``[w, x, y, z]`` (..., 4) (broadcast)."""
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b, -1, 0)
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=-1)


def _rgba(c: Array) -> Array:
    return np.round(np.clip(c, 0.0, 1.0) * 255).astype(np.uint8)


_KINDS = {int(mujoco.mjtGeom.mjGEOM_BOX): "boxes", int(mujoco.mjtGeom.mjGEOM_PLANE): "boxes",
          int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsules", int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinders",
          int(mujoco.mjtGeom.mjGEOM_SPHERE): "ellipsoids", int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoids"}

#: The Rerun archetype of each kind of primitive.
_ARCHETYPE = {"boxes": "Boxes3D", "capsules": "Capsules3D", "cylinders": "Cylinders3D", "ellipsoids": "Ellipsoids3D"}


class SceneModel:
    """The model's geoms as Rerun primitives; the moving ones posed from joint positions.

    Fixed geoms (bodies welded to the world) are logged once under ``/world/bodies/<body>/<kind>`` in
    their body's frame with a static transform. Moving geoms are grouped per chain (the arm's base
    body) and kind under ``/world/moving/<chain>/<kind>`` (e.g. ``/world/moving/a2_base/capsules``:
    arm 2's capsule links), with static sizes, colours and labels (the body names) and, per pose row,
    their world poses (MuJoCo's ``geom_xpos``, ``geom_xmat``) as per-instance positions and
    quaternions: one ``send_columns`` per group and block instead of one per body.

    Parameters
    ----------
    model : mujoco.MjModel
        The world's model (:class:`~shared_control.sim.world.World`'s ``model``); only read.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.data = _private_data(model)  # private: posed from recorded qpos, never stepped
        m = model
        self.body_names = [m.body(b).name or f"body{b}" for b in range(m.nbody)]
        geoms = [g for g in range(m.ngeom) if int(m.geom_type[g]) in _KINDS]  # meshes, height fields: none here
        self.fixed = sorted({int(m.geom_bodyid[g]) for g in geoms if m.body_weldid[m.geom_bodyid[g]] == 0})
        self.groups: dict[str, list[int]] = {}  # entity -> moving geoms
        for g in geoms:
            b = int(m.geom_bodyid[g])
            if m.body_weldid[b] != 0:
                root = self.body_names[int(m.body_rootid[b])]
                self.groups.setdefault(f"world/moving/{root}/{_KINDS[int(m.geom_type[g])]}", []).append(g)
        self._fixed_geoms = [g for g in geoms if m.body_weldid[m.geom_bodyid[g]] == 0]
        self.cam_id = m.camera("camera").id
        self._ids = np.array([g for gs in self.groups.values() for g in gs], dtype=np.int64)
        self._bodies = m.geom_bodyid[self._ids].astype(np.int64)
        self._mount = int(m.cam_bodyid[self.cam_id])
        self._last_sent: dict = {}
        mujoco.mj_kinematics(m, self.data)

    def release(self) -> None:
        """Hand the private ``MjData`` to the next scene of the same model structure; this scene is done."""
        d = self.data
        del self.data
        with _SPARE_LOCK:
            if len(_SPARE) >= SPARE_KEPT:
                _SPARE.clear()
            _SPARE[_structure(self.model)] = d

    def entity(self, body: int) -> str:
        return f"world/bodies/{self.body_names[body]}"

    # ---------------------------------------------------------------- static geometry
    def _archetype(self, kind: str, ids: list[int], pos: Array | None, quat_xyzw: Array | None, labels=None):
        """The primitives of geoms ``ids`` (sizes, colours; poses if given)."""
        import rerun as rr

        m = self.model
        size, colors = m.geom_size[ids], _rgba(m.geom_rgba[ids])
        if kind == "boxes":
            half = size.copy()
            half[m.geom_type[ids] == int(mujoco.mjtGeom.mjGEOM_PLANE), 2] = PLANE_HALF_THICKNESS_M
            return rr.Boxes3D(half_sizes=half, centers=pos, quaternions=quat_xyzw, colors=colors, fill_mode="solid",
                              labels=labels, show_labels=False if labels else None)
        if kind == "ellipsoids":
            half = np.where(m.geom_type[ids, None] == int(mujoco.mjtGeom.mjGEOM_SPHERE), size[:, :1], size)
            return rr.Ellipsoids3D(half_sizes=half, centers=pos, quaternions=quat_xyzw, colors=colors,
                                   fill_mode="solid", labels=labels, show_labels=False if labels else None)
        if kind == "capsules":  # MuJoCo: centred on pos along local z; Rerun: from its translation along +z
            return rr.Capsules3D(lengths=2 * size[:, 1], radii=size[:, 0], translations=pos, quaternions=quat_xyzw,
                                 colors=colors, fill_mode="solid", labels=labels, show_labels=False if labels else None)
        return rr.Cylinders3D(lengths=2 * size[:, 1], radii=size[:, 0], centers=pos, quaternions=quat_xyzw,
                              colors=colors, fill_mode="solid", labels=labels, show_labels=False if labels else None)

    def digest(self) -> str:
        """A digest of what the static scene is built from (geoms, bodies, the fixed bodies' poses)."""
        m, d = self.model, self.data
        h = hashlib.sha256("\0".join(self.body_names).encode())
        for a in (m.geom_type, m.geom_size, m.geom_rgba, m.geom_pos, m.geom_quat, m.geom_bodyid, m.body_weldid,
                  m.body_rootid, d.xpos, d.xquat):
            h.update(np.ascontiguousarray(a).tobytes())
        return h.hexdigest()

    def log_static(self, rec) -> None:
        """Log every geom (static, once) and the fixed bodies' transforms (converted once per process and scene)."""
        from shared_control.recording.columns import log_static, static_items

        for entity, comps in static_items(("scene", self.digest()), self._static):
            log_static(rec, entity, comps)

    def _static(self) -> list[tuple[str, Any]]:
        import rerun as rr

        out: list[tuple[str, Any]] = []
        m, d = self.model, self.data
        for b in self.fixed:
            by_kind: dict[str, list[int]] = {}
            for g in self._fixed_geoms:
                if m.geom_bodyid[g] == b:
                    by_kind.setdefault(_KINDS[int(m.geom_type[g])], []).append(g)
            for kind, ids in by_kind.items():
                pos, quat = self._local_start(kind, ids, m.geom_pos[ids], m.geom_quat[ids])
                out.append((f"{self.entity(b)}/{kind}", self._archetype(kind, ids, pos, xyzw(quat))))
            q = rr.Quaternion(xyzw=xyzw(d.xquat[b]))
            out.append((self.entity(b), rr.Transform3D(translation=d.xpos[b], quaternion=q)))
        for entity, ids in self.groups.items():
            kind = entity.rsplit("/", 1)[1]
            labels = [self.body_names[int(m.geom_bodyid[g])] for g in ids]
            out.append((entity, self._archetype(kind, ids, None, None, labels)))
        return out

    def _local_start(self, kind: str, ids: list[int], pos: Array, quat_wxyz: Array) -> tuple[Array, Array]:
        """Capsules start at one end in Rerun: ``pos - z half_length``; other kinds as they are."""
        if kind != "capsules":
            return pos, quat_wxyz
        R = np.array([self._quat_R(q) for q in quat_wxyz])
        return pos - R[:, :, 2] * self.model.geom_size[ids, 1:2], quat_wxyz

    @staticmethod
    def _quat_R(q: Array) -> Array:
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, np.asarray(q, dtype=float))
        return R.reshape(3, 3)

    # ---------------------------------------------------------------- poses from joint positions
    def poses(self, qpos: Array) -> tuple[dict[str, tuple[Array, Array]], Array]:
        """World poses of the moving geoms and the camera for each row of ``qpos`` (N, nq).

        Returns ``{entity: (positions (N, G, 3), quaternions [x, y, z, w] (N, G, 4))}`` per group of
        :attr:`groups` (capsules: their start point, as Rerun places them) and ``T_world_camera``
        (N, 4, 4), the optical frame (z forward, y down).
        """
        m, d = self.model, self.data
        qpos = np.asarray(qpos, dtype=float)
        n = len(qpos)
        ids, bodies, mount = self._ids, self._bodies, self._mount
        gx, bx, bp = np.empty((n, m.ngeom, 3)), np.empty((n, m.nbody, 4)), np.empty((n, m.nbody, 3))
        kin = mujoco.mj_kinematics
        q, g, xq, xp_ = d.qpos, d.geom_xpos, d.xquat, d.xpos  # views of the private MjData's own arrays
        for i in range(n):  # whole arrays copied per row, the geoms and bodies picked after the loop
            q[:] = qpos[i]
            kin(m, d)
            gx[i] = g
            bx[i] = xq
            bp[i] = xp_
        xp, bq, cq, cp = gx[:, ids], bx[:, bodies], bx[:, mount], bp[:, mount]
        xq_wxyz = quat_mul(bq, m.geom_quat[ids][None])  # body orientation times the geom's in its body
        # the camera: its mount's pose times the camera's in the mount (MuJoCo's frame, -z forward), then Rx(180)
        qc = quat_mul(quat_mul(cq, m.cam_quat[self.cam_id][None]), _RX180_Q[None])
        Tc = np.tile(np.eye(4), (n, 1, 1))
        Tc[:, :3, :3] = quat_to_R(qc)
        Tc[:, :3, 3] = cp + np.einsum("nij,j->ni", quat_to_R(cq), m.cam_pos[self.cam_id])
        xq = xyzw(xq_wxyz)
        Rz = quat_to_R(xq_wxyz)[..., :, 2]  # the geoms' z axes (capsules start half a length back)
        out, j = {}, 0
        for entity, gs in self.groups.items():
            k = len(gs)
            p = xp[:, j:j + k]
            if entity.endswith("/capsules"):
                p = p - Rz[:, j:j + k] * m.geom_size[gs, 1][None, :, None]
            out[entity] = (p, xq[:, j:j + k])
            j += k
        return out, Tc

    def pose_data(self, qpos: Array) -> mujoco.MjData:
        """The private ``MjData`` posed at ``qpos`` (nq,) (kinematics and camera), e.g. for rendering."""
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        return self.data

    def send_poses(self, rec, times: Array, qpos: Array) -> Array:
        """Send the moving geoms' and the camera's poses at ``times`` [s] (N,) (or their
        :func:`~shared_control.recording.columns.timeline`); returns ``T_world_camera`` (N, 4, 4).

        A group whose poses have not changed (by more than :data:`STILL`) since the last ones sent is
        skipped for the block (the viewer keeps its latest poses): the camera arm once it holds.
        """
        import rerun as rr

        from shared_control.recording.columns import columns, send

        groups, Tc = self.poses(qpos)
        last = self._last_sent
        n = len(times)
        for entity, (p, q) in groups.items():
            flat = np.concatenate([p.reshape(n, -1), q.reshape(n, -1)], axis=1)
            if entity in last and np.abs(flat - last[entity]).max() <= STILL:
                continue
            last[entity] = flat[-1]
            k = p.shape[1]
            kind = entity.rsplit("/", 1)[1]
            centres, quats = p.reshape(-1, 3), q.reshape(-1, 4)
            lengths = k
            if kind == "capsules":
                cols = columns(rr.Capsules3D, lengths, translations=centres, quaternions=quats)
            else:
                cols = columns(getattr(rr, _ARCHETYPE[kind]), lengths, centers=centres, quaternions=quats)
            send(rec, entity, times, cols)
        cam = Tc[:, :3, :].reshape(n, 12)
        if "camera" not in last or np.abs(cam - last["camera"]).max() > STILL:
            last["camera"] = cam[-1]
            send(rec, "world/camera", times, columns(rr.Transform3D, translation=Tc[:, :3, 3],
                                                     quaternion=quat_xyzw(Tc[:, :3, :3])))
        return Tc
