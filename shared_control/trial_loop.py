"""The 1 kHz loop of one trial (see :mod:`shared_control.trial` for the data flow) and its signal buffers.

:class:`TrialLoop` builds the trial's state (pre-positioning, mapping, channels, passivity ports)
and runs one of two loops, :meth:`TrialLoop._run6` (6-DoF master) or :meth:`TrialLoop._run1`
(1-DoF joystick). Each packs the components' per-tick vectors into two arenas (``_pack6``,
``_pack1``; layouts and kernels in :mod:`shared_control._trial_kernels`, checked before the first
tick) and does per tick, in Python, only the operator's ``act``, ``World.step``, ``Perception.tick``
on the ticks it has something to do, and what is rare (video frames, estimator outputs, camera
records, a changed alignment stiffness); everything else is one compiled call. The compiled ticks
write a row table that :meth:`TrialLoop._derived_signals` scatters into :class:`Signals` after the
loop (or, while a recording streams, for the rows it asks for with :meth:`TrialLoop.fill_rows`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared_control.errors import SharedControlError
from shared_control.scenario import Scenario
from shared_control.teleop.channel import Channel
from shared_control.teleop.mapping import Mapping6
from shared_control.teleop.passivity import EnergyPort
from shared_control.uncertainty import se3

Array = NDArray[np.float64]

#: Below this environment force [N] the peg counts as out of contact for the metrics (the
#: taskboard sensor's force with the peg resting lightly is several times larger; its noise floor
#: in free motion is below 1e-6 N).
CONTACT_MIN_N = 0.1
#: Every this many ticks the loop checks that the state is finite.
FINITE_CHECK_TICKS = 50

#: Per-tick signals: name -> trailing shape. World (task) frame unless the comment says otherwise.
SIGNALS: dict[str, tuple[int, ...]] = {
    "depth_m": (),            # insertion depth of the peg tip along the hole axis (truth) [m]
    "p_peg": (3,),            # true peg tip position, world [m]
    "f_env": (3,),            # true environment force on the peg (taskboard sensor, weight removed) [N]
    "contact": (),            # 1.0 when |f_env| > CONTACT_MIN_N
    "f_ft": (3,),             # wrist F/T contact force as measured (weight removed) [N]
    "f_felt": (3,),           # force of the master's motor on the hand, task axes, master units [N]
    "f_fb": (3,),             # its feedback part (after saturation / TDPA, same factor) [N]
    "f_guid": (3,),           # its guidance part [N]
    "t_guid": (3,),           # guidance torque rendered on a 6-DoF master [Nm]
    "f_guid_slave": (6,),     # guidance wrench computed at the remote site, world, at the tip
    "axis": (3,),             # 1-DoF: the joystick axis (z of the alignment reference) in the task frame
    "f_hand": (3,),           # the hand's force on the handle, master frame (1-DoF: column 0) [N]
    "v_master": (3,),         # master velocity, master frame (1-DoF: column 0) [m/s]
    "w_master": (3,),         # master angular velocity (6-DoF) [rad/s]
    "p_master": (3,),         # master position (1-DoF: column 0) [m]
    "r_master": (3,),         # 6-DoF handle orientation, rotation vector log(R) in the master base frame [rad]
    "gain_diag": (6,),        # guidance gain matrix in use, diagonal [N/m x3, Nm/rad x3]
    "gain_scale": (6,),       # per-direction fraction of nominal
    "cov": (6, 6),            # estimator's cov_hole (hole frame, SI), as guidance saw it (NaN before the first)
    "est_valid": (),          # 1.0 when the estimate is valid
    "est_err": (6,),          # e = log(T_peg_hole_used^-1 T_peg_hole_true), hole frame (held between updates)
    "nees": (),               # xi^T cov_hole^-1 xi (held between estimator updates)
    "stiffness": (6,),        # slave stiffness in use [N/m, Nm/rad]
    # for recordings (shared_control.recording): the scene's pose, the estimate in the world, vision, TDPA books
    "qpos": (14,),            # MuJoCo joint positions: arm 1 (camera) joints 1-7, then arm 2 (slave) joints 1-7 [rad]
    "R_peg": (3, 3),          # true peg-tip orientation, world
    "T_world_hole_est": (4, 4),  # estimated hole in the world, T_world_peg T_peg_hole_est (held; NaN before the first)
    "vision": (4,),           # at a camera frame's tick: [1, found, dropped, matching score]; zeros elsewhere
    "energy": (5,),           # TDPA only: master port in, out, dissipated, slave port in [J], master controller active
}

#: The signals the loop itself writes, in the order :meth:`TrialLoop._run` unpacks them.
_LOOP_SIGNALS = ("depth_m", "p_peg", "f_env", "contact", "f_ft", "f_felt", "f_fb", "f_guid", "t_guid", "f_guid_slave",
                 "axis", "f_hand", "v_master", "w_master", "p_master", "gain_diag", "gain_scale", "cov", "est_valid",
                 "est_err", "nees", "stiffness")


class Signals:
    """Preallocated per-tick arrays (``n`` rows; ``used`` of them filled). ``signals["f_env"]`` is a view."""

    def __init__(self, n: int, tick_s: float) -> None:
        self.n, self.used, self.tick_s = int(n), 0, float(tick_s)
        self.arrays = {k: np.zeros((self.n, *s)) for k, s in SIGNALS.items()}
        for k in ("cov", "est_err", "nees", "T_world_hole_est"):
            self.arrays[k].fill(np.nan)

    def __getitem__(self, name: str) -> Array:
        return self.arrays[name][: self.used]

    @property
    def t_s(self) -> Array:
        """Trial time of each filled row [s]."""
        return np.arange(self.used) * self.tick_s


def _inv_into(T: Array, out: Array) -> None:
    """``out = T^-1`` for a rigid transform (4, 4)."""
    R = T[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -(R.T @ T[:3, 3])
    out[3, 3] = 1.0


def _min_jerk(u: float) -> tuple[float, float]:
    u = min(max(u, 0.0), 1.0)
    return 10 * u**3 - 15 * u**4 + 6 * u**5, 30 * u**2 - 60 * u**3 + 30 * u**4


#: The 1-DoF loop's "no hand read yet".
_NO_HAND = object()


def _biased(est: Any, bias_T: Array) -> Any:
    """The estimate with ``T_peg_hole_est exp(hat(bias))`` (a right perturbation in the hole frame)."""
    import dataclasses

    return dataclasses.replace(est, T_peg_hole_est=est.T_peg_hole_est @ bias_T)


class TrialLoop:
    """State and stepping of one trial; :meth:`run` returns ``(status, reason)``."""

    def __init__(self, scenario: Scenario, comp: Any) -> None:
        from shared_control.operator.protocol import OperatorContext, OperatorObservation, handle_peg_rotation

        s = self.scenario = scenario
        self.world, self.master, self.operator = comp.world, comp.master, comp.operator
        self.perception, self.guidance = comp.perception, comp.guidance
        w, m = self.world, self.master
        self.tick_s = s.tick_s
        if abs(w.dt_s - self.tick_s) > 1e-12 or abs(m.tick_s - self.tick_s) > 1e-12:
            raise SharedControlError(f"ticks differ: world {w.dt_s!r} s, master {m.tick_s!r} s, scenario {self.tick_s!r} s")
        self.one_dof = s.master.kind == "1dof"
        c = s.coupling
        self.sp, self.sf = c.position_scale, c.force_scale
        self.signals = Signals(s.n_ticks, self.tick_s)
        if w.model.nq != SIGNALS["qpos"][0]:
            raise SharedControlError(f"the world's model has {w.model.nq} joint positions; the signal qpos holds "
                                     f"{SIGNALS['qpos'][0]}")
        self.success_tick: int | None = None
        # the arm's impedance, then the pre-positioning move to the start
        w.set_stiffness(np.asarray(s.arm.stiffness), damping_ratio=np.full(6, s.arm.damping_ratio), immediately=True)
        w.set_stiffness_rate(np.asarray(s.arm.stiffness_rate))
        self._preposition()
        self.tick0 = w.tick
        T0 = self.T_start = w.T_world_peg_true()
        T0[:3, 3] = self._p_start
        T0[:3, :3] = self._R_start
        self.T_world_hole_true = w.T_world_hole_true()  # the board is fixed
        self.arm_stiffness = np.asarray(s.arm.stiffness, dtype=float)
        # mapping, channels, passivity ports
        g = comp.rngs
        if self.one_dof:
            p = m.params
            ctx = OperatorContext(master_kind="1dof", tick_s=self.tick_s, time_limit_s=s.time_limit_s,
                                  position_scale=self.sp, force_scale=self.sf, workspace_shape="range",
                                  workspace_m=tuple(p.range_m))
            self.x0 = float(m.position_measured)
            self.fwd = Channel(c.forward, self.tick_s, 3, g["channel_forward"], np.array([self.x0, 0.0, 0.0]))
        else:
            p = m.params
            self.mapping = Mapping6(self.sp, self.sf)
            pm, Rm = m.pose_measured()
            self.mapping.engage(pm, Rm, T0[:3, 3], T0[:3, :3])
            ctx = OperatorContext(master_kind="6dof", tick_s=self.tick_s, time_limit_s=s.time_limit_s,
                                  position_scale=self.sp, force_scale=self.sf, workspace_shape=p.workspace,
                                  workspace_m=tuple(p.workspace_m),
                                  R_handle_peg=handle_peg_rotation(Rm, self.mapping.R_tm, T0[:3, :3]))
            init = np.concatenate([T0[:3, 3], T0[:3, :3].ravel(), np.zeros(7)])
            self.fwd = Channel(c.forward, self.tick_s, 19, g["channel_forward"], init)
        z0 = T0[:3, 2].copy()
        self.bwd = Channel(c.backward, self.tick_s, 13, g["channel_backward"], np.concatenate([np.zeros(10), z0]))
        import dataclasses

        video_cfg = dataclasses.replace(c.backward, period_s=s.video_period_s)
        self.video = Channel(video_cfg, self.tick_s, 17, g["video"], np.concatenate([self._T_peg_hole().ravel(), [0.0]]))
        self.port_m, self.port_s = EnergyPort(self.tick_s), EnergyPort(self.tick_s)
        self.tdpa = c.passivity == "tdpa"
        b = np.asarray(s.estimate_bias, dtype=float)
        self.bias_T = se3.exp(b) if np.any(b != 0.0) else None
        self.obs = OperatorObservation()
        self.operator.reset(ctx)
        w.set_setpoint(T0)

    # ------------------------------------------------------------------------------------------ setup
    def _preposition(self) -> None:
        """Move the peg from its aligned start to ``start_offset_m`` (min-jerk, 80 % of the time, then hold)."""
        s, w = self.scenario, self.world
        T = w.T_world_peg_true()
        p0, R0 = T[:3, 3].copy(), T[:3, :3].copy()
        d = np.asarray(s.start_offset_m, dtype=float)
        n = int(round(s.preposition_s / self.tick_s))
        n_move = int(0.8 * n)
        tw = np.zeros(6)
        for k in range(n):
            if n_move > 0 and k < n_move:
                u, du = _min_jerk((k + 1) / n_move)
                T[:3, 3] = p0 + u * d
                tw[:3] = d * (du / (n_move * self.tick_s))
            else:
                T[:3, 3] = p0 + d
                tw[:3] = 0.0
            w.set_setpoint(T, tw)
            w.step()
        self._p_start, self._R_start = p0 + d, R0

    def _T_peg_hole(self) -> Array:
        Tp = self.world.T_world_peg_true()
        return se3.inv(Tp) @ self.world.T_world_hole_true()

    # ------------------------------------------------------------------------------------------ run
    def run(self, progress=None) -> tuple[str, str]:
        """Step until inserted, the operator stops, the time limit or a failure."""
        try:
            out = self._run(progress)
        except SharedControlError as exc:
            self.signals.used = self._k
            out = "failed", f"{type(exc).__name__}: {exc}"
        except FloatingPointError as exc:
            self.signals.used = self._k
            out = "failed", f"non-finite arithmetic: {exc}"
        self._hold_estimate_rows()
        self._derived_signals()
        return out

    def fill_rows(self, k0: int, k1: int) -> None:
        """Fill the derived and held signals of rows ``k0 .. k1-1`` now, as the end of :meth:`run` does for all.

        For streaming a running trial's signals (:mod:`shared_control.recording`): call it from the
        ``progress`` callback with rows the loop has finished (``k1`` at most the current tick). The
        end of :meth:`run` recomputes every row, so calling this changes no signal and no metric.
        """
        self._hold_estimate_rows(k0, k1)
        self._derived_signals(k0, k1)

    def _derived_signals(self, k0: int = 0, k1: int | None = None) -> None:
        """Signals filled after the loop: the loop's row table scattered (6-DoF or 1-DoF), contact, gain
        diagonal, stiffness (6-DoF: constant after the start)."""
        n, A = self.signals.used if k1 is None else k1, self.signals.arrays
        rows = getattr(self, "_rows", None)
        if rows is not None and n > k0:  # the 6-DoF tick's rows (layout ROW_* of _trial_kernels)
            from shared_control import _trial_kernels as TRK
            from shared_control.teleop import _kernels as TK

            r = rows[k0:n]
            for key, col in (("p_master", TK.M_P), ("v_master", TK.M_V), ("w_master", TK.M_W), ("f_felt", TK.M_F),
                             ("t_guid", TK.M_T), ("f_hand", TK.M_HF), ("p_peg", TRK.ROW_PPEG),
                             ("f_env", TRK.ROW_FENV), ("f_ft", TRK.ROW_FFT), ("f_fb", TRK.ROW_FFB),
                             ("f_guid", TRK.ROW_FG)):
                A[key][k0:n] = r[:, col:col + 3]
            A["r_master"][k0:n] = se3.so3_log(r[:, TK.M_R:TK.M_R + 9].reshape(n - k0, 3, 3))
            A["depth_m"][k0:n] = r[:, TRK.ROW_DEPTH]
            A["f_guid_slave"][k0:n] = r[:, TRK.ROW_FGS:TRK.ROW_FGS + 6]
            A["gain_scale"][k0:n] = r[:, TRK.ROW_GS:TRK.ROW_GS + 6]
            A["energy"][k0:n] = r[:, TRK.ROW_EN:TRK.ROW_EN + 5]
            A["R_peg"][k0:n] = r[:, TRK.ROW_RPEG:TRK.ROW_RPEG + 9].reshape(n - k0, 3, 3)
            A["qpos"][k0:n] = r[:, TRK.ROW_QPOS:]
        rows1 = getattr(self, "_rows1", None)
        if rows1 is not None and n > k0:  # the 1-DoF tick's rows (layout ROW1_* of _trial_kernels)
            from shared_control import _trial_kernels as TRK

            r = rows1[k0:n]
            for key, col, width in (("p_peg", TRK.ROW1_PPEG, 3), ("f_env", TRK.ROW1_FENV, 3), ("f_ft", TRK.ROW1_FFT, 3),
                                    ("f_felt", TRK.ROW1_FELT, 3), ("f_fb", TRK.ROW1_FFB, 3), ("f_guid", TRK.ROW1_FG, 3),
                                    ("f_guid_slave", TRK.ROW1_FGS, 6), ("axis", TRK.ROW1_AXIS, 3),
                                    ("gain_scale", TRK.ROW1_GS, 6), ("stiffness", TRK.ROW1_STIFF, 6),
                                    ("energy", TRK.ROW1_EN, 5)):
                A[key][k0:n] = r[:, col:col + width]
            for key, col in (("f_hand", TRK.ROW1_FHAND), ("v_master", TRK.ROW1_VM), ("p_master", TRK.ROW1_PM)):
                A[key][k0:n, 0] = r[:, col]  # the joystick: column 0
            A["depth_m"][k0:n] = r[:, TRK.ROW1_DEPTH]
            A["R_peg"][k0:n] = r[:, TRK.ROW1_RPEG:TRK.ROW1_RPEG + 9].reshape(n - k0, 3, 3)
            A["qpos"][k0:n] = r[:, TRK.ROW1_QPOS:]
        fe = A["f_env"][k0:n]
        A["contact"][k0:n] = np.einsum("ij,ij->i", fe, fe) > CONTACT_MIN_N * CONTACT_MIN_N
        A["gain_diag"][k0:n] = A["gain_scale"][k0:n] * np.asarray(self.scenario.guidance.stiffness, dtype=float)
        if not self.one_dof:  # only the 1-DoF alignment changes the slave's stiffness after the start
            A["stiffness"][k0:n] = self.world.controller.k_cur

    def _hold_estimate_rows(self, k0: int = 0, k1: int | None = None) -> None:
        """The estimate's error and NEES at each estimator output, then a sample-and-hold between outputs.

        ``e = log(T_peg_hole_est^-1 T_peg_hole_true)`` (hole frame, as
        :func:`shared_control.vision.perception.estimate_error`) and ``NEES = e^T cov_hole^-1 e``
        (a pseudo-inverse where the covariance is singular, e.g. error models scaled to 0).
        """
        rows = getattr(self, "_est_rows", None)
        if rows is None:
            return
        n = self.signals.used if k1 is None else k1
        A = self.signals.arrays
        valid = k0 + np.flatnonzero(rows[k0:n] & (A["est_valid"][k0:n] > 0.5))
        if valid.size:
            T_true = self._T_true_rows[valid] @ self.T_world_hole_true  # T_peg_world T_world_hole
            e = se3.log(se3.inv(self._T_est_rows[valid]) @ T_true)
            cov = A["cov"][valid]
            try:
                nees = np.einsum("ij,ij->i", e, np.linalg.solve(cov, e[..., None])[..., 0])
            except np.linalg.LinAlgError:
                nees = np.einsum("ij,ijk,ik->i", e, np.linalg.pinv(cov, hermitian=True), e)
            A["est_err"][valid] = e
            A["nees"][valid] = nees
        idx = np.where(rows[:n], np.arange(n), -1)
        np.maximum.accumulate(idx, out=idx)
        idx = idx[k0:]
        have = idx >= 0
        for key in ("cov", "est_valid", "est_err", "nees", "T_world_hole_est"):
            a = A[key]
            a[k0:n][have] = a[idx[have]]

    def _run(self, progress) -> tuple[str, str]:
        n = self.signals.n
        self._k = 0
        self._seen = False
        self._vb = np.zeros(17)
        self._est_rows = np.zeros(n, dtype=bool)  # rows written at estimator outputs (held after the loop)
        # the estimate and the truth at each output; the errors are computed in one batch after the loop
        self._T_est_rows = np.zeros((n, 4, 4))
        self._T_true_rows = np.zeros((n, 4, 4))
        return self._run1(progress) if self.one_dof else self._run6(progress)

    # ------------------------------------------------------------------------------------------ shared steps
    def _video_push(self, k: int) -> None:
        """A video frame of the true peg-hole pose and whether it is inserted, into the video channel."""
        w, vb = self.world, self._vb
        Tph = se3.inv(w.T_world_peg_true()) @ self.T_world_hole_true
        vb[:16] = Tph.ravel()
        vb[16] = 1.0 if w.insertion_depth_m() >= self.scenario.insertion_depth_m else 0.0
        self.video.push(k, vb)

    def _video_pull(self, k: int) -> None:
        """What the operator's screen shows at tick ``k``, into the observation."""
        video, obs = self.video, self.obs
        rv = video.pull(k)
        if not self._seen and video.held_send_tick >= 0:
            self._seen = True
        obs.T_peg_hole_seen = rv[:16].reshape(4, 4)
        obs.inserted_seen = bool(rv[16] > 0.5)
        obs.seen = self._seen

    def _record_estimate(self, k: int, est: Any, T_peg: Array) -> None:
        """Row ``k`` of an estimator output: covariance, estimate in the world, the pair for the errors."""
        A = self.signals.arrays
        A["cov"][k] = est.cov_hole
        np.matmul(T_peg, est.T_peg_hole_est, out=A["T_world_hole_est"][k])
        self._est_rows[k] = True
        if est.valid:
            A["est_valid"][k] = 1.0
            self._T_est_rows[k] = est.T_peg_hole_est
            _inv_into(T_peg, self._T_true_rows[k])

    def _record_vision(self, k: int, lv: Any) -> None:
        row = self.signals.arrays["vision"][k]
        row[0], row[1], row[2], row[3] = 1.0, lv.found, lv.dropped, lv.score

    def _end(self, k: int, status: str, reason: str) -> tuple[str, str]:
        self.signals.used = k + 1
        if status == "success":
            self.success_tick = k
        return status, reason

    def _stopped(self, k: int) -> tuple[str, str]:
        st = str(getattr(self.operator, "status", "done"))
        return self._end(k, "gave_up", f"the operator stopped ({st}) at {k * self.tick_s:.3f} s before the insertion depth")

    def _timeout(self) -> tuple[str, str]:
        s = self.scenario
        self.signals.used = self.signals.n
        return "timeout", f"the insertion depth {s.insertion_depth_m:g} m was not reached within {s.time_limit_s:g} s"

    # ------------------------------------------------------------------------------------------ 6-DoF
    def _pack6(self) -> tuple[Array, NDArray[np.int64]]:
        """The 6-DoF tick's state in two arenas (layout ``T_*`` of :mod:`._trial_kernels`); the
        components' attributes are rebound to their views, so their own methods work on the same numbers."""
        from shared_control import _trial_kernels as TRK
        from shared_control import checks
        from shared_control.guidance import _kernels as GK
        from shared_control.teleop._arena import pack_arrays

        w, m, fwd, bwd = self.world, self.master, self.fwd, self.bwd
        self._fb, self._bb = np.zeros(TRK.FB_LEN), np.zeros(TRK.BB_LEN)
        self._T_set, self._tw = self.T_start.copy(), np.zeros(6)
        self._io, self._T_peg, self._env = np.zeros(18), np.eye(4), np.zeros(6)
        self._f_last, self._x_last = np.zeros(3), np.zeros(3)
        self._ob = m._S[:TRK.N_OB].copy()
        self._q = np.array(w.loop_kernel_args()[7])
        T_hole = self.T_world_hole_true
        z = T_hole[:3, 2].copy()
        c = self._consts = np.zeros(TRK.K_SIZE)
        c[TRK.K_SP], c[TRK.K_SF] = self.sp, self.sf
        c[TRK.K_ZHOLE:TRK.K_ZHOLE + 3] = z
        c[TRK.K_DHOLE] = float(z @ T_hole[:3, 3])
        c[TRK.K_GOAL], c[TRK.K_TOL] = self.scenario.insertion_depth_m, checks.ROTATION_TOL
        board = w.board_sensor()
        c[TRK.K_BW:TRK.K_BW + 3], c[TRK.K_BCOM:TRK.K_BCOM + 3] = board["weight"], board["com"]
        self._iconsts = np.array([self.tdpa, board["force_adr"], board["torque_adr"], board["site"], Channel._BLOCK],
                                 dtype=np.int64)
        floats = [(self, "_fb"), (fwd, "_vals"), (fwd, "_F"), (fwd, "_u"), (fwd, "_held"), (self, "_bb"),
                  (bwd, "_vals"), (bwd, "_F"), (bwd, "_u"), (bwd, "_held"), (m, "_S"), (m, "_C"), (m, "_H"),
                  (self.mapping, "A"), (self.port_m, "E"), (self.port_s, "E"), (self, "_T_set"), (self, "_tw"),
                  (self, "_io"), (self, "_T_peg"), (self, "_env"), (self, "_f_last"), (self, "_x_last"),
                  (self, "_ob"), GK.G_SIZE, (self, "_q"), (self, "_consts")]
        ints = [(fwd, "_sent"), (fwd, "_I"), (bwd, "_sent"), (bwd, "_I"), (self, "_iconsts")]
        Fa, Ia = pack_arrays(floats, ints, TRK.T_HEADER)
        TRK.check_layout(Fa, Ia, one_dof=False)
        self.guidance.adopt_state(Fa[Ia[TRK.T_G]:Ia[TRK.T_G] + GK.G_SIZE])
        return Fa, Ia

    def _hand6_args(self, hand: Any) -> tuple:
        """The hand's arguments of ``tick6``: its arrays, packed in the compiled tick, when they are
        float64 of the right shapes (the step coefficients packed here when the gains change), else
        the hand packed here (and ``pack`` False)."""
        from shared_control.teleop.masters import Hand6

        m = self.master
        if type(hand) is Hand6:
            f, t, p, R = hand[0], hand[1], hand[2], hand[3]
            nd, f64 = np.ndarray, np.float64
            if (type(f) is nd and type(t) is nd and type(p) is nd and type(R) is nd and f.dtype == f64
                    and t.dtype == f64 and p.dtype == f64 and R.dtype == f64 and f.shape == (3,)
                    and t.shape == (3,) and p.shape == (3,) and R.shape == (3, 3)):
                if (hand[4], hand[5], hand[7]) != m._coef_key:  # stiffness, damping, rotational damping
                    m._pack_hand(hand)
                m._hand_b = hand[5]
                return True, f, t, p, R, float(hand[6])
        m._pack_hand(hand)
        return self._no_hand

    def _run6(self, progress) -> tuple[str, str]:
        """The 6-DoF loop: per tick the operator, the world's step, perception, then one compiled call
        (:func:`shared_control._trial_kernels.tick6`) for everything else; Python only for what is rare."""
        from shared_control import _trial_kernels as TRK
        from shared_control.teleop import _kernels as TK
        from shared_control.teleop.masters import Hand6

        w, m, op, perc, guid, obs = self.world, self.master, self.operator, self.perception, self.guidance, self.obs
        n, bias_T, fwd, bwd = self.signals.n, self.bias_T, self.fwd, self.bwd
        Fa, Ia = self._pack6()
        nq = w.model.nq
        rows = self._rows = np.zeros((n, TRK.ROW_QPOS + nq))
        sd, site_xpos, site_xmat, xipos, cvel, subtree_com, P, _ = w.loop_kernel_args()
        qpos = w.data.qpos  # a live view
        # the observation's arrays are views of _ob, refreshed by tick6 (the operator protocol: copy what you keep)
        ob = self._ob
        obs.p_m, obs.R_master = ob[TK.M_PM:TK.M_PM + 3], ob[TK.M_RM:TK.M_RM + 9].reshape(3, 3)
        obs.v_m_s3, obs.omega_rad_s = ob[TK.M_V:TK.M_V + 3], ob[TK.M_W:TK.M_W + 3]
        obs.force_felt3_N, obs.torque_felt_Nm = ob[TK.M_F:TK.M_F + 3], ob[TK.M_T:TK.M_T + 3]
        m._hand_key = None  # the loop packs the hand itself: a later Impedance6Dof.step repacks
        self._no_hand = (False, np.zeros(3), np.zeros(3), np.zeros(3), np.eye(3), 0.0)
        tick6, out6 = TRK.tick6, TRK.outgoing6
        F_SUCCESS, F_NONFINITE, F_REFUSED, F_WRENCH, F_REFILL_B, F_OUT = (
            TRK.F_SUCCESS, TRK.F_NONFINITE, TRK.F_REFUSED, TRK.F_WRENCH, TRK.F_REFILL_B, TRK.F_OUT)
        video, video_every = self.video, self.video.period_ticks
        # without jitter a frame can only arrive delay ticks after a send tick: pull on those ticks only
        video_any, video_off = video.jitter_ticks > 0, video.delay_ticks % video_every
        second = int(round(1.0 / self.tick_s))
        last_vision = perc.last_vision
        last_hand, h_args = None, self._no_hand
        raw_est = None
        fwd._refill()
        refused = not out6(0, Fa, Ia, P)  # the outgoing half of tick 0
        for k in range(n):
            self._k = k
            obs.tick = k
            if not k % video_every:
                self._video_push(k)
            if video_any or not (k - video_off) % video_every or k == 0:
                self._video_pull(k)
            hand = op.act(obs)
            if refused:
                w.set_setpoint(self._T_set, self._tw)  # raises with the reason
            if hand is not last_hand:
                # a new Hand6 of the same arrays and gains (the operator refills its arrays in place): as before
                v, last_hand = last_hand, hand
                if not (h_args[0] and type(hand) is Hand6 and hand[0] is v[0] and hand[1] is v[1] and hand[2] is v[2]
                        and hand[3] is v[3] and hand[4:] == v[4:]):
                    h_args = self._hand6_args(hand)
            w.step()
            if w.tick >= perc.next_due:  # Perception.tick has something to do (else it returns at once)
                perc.tick(w.tick)
            est = perc.estimate
            if est is not raw_est:  # an estimator output (100 Hz): anchored by the guidance, recorded
                raw_est = est
                if est is not None and bias_T is not None:
                    est = _biased(est, bias_T)
                T_peg = w.T_world_peg_true()
                guid.take(est, T_peg)
                if est is not None:
                    self._record_estimate(k, est, T_peg)
            fl = tick6(k, Fa, Ia, sd, site_xpos, site_xmat, xipos, cvel, subtree_com, qpos, P, rows,
                       FINITE_CHECK_TICKS, *h_args, m._hand_b)
            if perc.last_vision is not last_vision:  # a camera frame on this tick
                last_vision = perc.last_vision
                self._record_vision(k, last_vision)
            if fl:
                if fl & F_WRENCH:
                    guid.wrench(self._T_peg, self._io[12:18])  # raises with the reason
                    raise SharedControlError("the guidance refused the peg's pose or twist")  # pragma: no cover
                if fl & F_REFILL_B:
                    bwd._refill()
                if fl & F_OUT:  # channel m->s refilled first, then the next tick's outgoing half
                    fwd._refill()
                    if not out6(k + 1, Fa, Ia, P):
                        fl |= F_REFUSED
                refused = bool(fl & F_REFUSED)
                if fl & F_NONFINITE:
                    return self._end(k, "failed", f"a non-finite state at tick {k}")
            if progress is not None and k and not k % second:
                progress(k / n)
            if fl & F_SUCCESS:
                return self._end(k, "success", f"inserted to {self.scenario.insertion_depth_m:g} m at "
                                                f"{k * self.tick_s:.3f} s")
            if op.done:
                return self._stopped(k)
        return self._timeout()

    # ------------------------------------------------------------------------------------------ 1-DoF
    def _pack1(self) -> tuple[Array, NDArray[np.int64]]:
        """The 1-DoF tick's state in two arenas (layout ``T1_*`` of :mod:`._trial_kernels`); the channels',
        ports' and guidance field's attributes are rebound to their views, so their own methods work on
        the same numbers. The joystick's state is copied in (:meth:`_joystick_back` writes it back)."""
        from shared_control import _trial_kernels as TRK
        from shared_control import checks
        from shared_control.guidance import _kernels as GK
        from shared_control.teleop._arena import pack_arrays

        s, w, m, fwd, bwd = self.scenario, self.world, self.master, self.fwd, self.bwd
        p = m.params
        self._fb, self._bb = np.zeros(TRK.FB1_LEN), np.zeros(TRK.BB1_LEN)
        self._T_set, self._tw = self.T_start.copy(), np.zeros(6)
        self._io, self._T_peg, self._env, self._T_ref = np.zeros(18), np.eye(4), np.zeros(6), self.T_start.copy()
        J = self._js = np.zeros(TRK.J_SIZE)
        J[TRK.J_X], J[TRK.J_V], J[TRK.J_FRIC] = m.position_m, m.velocity_m_s, m.friction_N
        J[TRK.J_F], J[TRK.J_HF], J[TRK.J_SAT], J[TRK.J_LIM] = m.force_applied_N, m.hand_force_N, m.saturated, m.at_limit
        self._ob = np.array([m.position_measured, m.velocity_m_s, m.force_applied_N])
        self._k_align, self._k_set, self._last = np.zeros(6), self.arm_stiffness.copy(), np.zeros(2)
        self._q = np.array(w.loop_kernel_args()[7])
        T_hole = self.T_world_hole_true
        z = T_hole[:3, 2].copy()
        c = self._consts = np.zeros(TRK.K1_SIZE)
        c[TRK.K1_SP], c[TRK.K1_SF], c[TRK.K1_X0] = self.sp, self.sf, self.x0
        c[TRK.K1_ZHOLE:TRK.K1_ZHOLE + 3] = z
        c[TRK.K1_DHOLE] = float(z @ T_hole[:3, 3])
        c[TRK.K1_GOAL], c[TRK.K1_TOL] = s.insertion_depth_m, checks.ROTATION_TOL
        board = w.board_sensor()
        c[TRK.K1_BW:TRK.K1_BW + 3], c[TRK.K1_BCOM:TRK.K1_BCOM + 3] = board["weight"], board["com"]
        c[TRK.K1_PSTART:TRK.K1_PSTART + 3] = self._p_start
        c[TRK.K1_TSTART:TRK.K1_TSTART + 16] = self.T_start.ravel()
        c[TRK.K1_KAX] = float(s.arm.stiffness[2])
        c[TRK.K1_FLOOR:TRK.K1_FLOOR + 6] = s.arm.alignment_floor
        c[TRK.K1_KNOM:TRK.K1_KNOM + 6] = self.guidance.config.stiffness
        c[TRK.K1_GLIM] = self.guidance.config.max_force_N
        c[TRK.K1_COUL], c[TRK.K1_FMAX], (c[TRK.K1_LO], c[TRK.K1_HI]) = p.coulomb_N, p.max_force_N, p.range_m
        c[TRK.K1_ENC] = p.encoder_m
        self._iconsts = np.array([self.tdpa, board["force_adr"], board["torque_adr"], board["site"], Channel._BLOCK,
                                  s.guidance.mode != "none"], dtype=np.int64)
        floats = [(self, "_fb"), (fwd, "_vals"), (fwd, "_F"), (fwd, "_u"), (fwd, "_held"), (self, "_bb"),
                  (bwd, "_vals"), (bwd, "_F"), (bwd, "_u"), (bwd, "_held"), (self.port_m, "E"), (self.port_s, "E"),
                  (self, "_T_set"), (self, "_tw"), (self, "_io"), (self, "_T_peg"), (self, "_env"), (self, "_T_ref"),
                  (self, "_js"), (self, "_ob"), (self, "_k_align"), (self, "_k_set"), (self, "_last"), GK.G_SIZE,
                  (self, "_q"), (self, "_consts")]
        ints = [(fwd, "_sent"), (fwd, "_I"), (bwd, "_sent"), (bwd, "_I"), (self, "_iconsts")]
        Fa, Ia = pack_arrays(floats, ints, TRK.T1_HEADER)
        TRK.check_layout(Fa, Ia, one_dof=True)
        self.guidance.adopt_state(Fa[Ia[TRK.T1_G]:Ia[TRK.T1_G] + GK.G_SIZE])
        return Fa, Ia

    def _joystick_back(self) -> None:
        """The joystick's state from the 1-DoF tick's arena back into the :class:`Joystick1Dof`."""
        from shared_control import _trial_kernels as TRK

        m, J = self.master, self._js.tolist()
        m.position_m, m.velocity_m_s, m.friction_N = J[TRK.J_X], J[TRK.J_V], J[TRK.J_FRIC]
        m.force_applied_N, m.hand_force_N = J[TRK.J_F], J[TRK.J_HF]
        m.saturated, m.at_limit = J[TRK.J_SAT] != 0.0, J[TRK.J_LIM] != 0.0

    def _run1(self, progress) -> tuple[str, str]:
        """The 1-DoF loop (joystick): per tick the operator, the world's step, perception, then one
        compiled call (:func:`shared_control._trial_kernels.tick1`) for everything else; Python only
        for what is rare. The joystick's state lives in the arena during the loop."""
        try:
            return self._loop1(progress)
        finally:
            if getattr(self, "_js", None) is not None:
                self._joystick_back()

    def _loop1(self, progress) -> tuple[str, str]:
        """:meth:`_run1`'s loop: the arenas, then per tick the operator (on the hand's first sight its
        axis coefficients into the arena), the world's step, perception, the estimate taken and recorded
        at an estimator output, ``tick1``, and what its flags ask for."""
        from shared_control import _trial_kernels as TRK

        s, w, m, op, perc, guid, obs = (self.scenario, self.world, self.master, self.operator, self.perception,
                                        self.guidance, self.obs)
        n, bias_T, fwd, bwd, video = self.signals.n, self.bias_T, self.fwd, self.bwd, self.video
        Fa, Ia = self._pack1()
        rows = self._rows1 = np.zeros((n, TRK.ROW1_QPOS + w.model.nq))
        sd, site_xpos, site_xmat, xipos, cvel, subtree_com, P, _ = w.loop_kernel_args()
        qpos = w.data.qpos  # a live view
        ob, coef = self._ob, self._js[TRK.J_C:TRK.J_C + 6]
        axis, damping = m._axis, m.params.damping_Ns_per_m
        zeta = np.full(6, s.arm.damping_ratio)
        tick1, out1 = TRK.tick1, TRK.outgoing1
        F_SUCCESS, F_NONFINITE, F_REFUSED, F_WRENCH, F_REFILL_B, F_OUT, F_STIFF = (
            TRK.F_SUCCESS, TRK.F_NONFINITE, TRK.F_REFUSED, TRK.F_WRENCH, TRK.F_REFILL_B, TRK.F_OUT, TRK.F_STIFF)
        video_every = video.period_ticks
        video_any, video_off = video.jitter_ticks > 0, video.delay_ticks % video_every
        second = int(round(1.0 / self.tick_s))
        last_vision = perc.last_vision
        last_hand: object = _NO_HAND  # never an operator's answer: the first hand is always read
        h_key = None  # the hand's (stiffness, damping) of the coefficients in the arena
        raw_est = None
        est_tick = None
        fwd._refill()
        refused = not out1(0, Fa, Ia, P)  # the outgoing half of tick 0
        for k in range(n):
            self._k = k
            obs.tick = k
            obs.x_m, obs.v_m_s, obs.force_felt_N = ob.tolist()
            if not k % video_every:
                self._video_push(k)
            if video_any or not (k - video_off) % video_every or k == 0:
                self._video_pull(k)
            hand = op.act(obs)
            if refused:
                w.set_setpoint(self._T_set, self._tw)  # raises with the reason
            if hand is not last_hand:
                last_hand = hand
                h_f, h_a, h_k, h_b = hand.force, hand.anchor, hand.stiffness, hand.damping
                if h_key is None or h_k != h_key[0] or h_b != h_key[1]:  # Joystick1Dof.step's coefficients
                    coef[:] = axis.coefficients(h_k, damping + h_b)
                    h_key = (h_k, h_b)
            w.step()
            if w.tick >= perc.next_due:  # Perception.tick has something to do (else it returns at once)
                perc.tick(w.tick)
            est = perc.estimate
            if est is not raw_est:  # an estimator output (100 Hz): anchored by the guidance, recorded
                raw_est = est
                if est is not None and bias_T is not None:
                    est = _biased(est, bias_T)
                T_peg = w.T_world_peg_true()
                guid.take(est, T_peg)
                if est is not None and est.tick != est_tick:
                    est_tick = est.tick
                    self._record_estimate(k, est, T_peg)
            fl = tick1(k, Fa, Ia, sd, site_xpos, site_xmat, xipos, cvel, subtree_com, qpos, P, rows,
                       FINITE_CHECK_TICKS, h_f, h_a, h_k, h_b)
            if perc.last_vision is not last_vision:  # a camera frame on this tick
                last_vision = perc.last_vision
                self._record_vision(k, last_vision)
            if fl:
                if fl & F_WRENCH:
                    guid.wrench(self._T_peg, self._io[12:18])  # raises with the reason
                    raise SharedControlError("the guidance refused the peg's pose or twist")  # pragma: no cover
                if fl & F_STIFF:  # the alignment's stiffness changed (the kernel recorded it as set)
                    w.set_stiffness(self._k_align, damping_ratio=zeta)
                if fl & F_REFILL_B:
                    bwd._refill()
                if fl & F_OUT:  # channel m->s refilled first, then the next tick's outgoing half
                    fwd._refill()
                    if not out1(k + 1, Fa, Ia, P):
                        fl |= F_REFUSED
                refused = bool(fl & F_REFUSED)
                if fl & F_NONFINITE:
                    return self._end(k, "failed", f"a non-finite state at tick {k}")
            if progress is not None and k and not k % second:
                progress(k / n)
            if fl & F_SUCCESS:
                return self._end(k, "success", f"inserted to {s.insertion_depth_m:g} m at {k * self.tick_s:.3f} s")
            if op.done:
                return self._stopped(k)
        return self._timeout()
