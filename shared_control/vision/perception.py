"""Vision in the loop: the camera on arm 1 measures the hole; the estimator gives it in the peg frame.

One :class:`Perception` per trial, built on the trial's :class:`~shared_control.sim.world.World`;
:meth:`Perception.tick` is called on every 1 kHz tick after ``World.step`` and does, in this order,
only what is due on that tick:

1. **Slave-arm feedback** (every ``robot_period`` ticks): arm 2's reported ``T_base2_flange2`` =
   the MuJoCo flange pose with the arm's drawn kinematic error (``T_true exp(-xi)``,
   :mod:`~shared_control.vision.calibration`), delivered as the chain link ``T_flange2_base2``
   (its exact inverse, covariance ``Ad(T) Sigma Ad(T)^T``).
2. **A camera frame** (every ``vision_period`` ticks): the frame is dropped with probability
   ``drop_probability`` (nothing arrives). Otherwise the true ``T_camera_hole`` is read from MuJoCo,
   the matching score ray-cast (:mod:`~shared_control.vision.visibility`), and
   :class:`~shared_control.models.vision.VisionModel` decides: not found beyond the range limit, at
   score 0, or with fewer than 3 model points facing the camera (a not-found sample: the estimator
   keeps the last pose, ageing, flagged ``NOT_FOUND``); found with covariance
   ``Sigma = camera_scale G_s(S) (Sigma_camera(z) + Sigma_fit)`` (hole frame; evaluated at the true
   pose, which the measured one differs from by under 0.5 % of the distance). The measurement is
   ``T_camera_hole_meas = T_true exp(-xi)``, ``xi ~ N(0, Sigma)``, so ``T_true = T_meas exp(xi)`` as
   the estimator assumes. With it, arm 1's reported ``T_base1_flange1`` *at the frame's capture
   tick* is delivered (an eye-in-hand pipeline pairs each image with the arm pose it was taken
   from), so the estimate of the static hole does not depend on the camera arm's motion since.
3. **The estimator** (every ``estimator_period`` ticks): :class:`~shared_control.estimation.ChainEstimator`
   compounds ``T_peg_hole = T_peg_flange2 T_flange2_base2 T_base2_base1 T_base1_flange1
   T_flange1_camera T_camera_hole`` (thesis eq. 1.1, the gripper being the peg) into
   :attr:`Perception.estimate`.

Vision loss (the process model). The hole is static and each image is paired with the arm-1 pose
it was taken from, so the last frame's ``T_base1_hole`` does not drift with its age: a random walk in
time (the thesis chain's (10 mm)^2/s, :data:`~shared_control.estimation.chain.CAMERA_GROWTH`) would
make an estimate 1 s old 10 mm loose for no reason. What can change since the frame is what the arms'
kinematics report of their own motion: a real arm's kinematic error depends on its configuration,
so the relative motion measured by its encoders is known to a fraction of the distance moved. The
covariance the estimator outputs is therefore grown by the path both flanges (arm 1's camera arm and
arm 2's slave) travelled since the last found frame, sampled at every estimator output::

    Sigma_out = Sigma + diag((eps_t d)^2 I_3, (eps_r a)^2 I_3)       (hole frame, [m^2], [rad^2])
    d = sum |dp_flange1| + |dp_flange2|,  a = sum angle(dR_flange1) + angle(dR_flange2)

``eps_t`` = ``motion_sigma_per_m`` (default 0.01: 1 mm per 10 cm), ``eps_r`` =
``motion_sigma_rad_per_rad`` (0.01); isotropic, so the same in any frame. It is zero while nothing
moves, grows while frames are missing or the hole is not found, and is reset by the next found frame
(so the covariance shrinks back when frames return). The simulated arms' kinematic errors are
constant per trial, so in simulation the allowance only makes the estimate conservative: at a few cm
of motion it adds about 0.2-0.5 mm to the 1.5 mm of the default estimate (NEES measured in
``tests/test_perception.py``). The camera link and its paired arm-1 pose are ``STALE`` (the estimate
invalid, for every guidance policy alike) only once the last frame is older than
``vision_timeout_s`` (default 2 s); arm 2's feedback is stale after two of its periods and grows at
:data:`~shared_control.estimation.chain.ROBOT_GROWTH` only if it ages between estimator outputs
(never at the default rates, read in phase); the calibrations are static.
:attr:`Perception.estimate` is the estimator's latest
:class:`~shared_control.estimation.estimator.Estimate` with a pose, its covariance grown as above;
its :attr:`~shared_control.estimation.estimator.Estimate.valid` is false while any link is stale.

An estimator that can be wrong. By default the world draws its errors from the very models the
estimator assumes (consistent by construction: NEES about 6). ``config.mismatch``
(:class:`~shared_control.vision.config.ModelMismatch`, scenario ``[perception.mismatch]``) adds what
it does not model: ``spread_ratio`` r scales the true calibration errors and each frame's noise (the
same draws times r: NEES about ``6 r^2``, observed spread r times the predicted sigma); a hand-eye
translation bias beyond its covariance (the estimator's hand-eye ``T exp(-[b u, 0])``, ``u`` drawn
per trial); arm 2's deflection under load (:func:`deflected_link`, ``d = c F_env`` at each feedback
sample); a camera intrinsics scale error (the measured translation times ``1 + delta``) and a slow
mount drift (plus ``v t u'``), applied to each delivered frame. The extra draws come from a stream
spawned only when a knob is set, after the calibration and frame streams.

Cost: a tick with nothing due is one comparison; a camera frame (the ray-cast score and one
compiled call for the covariance, the draw and both deliveries), arm 2's feedback (one compiled
call) and an estimator output do the work. ``shared-control bench perception`` measures each part,
``shared-control bench trial --breakdown`` the same work inside a trial. Ticks with nothing due can
be skipped by the caller (:meth:`due`, :attr:`next_due`).

Randomness: ``rng`` is split (``Generator.spawn``) into the calibration draw (at construction) and
the frame stream (per frame: one uniform for the drop, six normals for the error, whether used or
not, in that order), so the calibration does not depend on the frame settings. Same world calls, same seed: same estimates bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from types import MappingProxyType

import mujoco
import numpy as np
from numpy.typing import NDArray

from shared_control.errors import InputError, InputTypeError
from shared_control.estimation.chain import ROBOT_GROWTH
from shared_control.estimation.estimator import ChainEstimator, Estimate, LinkSpec
from shared_control.estimation.sources import Flag, Sample
from shared_control.models.camera import CameraModel, StereoParameters
from shared_control.models.matching import InverseScoreGain, MatchingModel, ScoreGain, ThesisGain
from shared_control.models.object_pose import ObjectPoseModel
from shared_control.models.vision import VisionModel
from shared_control.uncertainty import se3
from shared_control.uncertainty.pose import UncertainPose
from shared_control.vision._kernels import (
    camera_poses,
    deliver_camera_frame,
    deliver_robot_link,
    hole_fit_covariance,
    mark_delivered,
    perturb,
    site_link,
    stereo_position_covariance,
    track_motion,
)
from shared_control.vision.calibration import CalibrationErrors, calibration_covariances
from shared_control.vision.config import PerceptionConfig
from shared_control.vision.hole_model import HoleSurface
from shared_control.vision.visibility import RayVisibility

Array = NDArray[np.float64]
_MISSING = int(Flag.MISSING)
#: MuJoCo's camera frame (x right, y up, looking along -z) to the optical frame (x right, y down,
#: looking along +z): as :meth:`shared_control.sim.world.World.T_world_camera_true`.
_RX180 = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class VisionFrame:
    """One camera frame: ``found`` (a pose was delivered), matching ``score`` in [0, 1], ``dropped``
    (it never arrived; score and found are then not evaluated), the true camera-hole distance along
    the line of sight [m], and why it was not found."""

    tick: int
    found: bool
    score: float
    dropped: bool
    distance_m: float
    reason: str = ""

    @classmethod
    def _trusted(cls, tick: int, found: bool, score: float, dropped: bool, distance_m: float,
                 reason: str = "") -> VisionFrame:
        """The same value without the dataclass machinery (the per-frame path)."""
        out = object.__new__(cls)
        out.__dict__.update(tick=tick, found=found, score=score, dropped=dropped, distance_m=distance_m, reason=reason)
        return out


@dataclass(frozen=True)
class ScaledGain:
    """``G_s(S) = 1 + scale (G(S) - 1)``: the matching component's error-model scale."""

    mapping: ScoreGain
    scale: float

    @property
    def name(self) -> str:
        return f"{self.mapping.name}, excess x {self.scale:g}"

    def gain(self, score: float) -> float:
        return 1.0 + self.scale * (self.mapping.gain(score) - 1.0)


def estimate_error(estimate: Estimate, T_peg_hole_true: Array) -> tuple[Array, float]:
    """The estimate's error ``e = log(T_est^-1 T_true)`` (6,) [m, rad], hole frame, and its NEES.

    ``NEES = e^T cov_hole^-1 e`` (Bar-Shalom 2001, 5.4.2); chi-square with 6 degrees of freedom
    when the estimate is consistent.
    """
    T_est, cov = estimate.T_peg_hole_est, estimate.cov_hole
    if T_est is None or cov is None:
        raise InputError("estimate: a MISSING estimate has no pose, so no error")
    e = se3.log(se3.inv(T_est) @ np.asarray(T_peg_hole_true, dtype=np.float64))
    return e, float(e @ np.linalg.solve(cov, e))


def build_perception(world, config: PerceptionConfig, rng: np.random.Generator, *, calibration=None):
    """The trial's perception block for ``config.source``: the camera chain (:class:`Perception`, with
    the scenario's ``calibration`` procedures) or the motion-capture reference
    (:class:`shared_control.calibration.mocap.MocapPerception`, which needs no calibration)."""
    if config.source == "mocap":
        from shared_control.calibration.mocap import MocapPerception

        return MocapPerception(world, config, rng)
    return Perception(world, config, rng, calibration=calibration)


def deflected_link(L: Array, R_world_base2: Array, d_world: Array) -> Array:
    """The link ``T_flange2_base2`` (4, 4) an arm reports when its flange truly sits ``d_world`` (3,)
    [m, world frame] from where its encoders say: with ``T_world_flange_reported = trans(-d)
    T_world_flange_true``, ``L' = E^-1 T_flange_world trans(d) T_world_base2 = L trans(R_world_base2^T d)``."""
    out = L.copy()
    out[:3, 3] = L[:3, 3] + L[:3, :3] @ (R_world_base2.T @ d_world)
    return out


def _body_pose(data: mujoco.MjData, body: int) -> Array:
    T = np.eye(4)
    T[:3, :3] = data.xmat[body].reshape(3, 3)
    T[:3, 3] = data.xpos[body]
    return T


class Perception:
    """The perception block of a trial; see the module docstring.

    Parameters
    ----------
    world : shared_control.sim.world.World
        The trial's world; the rigid links (peg on flange, camera on flange, base to base) and the
        fixed hole are read from it at construction, at any tick.
    config : PerceptionConfig, optional
    rng : numpy.random.Generator
    checked_delivery : bool
        Deliver every sample through the public ``Sample``/``UncertainPose`` path (validated, slow);
        the default writes the same values straight into the sources (see :meth:`_deliver`).
    calibration : shared_control.calibration.CalibrationConfig, optional
        The scenario's calibration procedures: each replaces its link's drawn error and covariance
        with those of a simulated calibration (:func:`shared_control.calibration.trial.procedure_errors`).
    """

    def __init__(self, world, config: PerceptionConfig | None = None, rng: np.random.Generator | None = None,
                 *, checked_delivery: bool = False, calibration=None) -> None:
        if config is None:
            config = PerceptionConfig()
        if not isinstance(config, PerceptionConfig):
            raise InputTypeError(f"config: expected a PerceptionConfig, got {type(config).__name__}")
        if not isinstance(rng, np.random.Generator):
            raise InputTypeError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
        self.world, self.config = world, config
        self.checked_delivery = bool(checked_delivery)
        m, d = world.model, world.data
        self._data = d
        self._vision_period, self._est_period, self._robot_period = (
            config.vision_period, config.estimator_period, config.robot_period)
        cal_rng, self._frame_rng = rng.spawn(2)

        # ---- the true static links, from MuJoCo
        self._f2 = m.site("a2_flange").id
        self._f1 = m.site("a1_flange").id
        T_world_base2 = _body_pose(d, m.body("a2_base").id)
        T_world_base1 = _body_pose(d, m.body("a1_base").id)
        T_world_flange2 = self._site(self._f2)
        T_world_flange1 = self._site(self._f1)
        self._T_world_hole = world.T_world_hole_true()  # the taskboard is fixed
        true = {
            "tool": se3.inv(world.T_world_peg_true()) @ T_world_flange2,
            "base": se3.inv(T_world_base2) @ T_world_base1,
            "hand_eye": se3.inv(T_world_flange1) @ world.T_world_camera_true(),
        }
        self._T_base2_world, self._T_base1_world = se3.inv(T_world_base2), se3.inv(T_world_base1)

        # ---- the calibration errors, drawn once
        s = config.scales
        scales = {"tool": s.tool, "robot": s.robot, "base": s.base, "hand_eye": s.hand_eye}
        covs = calibration_covariances(true["tool"], true["base"], true["hand_eye"], scales)
        self.calibration = CalibrationErrors.draw(cal_rng, covs)
        if calibration is not None:  # the scenario's simulated calibration procedures replace their links' draws
            from shared_control.calibration.trial import procedure_errors

            self.calibration = procedure_errors(self.calibration, calibration, true, cal_rng, config.range_limit_m)
        mm = config.mismatch
        self._spread = float(mm.spread_ratio)
        if self._spread != 1.0:  # the truth r times as far off as the covariance says (the same draw, scaled)
            c0 = self.calibration
            xi = {k: v * self._spread for k, v in c0.xi.items()}
            for v in xi.values():
                v.setflags(write=False)
            self.calibration = CalibrationErrors(MappingProxyType(xi), c0.cov)
        cal = self.calibration
        # the other unmodelled errors, from a stream of their own (drawn only when a knob is set)
        u_bias, self._cam_scale_err, self._drift = np.zeros(3), 0.0, np.zeros(3)
        if mm.any:
            (mis_rng,) = rng.spawn(1)
            g = mis_rng.standard_normal(7)
            u_bias = g[:3] / np.linalg.norm(g[:3])
            self._cam_scale_err = float(mm.camera_scale_error * g[3])
            self._drift = mm.drift_m_per_s * g[4:] / np.linalg.norm(g[4:])
        self._corrupt_camera = self._cam_scale_err != 0.0 or bool(self._drift.any())
        self._deflection = float(mm.deflection_m_per_N)
        T_he_bias = se3.exp(np.concatenate([-mm.hand_eye_bias_m * u_bias, np.zeros(3)]))
        self._E1 = se3.exp(-cal.xi["robot1"])  # reported T_base_flange = true @ exp(-xi)
        self._E2_inv = se3.exp(cal.xi["robot2"])  # arm 2's link is the inverse: exp(xi) T_true^-1
        self._cov_r2, self._cov_r1 = cal.cov["robot2"], cal.cov["robot1"]
        self._T_world_base2 = T_world_base2
        # Ad(T) Sigma Ad(T)^T = Sigma for any T when Sigma is isotropic in translation and has no
        # rotational part (the KUKA model, eq. 2.17): then the inverted link's covariance is constant
        C = self._cov_r2
        iso = np.allclose(C[3:, :], 0.0, atol=0.0) and np.allclose(C[:3, :3], C[0, 0] * np.eye(3), rtol=1e-12, atol=0.0)
        self._cov_r2_link = C if iso else None
        self._link_r2 = np.eye(4)
        self._f2_pos, self._f2_mat = d.site_xpos[self._f2], d.site_xmat[self._f2]  # live views into MjData

        # ---- the vision model and the visibility score
        params = StereoParameters.from_file()
        if config.range_limit_m is not None:
            params = dataclasses.replace(params, range_limit=config.range_limit_m)
        camera = CameraModel(params, config.camera_method)  # type: ignore[arg-type]
        self.hole_surface = HoleSurface.from_taskboard(world.scene.taskboard)
        base_gain = ThesisGain.from_file() if config.score_mapping == "thesis" else InverseScoreGain()
        self.vision_model = VisionModel(ObjectPoseModel(camera, self.hole_surface),  # type: ignore[arg-type]
                                        MatchingModel(ScaledGain(base_gain, s.matching)), config.include_fit)
        q, n = self.hole_surface.score_points(config.score_points)
        Rh, ph = self._T_world_hole[:3, :3], self._T_world_hole[:3, 3]
        cam = world.scene.camera
        fy = math.radians(cam.fovy_deg)
        fx = 2.0 * math.atan(cam.width_px / cam.height_px * math.tan(0.5 * fy))
        self.visibility = RayVisibility(m, d, q @ Rh.T + ph, n @ Rh.T, params.grazing_limit, (fx, fy),
                                        exclude_body=m.body("camera_mount").id)
        self._camera_scale = s.camera
        hs = self.hole_surface
        self._geom = np.array([hs.half_side, hs.wall, hs.depth, hs.chamfer])
        self._sp = np.array([params.pixel_pitch, params.focal_length, params.disparity_sigma, params.focus_distance,
                             params.f_number, params.wavelength, params.baseline])
        self._corr_width, self._sin_graze = float(params.correlation_width), math.sin(params.grazing_limit)
        self._fit = np.empty((6, 6))
        self._T_meas = np.eye(4)
        self._stereo, self._include_fit = camera.method == "stereo", bool(self.vision_model.include_fit)
        self._drop_p = float(config.drop_probability)
        cid = m.camera("camera").id
        self._cam_pos, self._cam_mat = d.cam_xpos[cid], d.cam_xmat[cid]  # live views into MjData
        self._f1_pos, self._f1_mat = d.site_xpos[self._f1], d.site_xmat[self._f1]
        self._T_wc, self._T_ch, self._cov_scratch = np.eye(4), np.eye(4), np.zeros((6, 6))

        # ---- the estimator and its links
        cam_age = config.vision_timeout
        links = [
            LinkSpec("tool", "peg", "flange2"),
            LinkSpec("robot2", "flange2", "base2", 2 * self._robot_period, ROBOT_GROWTH),
            LinkSpec("base", "base2", "base1"),
            LinkSpec("robot1", "base1", "flange1", cam_age),
            LinkSpec("hand_eye", "flange1", "camera"),
            LinkSpec("camera", "camera", "hole", cam_age),
        ]
        self.estimator = ChainEstimator(links, config.estimator_rate_hz, output_frame="peg", method=config.propagation)
        now = world.tick
        for name, parent, child in (("tool", "peg", "flange2"), ("base", "base2", "base1"),
                                    ("hand_eye", "flange1", "camera")):
            T_nom = cal.nominal(name, true[name])
            if name == "hand_eye":
                T_nom = T_nom @ T_he_bias  # the bias beyond the covariance (identity without it)
            pose = UncertainPose(T_nom, cal.cov[name], parent, child)
            self.estimator.publish(name, Sample(pose, now, 0), now)
        self._src = self.estimator.sources
        self._seq = {"robot2": 0, "camera": 0}
        r2 = self._src["robot2"]
        self._r2_args = (self._f2_pos, self._f2_mat, True, self._E2_inv, self._T_world_base2, self._cov_r2_link, r2.T,
                         r2.cov, r2.state)
        # a frame's compiled call: its arguments before the gain and the draw, and after them (see _camera_deliver)
        c, r1 = self._src["camera"], self._src["robot1"]
        self._frame_head = (self._cov_scratch, self._stereo, self._include_fit, self._geom, self._sp, self._corr_width,
                            self._sin_graze, self._fit)
        self._frame_tail = (c.T, c.cov, c.state, self._f1_pos, self._f1_mat, self._T_base1_world, self._E1, self._cov_r1,
                            r1.T, r1.cov, r1.state)
        vm = self.vision_model
        self._found, self._detectable, self._gain = vm.matching.found, vm.object_pose.camera.detectable, vm.matching.mapping.gain
        #: The first tick after the last :meth:`tick` that did anything at which something is due
        #: (read-only; 0 before the first): a loop may skip the calls before it.
        self.next_due = 0
        self._last = 0  # the last tick that did anything: ticks strictly between it and next_due have nothing due
        periods = (self._robot_period, self._vision_period, self._est_period)
        self._every = min(periods) if all(p % min(periods) == 0 for p in periods) else 0
        #: The estimator's latest output with a pose (None before the first), and its latest output.
        self.estimate: Estimate | None = None
        self.last_output: Estimate | None = None
        self.last_vision: VisionFrame | None = None
        self.frames = {"total": 0, "dropped": 0, "not_found": 0, "found": 0}
        # the process model: both flanges' path since the last found frame (see "Vision loss")
        self._eps_t, self._eps_r = float(config.motion_sigma_per_m), float(config.motion_sigma_rad_per_rad)
        self._moved = np.zeros(2)  # [m], [rad]
        self._prev_p = np.stack([self._f1_pos, self._f2_pos])  # both flanges at the last sample
        self._prev_R = np.stack([self._f1_mat, self._f2_mat])
        self._motion_args = (self._f1_pos, self._f1_mat, self._f2_pos, self._f2_mat, self._prev_p, self._prev_R,
                             self._moved)

    # ------------------------------------------------------------------ the 1 kHz entry point
    def tick(self, tick: int) -> None:
        """Do whatever is due at ``tick`` (call once per tick, after ``World.step``)."""
        if self._last < tick < self.next_due:
            return  # nothing due (no period divides tick): the common case, one comparison
        rp, vp, ep = self._robot_period, self._vision_period, self._est_period
        if tick % rp == 0:
            self._robot_feedback(tick)
        if tick % vp == 0:
            self._vision_frame(tick)
        if tick % ep == 0:
            self._estimate(tick)
        self._last = tick
        q = self._every
        if q:  # every period a multiple of the shortest (the default: 10, 80, 10 ticks)
            self.next_due = q * (tick // q + 1)
        else:
            self.next_due = min(rp * (tick // rp + 1), vp * (tick // vp + 1), ep * (tick // ep + 1))

    def due(self, tick: int) -> bool:
        """True when :meth:`tick` has something to do at ``tick``: a loop may skip the call otherwise."""
        return not (tick % self._robot_period and tick % self._vision_period and tick % self._est_period)

    # ------------------------------------------------------------------ the blocks
    def _site(self, sid: int) -> Array:
        d = self._data
        T = np.eye(4)
        T[:3, :3] = d.site_xmat[sid].reshape(3, 3)
        T[:3, 3] = d.site_xpos[sid]
        return T

    def _deliver(self, name: str, T: Array, cov: Array, tick: int, seq: int) -> None:
        """Deliver a valid, in-order sample to source ``name``: what ``Source.publish`` does when it
        accepts one, without building an ``UncertainPose`` and a ``Sample`` (hundreds of us of
        validation on a 100 Hz path). Only for samples this class built itself: stamped ``tick``
        (never in the future, later than the last), a fresh ``seq``, ``T`` a rigid transform by
        construction and ``cov`` symmetric PSD; ``tests/test_perception.py`` checks that the
        estimates equal those of the public path. The per-tick paths do the same inside their
        compiled calls (:func:`~shared_control.vision._kernels.mark_delivered`)."""
        src = self._src[name]
        if self.checked_delivery:
            self.estimator.publish(name, Sample(UncertainPose(T, cov, src.parent, src.child), tick, seq), tick)
            return
        src.T[...] = T
        src.cov[...] = cov
        mark_delivered(src.state, tick, seq)

    def _robot_feedback(self, tick: int) -> None:
        # link T_flange2_base2 = (T_base2_flange2_true E2)^-1 = E2^-1 T_flange2_world T_world_base2
        seq = self._seq["robot2"] = self._seq["robot2"] + 1
        cov = self._cov_r2_link
        if cov is not None and not self.checked_delivery:  # the link and its delivery in one compiled call
            deliver_robot_link(*self._r2_args, tick, seq)
            if self._deflection > 0.0:
                self._deflect(tick)
            return
        L = self._link_r2
        site_link(self._f2_pos, self._f2_mat, True, self._E2_inv, self._T_world_base2, L)
        if cov is None:  # a general covariance: Ad(T_rep) Sigma Ad(T_rep)^T, T_rep = L^-1
            A = se3.adjoint(se3.inv(L))
            cov = A @ self._cov_r2 @ A.T
        self._deliver("robot2", L, cov, tick, seq)
        if self._deflection > 0.0:
            self._deflect(tick)

    def _deflect(self, tick: int) -> None:
        """Arm 2's unreported deflection under load (:class:`~shared_control.vision.config.ModelMismatch`)
        applied to the link just delivered: :func:`deflected_link`."""
        F = self.world.contact_wrench_from_flange()[:3]
        L = self._src["robot2"].T
        L[...] = deflected_link(L, self._T_world_base2[:3, :3], self._deflection * F)

    def _not_found(self, T_camera_hole: Array, score: float, cov: Array) -> str:
        """Why the object is not found at this score and pose (score 0, out of range), or "" and, for a
        camera other than stereo, its position covariance ``R^T C(z) R`` (hole frame) in ``cov``."""
        if not self._found(score):
            return "score 0: object not found (thesis 2.3.2)"
        z = float(T_camera_hole[2, 3])
        if not self._detectable(z):
            return f"distance {z:.3f} m outside (0, {self.vision_model.object_pose.camera.params.range_limit} m]"
        if not self._stereo:
            cam = self.vision_model.object_pose.camera
            R = T_camera_hole[:3, :3]
            cov[...] = 0.0
            cov[:3, :3] = R.T @ cam.covariance_camera(z) @ R
        return ""

    @staticmethod
    def _unmeasurable(n: int) -> str:
        """Why a fit of ``n`` facing points (-1: ill-conditioned) gives no pose."""
        return (f"only {n} model points face the camera at this pose; the hole is not measurable"
                if n >= 0 else "the facing model points do not determine a pose")

    def _camera_covariance(self, T_camera_hole: Array, score: float) -> tuple[Array | None, str]:
        """``VisionModel.observe``'s covariance, from the same model parts without its wrappers:
        ``G_s(S) (R^T C(z) R + Sigma_fit)`` (hole frame), or None and the reason it is not found."""
        cov = np.empty((6, 6))
        reason = self._not_found(T_camera_hole, score, cov)
        if reason:
            return None, reason
        if self._stereo:
            stereo_position_covariance(T_camera_hole, self._sp, cov)
        if self._include_fit:
            n = hole_fit_covariance(T_camera_hole, self._geom, self._sp, self._corr_width, self._sin_graze, self._fit)
            if n < 3:
                return None, self._unmeasurable(n)
            cov += self._fit
        cov *= self._gain(score) * self._camera_scale
        return cov, ""

    def _vision_frame(self, tick: int) -> None:
        rng = self._frame_rng
        u, z = rng.random(), rng.standard_normal(6)  # the frame's draws, used or not (module docstring)
        if self._spread != 1.0:
            z = z * self._spread
        dropped = bool(u < self._drop_p)
        T_world_camera, T_camera_hole = self._T_wc, self._T_ch  # reused: nothing keeps them
        camera_poses(self._cam_pos, self._cam_mat, _RX180, self._T_world_hole, T_world_camera, T_camera_hole)
        dist = float(T_camera_hole[2, 3])
        frames = self.frames
        frames["total"] += 1
        if dropped:
            frames["dropped"] += 1
            self.last_vision = VisionFrame._trusted(tick, False, 0.0, True, dist, "dropped: the frame never arrived")
            return
        score = self.visibility.score(T_world_camera)
        self._seq["camera"] += 1
        seq = self._seq["camera"]
        if self.checked_delivery:
            cov, reason = self._camera_covariance(T_camera_hole, score)
            if cov is not None:
                perturb(T_camera_hole, cov, z, self._T_meas)  # T_meas = T_true exp(-xi): T_true = T_meas exp(xi)
                self._deliver("camera", self._T_meas, cov, tick, seq)
                T_b1f1 = self._T_base1_world @ self._site(self._f1) @ self._E1  # arm 1 at the capture tick
                self._deliver("robot1", T_b1f1, self._cov_r1, tick, seq)
        else:
            cov, reason = self._camera_deliver(T_camera_hole, score, z, tick, seq)
        if cov is None:
            frames["not_found"] += 1
            self.estimator.publish("camera", Sample(None, tick, seq, found=False), tick)
            self.last_vision = VisionFrame._trusted(tick, False, score, False, dist, reason)
            return
        frames["found"] += 1
        self.last_vision = VisionFrame._trusted(tick, True, score, False, dist)
        if self._corrupt_camera:  # intrinsics scale error and mount drift, unmodelled
            T = self._src["camera"].T
            T[:3, 3] = (1.0 + self._cam_scale_err) * T[:3, 3] + (tick / 1000.0) * self._drift
        self._track_motion()
        self._moved[:] = 0.0  # a fresh frame: nothing has moved since it

    def _camera_deliver(self, T_camera_hole: Array, score: float, z: Array, tick: int,
                        seq: int) -> tuple[Array | None, str]:
        """:meth:`_camera_covariance`, the measurement and both deliveries (camera, arm 1 at the capture
        tick) in one compiled call (:func:`~shared_control.vision._kernels.deliver_camera_frame`);
        returns the covariance delivered, or None and the reason the object is not found."""
        cov = self._cov_scratch
        reason = self._not_found(T_camera_hole, score, cov)
        if reason:
            return None, reason
        factor = self._gain(score) * self._camera_scale
        n = deliver_camera_frame(T_camera_hole, *self._frame_head, factor, z, *self._frame_tail, tick, seq)
        if self._include_fit and n < 3:
            return None, self._unmeasurable(n)
        return cov, ""

    def _track_motion(self) -> None:
        """Add both flanges' motion since the last call to the path since the frame (:attr:`motion_since_frame`),
        one compiled call (:func:`~shared_control.vision._kernels.track_motion`)."""
        track_motion(*self._motion_args)

    @property
    def motion_since_frame(self) -> tuple[float, float]:
        """The path ``(d [m], a [rad])`` both flanges travelled since the last found frame, as of the
        last estimator output (module docstring, "Vision loss")."""
        return float(self._moved[0]), float(self._moved[1])

    def _estimate(self, tick: int) -> None:
        self._track_motion()
        st, sr = self._eps_t * self._moved[0], self._eps_r * self._moved[1]
        out, grown = self.estimator.tick_grown(tick, st * st, sr * sr)  # one compiled call
        self.last_output = out
        if out.flags._value_ & _MISSING:  # a plain int (cheaper to test than the Flag)
            return  # no estimate until every link has had a valid sample (the first found frame)
        self.estimate = grown
