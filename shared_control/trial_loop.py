"""The 1 kHz loop of one trial (see :mod:`shared_control.trial` for the data flow) and its signal buffers."""

from __future__ import annotations

import math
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
        """Signals that follow from others, filled after the loop: contact, gain diagonal, 6-DoF stiffness."""
        n, A = self.signals.used if k1 is None else k1, self.signals.arrays
        fe = A["f_env"][k0:n]
        A["contact"][k0:n] = np.einsum("ij,ij->i", fe, fe) > CONTACT_MIN_N * CONTACT_MIN_N
        A["gain_diag"][k0:n] = A["gain_scale"][k0:n] * np.asarray(self.scenario.guidance.stiffness, dtype=float)
        if not self.one_dof:  # only the 1-DoF alignment changes the slave's stiffness after the start
            A["stiffness"][k0:n] = self.world.controller.k_cur
            rows = getattr(self, "_mS_rows", None)
            if rows is not None:  # the 6-DoF master's state after each tick (layout M_* of teleop._kernels)
                for key, a in (("p_master", 0), ("v_master", 3), ("w_master", 15), ("f_felt", 18), ("t_guid", 21),
                               ("f_hand", 24)):
                    A[key][k0:n] = rows[k0:n, a:a + 3]
                if n > k0:
                    A["r_master"][k0:n] = se3.so3_log(rows[k0:n, 6:15].reshape(n - k0, 3, 3))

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
        s, w, m, op, perc, guid, obs = (self.scenario, self.world, self.master, self.operator, self.perception,
                                        self.guidance, self.obs)
        A = self.signals.arrays
        (depth_a, ppeg_a, fenv_a, cont_a, fft_a, felt_a, ffb_a, fg_a, tg_a, fgs_a, axis_a, fhand_a, vm_a, wm_a,
         pm_a, gd_a, gs_a, cov_a, ev_a, err_a, nees_a, stiff_a) = (A[k] for k in _LOOP_SIGNALS)
        qpos_a, rpeg_a, hest_a, vis_a, en_a = (A[k] for k in ("qpos", "R_peg", "T_world_hole_est", "vision", "energy"))
        sp, sf, one, tdpa = self.sp, self.sf, self.one_dof, self.tdpa
        fwd, bwd, video = self.fwd, self.bwd, self.video
        port_m, port_s = self.port_m, self.port_s
        T_set, T_ref = self.T_start.copy(), self.T_start.copy()
        T_hole = self.T_world_hole_true
        z_hole = T_hole[:3, 2].copy()
        d_hole = float(z_hole @ T_hole[:3, 3])
        p_start = self._p_start
        depth_goal = s.insertion_depth_m
        n = self.signals.n
        bias_T = self.bias_T
        fb = np.zeros(19 if not one else 3)
        bb = np.zeros(13)
        vb = np.zeros(17)
        tw = np.zeros(6)
        io = np.zeros(18)
        tw_peg = io[12:18]  # a view: refreshed by World.read_loop_signals every tick
        x_last = np.zeros(3)
        f_last = np.zeros(3)
        est_tick = None
        raw_est = est_b = None
        guided = s.guidance.mode != "none"
        k_nom = np.asarray(s.guidance.stiffness, dtype=float)
        k_axial = float(s.arm.stiffness[2])
        floor = np.asarray(s.arm.alignment_floor, dtype=float)
        zeta = np.full(6, s.arm.damping_ratio)
        k_set = self.arm_stiffness.copy()
        seen = False
        video_every = video.period_ticks
        # without jitter a frame can only arrive delay ticks after a send tick: pull on those ticks only
        video_any, video_off = video.jitter_ticks > 0, video.delay_ticks % video_every
        second = int(round(1.0 / self.tick_s))
        status, reason = "timeout", f"the insertion depth {depth_goal:g} m was not reached within {s.time_limit_s:g} s"
        self._k = 0
        upd = self._est_rows = np.zeros(n, dtype=bool)  # rows written at estimator outputs (held after the loop)
        # the estimate and the truth at each output; the errors are computed in one batch after the loop
        T_est_rows = self._T_est_rows = np.zeros((n, 4, 4))
        T_true_rows = self._T_true_rows = np.zeros((n, 4, 4))
        # direct paths to the world's compiled reads and setpoint load (World.loop_kernel_args)
        from shared_control import checks
        from shared_control.sim import _kernels as SK
        from shared_control.teleop import _kernels as TK

        wargs = w.loop_kernel_args()
        load_setpoint, rot_tol, P_ctrl = SK.load_setpoint, checks.ROTATION_TOL, wargs[6]
        from shared_control import _trial_kernels as TRK

        reads = TRK.remote_reads
        env_args = (w._board_f, w._board_t, w._board_xmat, w._board_xpos, w._board_weight, w._board_com, w._tip_xpos)
        env = np.zeros(6)
        tip_xmat = w.data.site_xmat[w._sid["peg_tip"]]  # a live view (the position is env_args[-1])
        qpos = w.data.qpos  # a live view: the joint positions, copied into their row by the compiled read
        eye4 = np.eye(4)
        last_vision = perc.last_vision
        E_m, E_s = port_m.E, port_s.E  # the TDPA books (layout E_* of teleop._kernels), recorded when TDPA runs
        e_books = (TK.E_IN, TK.E_OUT, TK.E_DISS, TK.E_ACTIVE)
        if not one:
            mS = m._S  # the master's state vector (layout M_* of teleop._kernels), updated in place by its tick
            mapA = self.mapping.A
            n_ms = TK.M_PM + 12
            mS_rows = self._mS_rows = np.zeros((n, TK.M_HF + 3))  # the master's state after each tick
            # the observation's arrays are reused every tick (the operator protocol: copy what you keep)
            ob = np.zeros(n_ms)
            pm, Rm = ob[TK.M_PM:TK.M_PM + 3], ob[TK.M_RM:TK.M_RM + 9].reshape(3, 3)
            v_m, w_m = ob[TK.M_V:TK.M_V + 3], ob[TK.M_W:TK.M_W + 3]
            obs.p_m, obs.R_master, obs.v_m_s3, obs.omega_rad_s = pm, Rm, v_m, w_m
            obs.force_felt3_N, obs.torque_felt_Nm = ob[TK.M_F:TK.M_F + 3], ob[TK.M_T:TK.M_T + 3]
            out6, in6, e_in = TRK.outgoing6, TRK.incoming6, TK.E_IN
            Em, Es = port_m.E, port_s.E
            fch = (fwd._vals, fwd._sent, fwd._I, fwd._F, fwd._u, fwd._held)  # the channels' arrays (updated in place)
            bch = (bwd._vals, bwd._sent, bwd._I, bwd._F, bwd._u, bwd._held)
            from shared_control.teleop.masters import Hand6

            no_hand, nd = (False, np.zeros(3), np.zeros(3), np.zeros(3), np.eye(3), 0.0), np.ndarray
            m._hand_key = None  # the loop packs the hand itself: a later Impedance6Dof.step repacks
        gdiag = guid._S.reshape(-1)[::7]  # a live view of the scale's diagonal (GuidanceField.scale without the copy)
        if not np.shares_memory(gdiag, guid._S):  # pragma: no cover - the field keeps its scale in one array
            gdiag = None
        for k in range(n):
            self._k = k
            # ---------------------------------------------------------------- operator
            obs.tick = k
            if one:
                obs.x_m, obs.v_m_s, obs.force_felt_N = m.position_measured, m.velocity_m_s, m.force_applied_N
            else:
                ob[:] = mS[:n_ms]  # this tick's master state into the observation's arrays (views of ob)
            if not k % video_every:
                Tph = se3.inv(w.T_world_peg_true()) @ T_hole
                vb[:16] = Tph.ravel()
                vb[16] = 1.0 if w.insertion_depth_m() >= depth_goal else 0.0
                video.push(k, vb)
            if video_any or not (k - video_off) % video_every or k == 0:
                rv = video.pull(k)
                if not seen and video.held_send_tick >= 0:
                    seen = True
                obs.T_peg_hole_seen = rv[:16].reshape(4, 4)
                obs.inserted_seen = bool(rv[16] > 0.5)
                obs.seen = seen
            hand = op.act(obs)
            # ---------------------------------------------------------------- master -> slave
            if one:
                fb[0], fb[1], fb[2] = m.position_measured, m.velocity_m_s, port_m.energy_in_J
                rx = fwd.transfer(k, fb)
                z = T_ref[:3, 2]
                # the joystick's start x0 is the start's depth along the reference axis
                ds = float(z @ (p_start - T_ref[:3, 3])) + sp * (rx[0] - self.x0)
                T_set[:3, :3] = T_ref[:3, :3]
                T_set[:3, 3] = T_ref[:3, 3] + ds * z
                tw[:3] = (sp * rx[1]) * z
                tw[3:] = 0.0
            else:
                fwd._refill()
                # Mapping6.setpoint into the packet, Channel.transfer, World.set_setpoint: one compiled call
                if not out6(k, mapA, pm, Rm, v_m, w_m, sp, Em[e_in], fb, *fch, T_set, tw, rot_tol, P_ctrl):
                    w.set_setpoint(T_set, tw)  # raises with the reason
            if one and not load_setpoint(T_set, tw, rot_tol, P_ctrl):
                w.set_setpoint(T_set, tw)  # raises with the reason
            w.step()
            # ---------------------------------------------------------------- remote side
            perc.tick(w.tick)
            est = perc.estimate
            if est is not None and bias_T is not None:
                if est is not raw_est:
                    raw_est, est_b = est, _biased(est, bias_T)
                est = est_b
            # World.T_world_peg_true, .read_loop_signals (flange contact wrench, commanded wrench, peg twist)
            # and .environment_wrench in one compiled call, with the rows of p_peg, f_env and f_ft
            T_peg = eye4.copy()
            reads(*wargs, io, *env_args, tip_xmat, T_peg, env, ppeg_a[k], fenv_a[k], fft_a[k], qpos, qpos_a[k], rpeg_a[k])
            if perc.last_vision is not last_vision:  # a camera frame on this tick
                last_vision = lv = perc.last_vision
                vis_a[k, 0], vis_a[k, 1], vis_a[k, 2], vis_a[k, 3] = 1.0, lv.found, lv.dropped, lv.score
            guid.update(est, T_peg)
            wg = guid.wrench(T_peg, tw_peg)
            if one:
                g_ax = guid.axial_force(T_peg, tw_peg)
                if guided:
                    T_ref_new, k_align = guid.alignment(k_axial, floor, T_world_default=self.T_start)
                    T_ref[:] = T_ref_new
                    if not k % 10 and np.any(k_align != k_set):
                        w.set_stiffness(k_align, damping_ratio=zeta)
                        k_set[:] = k_align
            if tdpa:
                port_s.observe_input(-float(io[6:9] @ io[12:15]))
            if one:
                bb[:3] = io[0:3]
                bb[3:9] = wg
                bb[9] = port_s.energy_in_J
                bb[10:13] = T_ref[:3, 2]
                bb[3] = g_ax
                ry = bwd.transfer(k, bb)
            # ---------------------------------------------------------------- master side
            if one:
                za = ry[10:13]
                f_fb = sf * float(za @ ry[:3])
                f_g = sf * ry[3]
                f = f_fb + f_g
                if tdpa:
                    x = m.position_m
                    if k:
                        port_m.correct_work(f_last[0] * (x - x_last[0]))
                    x_last[0] = x
                    f *= port_m.scale(f * m.velocity_m_s, ry[9])
                m.step(f, hand)
                f_last[0] = f
                fa = m.force_applied_N
                r = fa / (f_fb + f_g) if (f_fb + f_g) != 0.0 else 0.0
                felt_a[k] = fa * za
                ffb_a[k] = (r * f_fb) * za
                fg_a[k] = (r * f_g) * za
                axis_a[k] = za
                fhand_a[k, 0], vm_a[k, 0], pm_a[k, 0] = m.hand_force_N, m.velocity_m_s, m.position_m
            else:
                # the hand as Impedance6Dof.step packs it: its vector in the compiled call below, the
                # step coefficients (in Python) only when its gains change
                if (type(hand) is Hand6 and type(hand.force) is nd and type(hand.torque) is nd
                        and type(hand.anchor_p) is nd and type(hand.anchor_R) is nd and hand.anchor_R.ndim == 2):
                    if (hand.stiffness, hand.damping, hand.rot_damping) != m._coef_key:
                        m._pack_hand(hand)
                    m._hand_b = hand.damping
                    h_args = (True, hand.force, hand.torque, hand.anchor_p, hand.anchor_R, hand.rot_stiffness)
                else:
                    if hand is not m._hand_key or m._hand_key is None:
                        m._pack_hand(hand)
                    h_args = no_hand
                # the packet back over the channel, feedback + guidance, TDPA, the master's tick
                # (Impedance6Dof.step) and this row's records; the master's state row (felt force, torque,
                # hand force, velocities, position) is scattered into the signals after the loop
                bwd._refill()
                if not in6(k, io, wg, Es, bb, *bch, sf, mS, m._C, m._H, m._hand_b, tdpa, Em, f_last, x_last, ffb_a[k],
                           fg_a[k], mS_rows[k], *h_args):  # a hand array of the wrong size: numpy's message
                    m._pack_hand(hand)
                    in6(k, io, wg, Es, bb, *bch, sf, mS, m._C, m._H, m._hand_b, tdpa, Em, f_last, x_last, ffb_a[k],
                        fg_a[k], mS_rows[k], *no_hand)
            # ---------------------------------------------------------------- truth and bookkeeping
            d = float(z_hole @ T_peg[:3, 3]) - d_hole  # the insertion depth (World.insertion_depth_m)
            depth_a[k] = d
            fgs_a[k] = wg
            if est is not None and est.tick != est_tick:
                est_tick = est.tick
                cov_a[k] = est.cov_hole
                np.matmul(T_peg, est.T_peg_hole_est, out=hest_a[k])
                upd[k] = True
                if est.valid:
                    ev_a[k] = 1.0
                    T_est_rows[k] = est.T_peg_hole_est
                    _inv_into(T_peg, T_true_rows[k])
            gs_a[k] = guid.scale if gdiag is None else gdiag
            if tdpa:
                er = en_a[k]
                er[0], er[1], er[2], er[3], er[4] = (E_m[e_books[0]], E_m[e_books[1]], E_m[e_books[2]], E_s[e_books[0]],
                                                     E_m[e_books[3]])
            if one:
                stiff_a[k] = w.controller.k_cur
            if not k % FINITE_CHECK_TICKS:
                if not (math.isfinite(d) and np.isfinite(m.position_m).all() if not one else math.isfinite(d + m.position_m)):
                    self.signals.used = k + 1
                    return "failed", f"a non-finite state at tick {k}"
            if progress is not None and k and not k % second:
                progress(k / n)
            if d >= depth_goal:
                self.success_tick = k
                self.signals.used = k + 1
                return "success", f"inserted to {depth_goal:g} m at {k * self.tick_s:.3f} s"
            if op.done:
                self.signals.used = k + 1
                st = str(getattr(op, "status", "done"))
                return "gave_up", f"the operator stopped ({st}) at {k * self.tick_s:.3f} s before the insertion depth"
        self.signals.used = n
        return status, reason
