"""The camera view: a Pinhole on arm 1's camera, MuJoCo's image (JPEG), and the estimate drawn on it.

Entities: ``/world/camera`` (the optical frame's pose, :mod:`~shared_control.recording.scene`),
``/world/camera/image`` (``Pinhole``, static; ``EncodedImage`` JPEG at the image ticks),
``/world/camera/image/ellipses`` (the outlines of the position ellipsoids, one per probability,
:func:`~shared_control.recording.uncertainty.project_ellipsoids`), ``.../hole_true`` (the true
hole's entry rim) and ``.../hole_est`` (the estimated entry point).

Intrinsics at the recorded resolution ``W x H`` (H from the camera's aspect): MuJoCo renders with a
vertical field of view ``fovy``, square pixels and the principal point at the centre, so
``f = (H / 2) / tan(fovy / 2)``, ``K = [[f, 0, W/2], [0, f, H/2], [0, 0, 1]]`` (at the camera's own
640 x 480 this is :attr:`World.camera_matrix`). Images are rendered after the fact from the
recorded joint positions (the scene is posed by ``qpos`` alone), so the loop renders nothing.
Shadows are off (with software OpenGL they are most of a frame's rendering time). Without an
OpenGL backend (``MUJOCO_GL=egl`` works headless; ``osmesa`` too) the view keeps the projected
geometry and the text log says why.
"""

from __future__ import annotations

import io
import math
import os
import sys
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from shared_control.recording.uncertainty import precision_colors, precision_fraction, project_ellipsoids
from shared_control.uncertainty import se3

if TYPE_CHECKING:
    import mujoco

Array = NDArray[np.float64]


def gl_problem() -> str | None:
    """Why MuJoCo cannot render here, or None. MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when it
    is first imported; GLFW without a display aborts the process, so it is refused before trying."""
    import mujoco

    ctx = getattr(mujoco, "GLContext", None)
    if ctx is None:
        return "MuJoCo has no OpenGL backend (MUJOCO_GL disabled or its libraries missing)"
    if "glfw" in getattr(ctx, "__module__", "") and sys.platform.startswith("linux") and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return ("MuJoCo was imported with its GLFW backend and there is no display; set MUJOCO_GL=egl (or osmesa) "
                "before MuJoCo is first imported")
    return None


def intrinsics(width_px: int, height_px: int, fovy_deg: float) -> Array:
    """``K`` (3, 3) [px] of MuJoCo's camera rendered at ``width_px x height_px`` (module docstring)."""
    f = 0.5 * height_px / math.tan(math.radians(fovy_deg) / 2.0)
    return np.array([[f, 0.0, 0.5 * width_px], [0.0, f, 0.5 * height_px], [0.0, 0.0, 1.0]])


class CameraView:
    """Pinhole, rendered images and overlays of one trial's recording.

    Parameters
    ----------
    scene : :class:`~shared_control.recording.scene.SceneModel`
    camera : the scene's :class:`~shared_control.sim.params.CameraIntrinsics` (resolution, ``fovy_deg``).
    width_px : recorded width [px]; images : render (else overlays only); jpeg_quality : 1..100.
    """

    def __init__(self, scene, camera, width_px: int, images: bool, jpeg_quality: int) -> None:
        self.scene = scene
        self.width = int(width_px)
        self.height = max(1, int(round(width_px * camera.height_px / camera.width_px)))
        self.K = intrinsics(self.width, self.height, camera.fovy_deg)
        self.images = bool(images)
        self.quality = int(jpeg_quality)
        self._renderer: mujoco.Renderer | None = None
        self.gl_error: str | None = None

    def log_static(self, rec) -> None:
        """The ``Pinhole`` (static; converted once per process and camera)."""
        import rerun as rr

        from shared_control.recording.columns import log_static, static_items

        def build() -> list[tuple[str, object]]:
            return [("world/camera/image", rr.Pinhole(image_from_camera=self.K, resolution=[self.width, self.height],
                                                      camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.1))]

        for entity, comps in static_items(("pinhole", self.width, self.height, self.K.tobytes()), build):
            log_static(rec, entity, comps)

    def _render(self, qpos: Array) -> bytes | None:
        """JPEG bytes of the camera image at ``qpos``, or None without OpenGL (the reason in :attr:`gl_error`)."""
        if not self.images or self.gl_error is not None:
            return None
        import mujoco

        if self._renderer is None:
            self.gl_error = gl_problem()
            if self.gl_error is not None:
                return None
            try:
                self._renderer = mujoco.Renderer(self.scene.model, self.height, self.width)
            except Exception as exc:  # the GL backends raise several unrelated types
                self.gl_error = f"{type(exc).__name__}: {exc}"
                return None
            # shadows cost ~90 % of a software-rendered frame (~330 of ~360 ms at 320 x 240 here)
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        data = self.scene.pose_data(qpos)
        self._renderer.update_scene(data, camera=self.scene.cam_id)
        img = self._renderer.render()
        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(img).save(buf, format="JPEG", quality=self.quality)
        return buf.getvalue()

    def send(self, rec, times: Array, qpos: Array, T_world_camera: Array, T_world_hole_est: Array, cov: Array,
             T_world_hole_true: Array, hole_half_side_m: float, scales: dict[float, float], tolerance: Array) -> int:
        """Images (if on) and overlays at ``times`` [s]; the inputs are the rows at those ticks. Returns images sent."""
        import rerun as rr

        from shared_control.recording.columns import column, columns, send, timeline

        n = len(times)
        if n == 0:
            return 0
        t = timeline(times)  # one time column for the overlays
        blobs, bt = [], []
        for i in range(n):
            b = self._render(qpos[i])
            if b is not None:
                blobs.append(b)
                bt.append(times[i])
        if blobs:
            send(rec, "world/camera/image", np.asarray(bt),
                 rr.EncodedImage.columns(blob=blobs, media_type=["image/jpeg"] * len(blobs)))
        # the true rim (fixed in the world, the camera moves) and the estimate's entry point
        h = hole_half_side_m
        rim_h = np.array([[h, h, 0, 1], [-h, h, 0, 1], [-h, -h, 0, 1], [h, -h, 0, 1], [h, h, 0, 1]], dtype=float)
        rim_w = (T_world_hole_true @ rim_h.T).T[:, :3]
        color = precision_colors(precision_fraction(cov, tolerance))
        T_cw = se3.inv(T_world_camera)
        rims = _project(self.K, T_cw, np.broadcast_to(rim_w, (n, *rim_w.shape)))
        est = np.asarray(np.isfinite(T_world_hole_est).all(axis=(1, 2)) & np.isfinite(cov).all(axis=(1, 2)), dtype=bool)
        c_w = T_world_hole_est[:, :3, 3]
        est_pts = [p if e else p[:0] for p, e in zip(_project(self.K, T_cw, c_w[:, None, :]), list(est))]
        m = len(scales)  # one outline per probability (increasing), the estimate's precision colour
        ell: list[Array] = [np.zeros((0, 2))] * (n * m)
        if est.any():
            valid = np.flatnonzero(est)
            R = T_world_hole_est[valid, :3, :3]
            S_w = R @ cov[valid, :3, :3] @ np.swapaxes(R, 1, 2)  # the position covariance in the world
            k2 = np.array([k * k for k in scales.values()])
            pts, ok = project_ellipsoids(self.K, np.repeat(T_cw[valid], m, axis=0), np.repeat(c_w[valid], m, axis=0),
                                         (k2[None, :, None, None] * S_w[:, None]).reshape(-1, 3, 3))
            at = np.repeat(valid, m) * m + np.tile(np.arange(m), len(valid))  # row-major (row, probability)
            for j in np.flatnonzero(ok):
                ell[int(at[j])] = pts[j]
        send(rec, "world/camera/image/hole_true", t,
             columns(rr.LineStrips2D, strips=rims, colors=np.tile(np.array([60, 220, 60, 255], np.uint8), (n, 1))))
        send(rec, "world/camera/image/hole_est", t,
             [column(rr.Points2D, "positions", np.concatenate(est_pts), [len(p) for p in est_pts])])
        send(rec, "world/camera/image/ellipses", t, columns(
            rr.LineStrips2D, m, strips=ell, colors=np.repeat(color, m, axis=0)))
        return len(blobs)


def _project(K: Array, T_cw: Array, pts_w: Array) -> list[Array]:
    """Pinhole projections [px] of world points ``pts_w`` (M, P, 3) by cameras ``T_cw`` (M, 4, 4): one
    (k, 2) array per camera, the points behind it dropped (k <= P)."""
    pc = np.einsum("mij,mpj->mpi", T_cw[:, :3, :3], pts_w) + T_cw[:, None, :3, 3]
    front = pc[..., 2] > 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = pc @ K.T
        uv = uv[..., :2] / uv[..., 2:3]
    return [u[f] for u, f in zip(uv, front)]
