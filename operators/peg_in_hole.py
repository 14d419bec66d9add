"""Scripted peg-in-hole operator: perceive, reach (minimum jerk), align, insert, react, back off, wiggle.

One strategy for both masters. With a 6-DoF master the intent is a full pose; with the 1-DoF
joystick only the axial coordinate (push in, back off, wiggle along the axis); the slave or the
guidance holds the other five DoF. Phases (``operator.phase``)::

    wait    until the first glance at the hole (perception.period_s, after the reaction time)
    reach   minimum-jerk move of the intent to the perceived entry, approach_offset_m above it,
            aligned with the perceived axis (6-DoF: position and orientation together)
    settle  hold for one reaction time, then glance again
    align   (6-DoF) a corrective minimum-jerk sub-movement while the perceived lateral or angular
            error exceeds align_tol_m / align_tol_rad (at most max_corrections); 1-DoF: axial only
    insert  the intent advances along the perceived hole axis at insert_speed_m_s (slave units),
            leading the handle by at most push_force_N / stiffness (when blocked the operator
            pushes with push_force_N); stuck when the perceived depth gains less than
            stuck_progress_m in stuck_time_s
    wiggle  stuck: for wiggle_time_s a lateral circle of wiggle_amplitude_m about where the handle
            is felt, with the axial push kept, a turn of the orientation onto the hole axis as last
            perceived (in the first half; a tilted peg wedges) and a rocking of wiggle_angle_rad at
            wiggle_freq_hz (6-DoF); or (1-DoF) the push let go and an in-out oscillation along the axis, back by up
            to twice wiggle_amplitude_m from where the handle is felt
    backoff the felt force against the insertion (delayed by reaction_time_s) exceeded
            force_limit_N: minimum-jerk retreat of backoff_m, then settle and try again
            (at most max_retries, then gave_up)
    done    inserted (seen on the video, after the reaction time), gave up or out of time: the
            intent is frozen where the handle is and the push stops

Everything the operator reacts to passes through a delay line of reaction_time_s (felt force,
video, and the handle's pose paired with the video frame so a correction is planned from where
the handle was when the frame was seen); the arm's passive impedance
(shared_control.operator.arm) answers at once. The hand feeds forward the intent's velocity times
the arm's damping and its acceleration times the arm's mass (an internal model of one's own arm,
Kawato 1999, Curr. Opin. Neurobiol. 9), so in free space the handle follows the intent. A relaxed
operator's lateral intent follows the handle at yield_rate_per_s (it lets guidance move it); with
0 the intent stays, and the arm's stiffness resists.

Parameter bounds are the ranges that make sense for a human operator; the shipped profiles pick
sub-ranges, which are estimates (see each profile's comments).
"""

from __future__ import annotations

import math

import numpy as np

from shared_control.errors import InputError
from shared_control.operator.delay import DelayLine
from shared_control.operator.motion import duration_s, min_jerk, ticks_for
from shared_control.sim._kernels import rotation_log
from shared_control.teleop._kernels import rotvec_exp_into
from shared_control.operator.perception import OperatorPerception, angle_of
from shared_control.operator.profile import Bound, OperatorDraw
from shared_control.operator.protocol import OperatorContext, OperatorObservation
from shared_control.teleop.masters import Hand, Hand6

PARAMETERS = {
    "reaction_time_s": Bound(0.15, 0.25, "s", "delay of every voluntary reaction"),
    "reach_speed_m_s": Bound(0.005, 0.3, "m/s", "mean speed of a reach, master"),
    "min_move_s": Bound(0.15, 3.0, "s", "shortest sub-movement"),
    "approach_offset_m": Bound(0.0, 0.02, "m", "reach target above the entry, slave"),
    "align_tol_m": Bound(1e-4, 0.005, "m", "lateral error accepted before inserting"),
    "align_tol_rad": Bound(0.002, 0.2, "rad", "angular error accepted before inserting"),
    "max_corrections": Bound(0, 20, "count", "corrective sub-movements before inserting anyway"),
    "insert_speed_m_s": Bound(0.001, 0.05, "m/s", "intent speed along the axis, slave"),
    "push_force_N": Bound(0.1, 20.0, "N", "push when blocked while inserting (caps the intent's lead), master"),
    "force_limit_N": Bound(0.5, 40.0, "N", "felt force against the insertion that makes it back off"),
    "backoff_m": Bound(2e-4, 0.01, "m", "retreat on backing off, slave"),
    "max_retries": Bound(0, 30, "count", "back-offs before giving up"),
    "stuck_time_s": Bound(0.2, 5.0, "s", "time without progress that means stuck"),
    "stuck_progress_m": Bound(1e-4, 0.005, "m", "depth gain that counts as progress, slave"),
    "wiggle_amplitude_m": Bound(0.0, 0.003, "m", "wiggle amplitude, slave"),
    "wiggle_angle_rad": Bound(0.0, 0.05, "rad", "rocking amplitude (6-DoF)"),
    "wiggle_freq_hz": Bound(0.5, 5.0, "Hz", "wiggle frequency"),
    "wiggle_time_s": Bound(0.2, 5.0, "s", "how long one wiggle lasts"),
    "yield_rate_per_s": Bound(0.0, 10.0, "1/s", "lateral intent follows the handle at this rate"),
}

_EZ = np.array([0.0, 0.0, 1.0])


def make_operator(draw: OperatorDraw, rng: np.random.Generator) -> "PegInHole":
    """The protocol's factory: one operator from drawn values and its own Generator."""
    return PegInHole(draw, rng)


class PegInHole:
    """See the module docstring. ``phase``, ``status``, ``retries``, ``wiggles``, ``corrections``."""

    def __init__(self, draw: OperatorDraw, rng: np.random.Generator) -> None:
        self.draw = draw
        self.arm = draw.arm
        self.parameters = draw.as_dict()
        self._rng = rng
        s = draw.strategy
        self.p = {k: float(s[k]) for k in PARAMETERS}
        for k in ("max_corrections", "max_retries"):
            self.p[k] = float(round(self.p[k]))
        self.ctx: OperatorContext | None = None
        self.done = False
        self.status = "running"
        self.phase = "wait"

    # ---------------------------------------------------------------- set-up
    def reset(self, context: OperatorContext) -> None:
        if not isinstance(context, OperatorContext):
            raise InputError(f"context: expected an OperatorContext, got {type(context).__name__}")
        self.ctx = c = context
        P = self.p
        dt = c.tick_s
        self.one = c.one_dof
        self.n_react = int(round(P["reaction_time_s"] / dt))
        self.perc = OperatorPerception(self.draw.perception, self._rng, dt)  # type: ignore[arg-type]
        self.force_delay = DelayLine(self.n_react, 6)
        self.video_delay = DelayLine(self.n_react, 30)  # T (16), seen, inserted, handle x or p (3) and R (9)
        self._fbuf = np.zeros(6)
        self._vbuf = np.zeros(30)
        self._vbT = self._vbuf[:16].reshape(4, 4)  # views into the buffer: no allocation per tick
        self._vbR = self._vbuf[21:30].reshape(3, 3)
        self._vd = self._vbuf
        self.stuck_ticks = ticks_for(P["stuck_time_s"], dt)
        self.wiggle_ticks = ticks_for(P["wiggle_time_s"], dt)
        self.limit_ticks = c.ticks
        self.done, self.status, self.phase = False, "running", "wait"
        self.retries = self.wiggles = self.corrections = 0
        self._started = False
        self._phase_k = 0
        # intent and its rate (6-DoF arrays; 1-DoF uses x/v floats)
        self.x_int = self.v_int = self.a_int = 0.0
        self.p_int = np.zeros(3)
        self.v_int3 = np.zeros(3)
        self.a_int3 = np.zeros(3)
        self.R_int = np.eye(3)
        self.w_int = np.zeros(3)
        # current sub-movement
        self._seg_k0, self._seg_n = 0, 0
        self._seg_x0 = self._seg_dx = 0.0
        self._seg_p0, self._seg_dp = np.zeros(3), np.zeros(3)
        self._seg_R0, self._seg_phi = np.eye(3), np.zeros(3)
        self._seg_w = np.zeros(3)  # R0 phi: the segment's rotation axis in the base frame
        self._E = np.eye(3)  # scratch rotation
        self._seg_rot = False
        # insertion
        self.axis_m = _EZ.copy()  # insertion direction in the master frame (6-DoF)
        self._lat1, self._lat2 = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
        self._ax, self._l1, self._l2 = (0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)  # the same as floats
        self._base_p = np.zeros(3)
        self._base_R = np.eye(3)
        self._base_x = 0.0
        self._best_depth = -math.inf
        self._progress_k = 0
        self._ins_k0 = 0
        self._from = "wait"
        # the hand handed to the master (arrays reused; the master reads them within the tick)
        self._hf, self._ht, self._anchor = np.zeros(3), np.zeros(3), np.zeros(3)
        self._tmp = np.zeros(3)
        self._turn = np.zeros(3)  # the wiggle's orientation correction, base frame [rad]

    # ---------------------------------------------------------------- one tick
    def act(self, obs: OperatorObservation) -> Hand | Hand6:
        if self.ctx is None:
            raise InputError("act: call reset(context) first")
        k = obs.tick
        if not self._started:
            self._started = True
            self.x_int = obs.x_m
            self.p_int[:] = obs.p_m
            self.R_int[:] = obs.R_master
        # reaction delay on what is felt and seen
        fb = self._fbuf
        if self.one:
            fb[0] = obs.force_felt_N
        else:
            fb[:3] = obs.force_felt3_N
            fb[3:] = obs.torque_felt_Nm
        f_d = self.force_delay.push(fb)
        vb = self._vbuf
        np.copyto(self._vbT, obs.T_peg_hole_seen)
        vb[16] = 1.0 if obs.seen else 0.0
        vb[17] = 1.0 if obs.inserted_seen else 0.0
        if self.one:
            vb[18] = obs.x_m
        else:
            vb[18:21] = obs.p_m
            np.copyto(self._vbR, obs.R_master)
        v_d = self._vd = self.video_delay.push(vb)
        new = False
        if v_d[16] > 0.5 and (not self.perc.have or k - self.perc.glance_tick >= self.perc.period_ticks):
            new = self.perc.update(k, v_d[:16].reshape(4, 4), True)
        if not self.done:
            if v_d[17] > 0.5:
                self._finish("inserted", obs)
            elif k >= self.limit_ticks:
                self._finish("time_out", obs)
            else:
                self._decide(k, obs, f_d, new)
        return self._hand(k, obs)

    # ---------------------------------------------------------------- decisions
    def _decide(self, k: int, obs: OperatorObservation, f_d: np.ndarray, new: bool) -> None:
        P, ph = self.p, self.phase
        if ph == "wait":
            if self.perc.have:
                self._plan_to_entry(obs, "reach")
            return
        if ph in ("reach", "align", "backoff"):
            if k - self._seg_k0 >= self._seg_n:
                self._from = ph
                self._enter("settle", k)
            return
        if ph == "settle":
            if k - self._phase_k >= self.n_react and new:
                if (self._from == "backoff" and self._depth() > 0.0) or self._aligned():
                    self._start_insert(k, obs)
                else:
                    self._plan_to_entry(obs, "align")
            return
        # insert / wiggle: react to the felt force against the insertion
        resist = -f_d[0] if self.one else -float(f_d[0] * self.axis_m[0] + f_d[1] * self.axis_m[1] + f_d[2] * self.axis_m[2])
        if resist > P["force_limit_N"]:
            self.retries += 1
            if self.retries > P["max_retries"]:
                self._finish("gave_up", obs)
                return
            self._plan_backoff(obs)
            return
        if new:
            depth = self._depth()
            if depth > self._best_depth + P["stuck_progress_m"]:
                self._best_depth, self._progress_k = depth, k
        if ph == "insert" and k - self._progress_k > self.stuck_ticks and self.wiggle_ticks > 0:
            self.wiggles += 1
            if self.one:  # the push is let go: the in-out oscillation starts where the handle was felt
                self._base_x = float(self._vd[18])
            else:  # the axial push is kept; the lateral circle is about where the handle was felt
                d = self._vd[18:21] - self.p_int
                self._base_p[:] = self.p_int + d - float(d @ self.axis_m) * self.axis_m
                # and the orientation is turned onto the hole axis as last perceived (a tilted peg wedges)
                R_then = self._vd[21:30].reshape(3, 3)
                M = R_then @ self.ctx.R_handle_peg
                R_al = (M @ self.perc.T_peg_hole[:3, :3] @ M.T) @ R_then
                rotation_log(R_al @ self.R_int.T, self._turn)
            self._base_R[:] = self.R_int
            self._enter("wiggle", k)
        elif ph == "wiggle" and k - self._phase_k >= self.wiggle_ticks:
            self._progress_k = k
            self._enter("insert", k)

    def _enter(self, phase: str, k: int) -> None:
        self.phase, self._phase_k = phase, k

    def _finish(self, status: str, obs: OperatorObservation) -> None:
        self.done, self.status, self.phase = True, status, "done"
        self.x_int, self.v_int, self.a_int = obs.x_m, 0.0, 0.0
        self.p_int[:] = obs.p_m
        self.R_int[:] = obs.R_master
        self.v_int3[:] = 0.0
        self.a_int3[:] = 0.0
        self.w_int[:] = 0.0

    # ---------------------------------------------------------------- perception helpers
    def _hole_peg(self) -> tuple[np.ndarray, np.ndarray]:
        """The perceived peg in the hole frame ``(p_hole_peg, R_hole_peg)``."""
        T = self.perc.T_peg_hole
        R = T[:3, :3].T
        return -(R @ T[:3, 3]), R

    def _depth(self) -> float:
        return float(self._hole_peg()[0][2])

    def _aligned(self) -> bool:
        P = self.p
        p_hp, R_hp = self._hole_peg()
        axial_ok = abs(p_hp[2] + P["approach_offset_m"]) <= max(2.0 * P["align_tol_m"], 0.001)
        if self.one:
            return axial_ok or self.corrections >= P["max_corrections"]
        lat = math.hypot(p_hp[0], p_hp[1])
        ok = lat <= P["align_tol_m"] and angle_of(R_hp) <= P["align_tol_rad"] and axial_ok
        return ok or self.corrections >= P["max_corrections"]

    # ---------------------------------------------------------------- planning
    def _plan_to_entry(self, obs: OperatorObservation, phase: str) -> None:
        """A minimum-jerk sub-movement from the intent by the perceived error to the entry pose."""
        c, P, k = self.ctx, self.p, obs.tick
        if phase == "align":
            self.corrections += 1
        T = self.perc.T_peg_hole
        R_ph, p_ph = T[:3, :3], T[:3, 3]
        target_peg = p_ph - P["approach_offset_m"] * R_ph[:, 2]  # entry less the offset, peg frame
        if self.one:
            p_hp, _ = self._hole_peg()
            dx = (-P["approach_offset_m"] - float(p_hp[2])) / c.position_scale
            self._segment_1(k, float(self._vd[18]) + dx - self.x_int)
        else:
            # from where the handle was when the frame now perceived was shown
            p_then, R_then = self._vd[18:21], self._vd[21:30].reshape(3, 3)
            M = R_then @ c.R_handle_peg  # peg axes in the master frame
            dp = (M @ target_peg) / c.position_scale
            dR = M @ R_ph @ M.T  # the peg's rotation onto the hole axis, master frame
            self._segment_6(k, p_then + dp, dR @ R_then)
        self._enter(phase, k)

    def _segment_1(self, k: int, dx: float) -> None:
        c, P = self.ctx, self.p
        x0 = self.x_int
        lo, hi = c.workspace_m
        m = c.workspace_margin_m
        xf = min(hi - m, max(lo + m, x0 + dx))
        self._seg_k0, self._seg_x0, self._seg_dx = k, x0, xf - x0
        self._seg_n = ticks_for(duration_s(xf - x0, P["reach_speed_m_s"], P["min_move_s"]), c.tick_s)

    def _segment_6(self, k: int, p_f: np.ndarray, R_f: np.ndarray) -> None:
        c, P = self.ctx, self.p
        p_f = self._clip_workspace(p_f.copy())
        self._seg_p0[:] = self.p_int
        self._seg_dp[:] = p_f - self.p_int
        self._seg_R0[:] = self.R_int
        rotation_log(self.R_int.T @ R_f, self._seg_phi)
        self._seg_w[:] = self._seg_R0 @ self._seg_phi
        self._seg_rot = bool(np.any(self._seg_phi != 0.0))
        dist = float(np.linalg.norm(self._seg_dp))
        # rotations: about 1 rad/s at the reach speed of 0.1 m/s (an estimate: wrist and arm together)
        ang = float(np.linalg.norm(self._seg_phi)) * 0.1
        T = max(duration_s(dist, P["reach_speed_m_s"], P["min_move_s"]), duration_s(ang, P["reach_speed_m_s"], P["min_move_s"]))
        self._seg_k0, self._seg_n = k, ticks_for(T, c.tick_s)

    def _plan_backoff(self, obs: OperatorObservation) -> None:
        c, P, k = self.ctx, self.p, obs.tick
        back = P["backoff_m"] / c.position_scale
        if self.one:
            self.x_int = obs.x_m  # retreat from where the handle is, not from the intent ahead of it
            self._segment_1(k, -back)
        else:
            self.p_int[:] = obs.p_m
            self._segment_6(k, self.p_int - back * self.axis_m, self.R_int.copy())
        self._enter("backoff", k)

    def _start_insert(self, k: int, obs: OperatorObservation) -> None:
        c = self.ctx
        if not self.one:
            M = self._vd[21:30].reshape(3, 3) @ c.R_handle_peg
            a = M @ self.perc.T_peg_hole[:3, 2]  # the perceived hole axis in the master frame
            self.axis_m[:] = a / np.linalg.norm(a)
            h = np.array([1.0, 0.0, 0.0]) if abs(self.axis_m[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
            l1 = np.cross(self.axis_m, h)
            self._lat1[:] = l1 / np.linalg.norm(l1)
            self._lat2[:] = np.cross(self.axis_m, self._lat1)
            self._ax, self._l1, self._l2 = tuple(self.axis_m.tolist()), tuple(self._lat1.tolist()), tuple(self._lat2.tolist())
        self._best_depth, self._progress_k, self._ins_k0 = self._depth(), k, k
        self._enter("insert", k)

    # ---------------------------------------------------------------- the intent and the hand
    def _clip_workspace(self, p: np.ndarray) -> np.ndarray:
        c = self.ctx
        m, w = c.workspace_margin_m, c.workspace_m
        if c.workspace_shape == "box":
            np.clip(p, -(np.asarray(w) - m), np.asarray(w) - m, out=p)
        elif c.workspace_shape == "sphere":
            r = float(np.linalg.norm(p))
            if r > w[0] - m:
                p *= (w[0] - m) / r
        else:
            x, y, z = p.tolist()
            rxy = math.hypot(x, y)
            if rxy > w[0] - m:
                f = (w[0] - m) / rxy
                p[0], p[1] = f * x, f * y
            if abs(z) > w[1] - m:
                p[2] = math.copysign(w[1] - m, z)
        return p

    def _advance(self, k: int, obs: OperatorObservation) -> None:
        """Move the intent one tick for the current phase; set its rate."""
        c, P, ph, dt = self.ctx, self.p, self.phase, self.ctx.tick_s
        if ph in ("reach", "align", "backoff"):
            tau = (k + 1 - self._seg_k0) / self._seg_n
            s, ds, dds = min_jerk(tau)
            Td = self._seg_n * dt
            rate, acc = ds / Td, dds / (Td * Td)
            if self.one:
                self.x_int = self._seg_x0 + s * self._seg_dx
                self.v_int = rate * self._seg_dx
                self.a_int = acc * self._seg_dx
            else:
                np.multiply(self._seg_dp, s, out=self.p_int)
                self.p_int += self._seg_p0
                np.multiply(self._seg_dp, rate, out=self.v_int3)
                np.multiply(self._seg_dp, acc, out=self.a_int3)
                if self._seg_rot:
                    ph = self._seg_phi
                    rotvec_exp_into(s * float(ph[0]), s * float(ph[1]), s * float(ph[2]), self._E)
                    np.matmul(self._seg_R0, self._E, out=self.R_int)
                    np.multiply(self._seg_w, rate, out=self.w_int)
            return
        if ph in ("insert", "wiggle"):
            ramp = min(1.0, (k - self._ins_k0) * dt / 0.2)  # 0.2 s to reach the insertion speed
            speed = ramp * P["insert_speed_m_s"] / c.position_scale
            if ph == "wiggle":
                t = (k - self._phase_k) * dt
                om = 2.0 * math.pi * P["wiggle_freq_hz"]
                A = P["wiggle_amplitude_m"] / c.position_scale
                if self.one:  # in and out along the axis: back by up to 2A, then push again
                    self.x_int = self._base_x - A * (1.0 - math.cos(om * t))
                    self.v_int = -A * om * math.sin(om * t)
                    self.a_int = -A * om * om * math.cos(om * t)
                else:  # a small lateral circle and a rocking about the first lateral axis (scalar: per tick)
                    cs, sn = math.cos(om * t), math.sin(om * t)
                    (l0, l1, l2), (m0, m1, m2) = self._l1, self._l2
                    bx, by, bz = self._base_p.tolist()
                    u, w = A * (cs - 1.0), A * sn
                    p, v, acc = self.p_int, self.v_int3, self.a_int3
                    p[0], p[1], p[2] = bx + u * l0 + w * m0, by + u * l1 + w * m1, bz + u * l2 + w * m2
                    u, w = -A * om * sn, A * om * cs
                    v[0], v[1], v[2] = u * l0 + w * m0, u * l1 + w * m1, u * l2 + w * m2
                    u, w = -A * om * om * cs, -A * om * om * sn
                    acc[0], acc[1], acc[2] = u * l0 + w * m0, u * l1 + w * m1, u * l2 + w * m2
                    # the orientation correction over the first half of the wiggle, plus the rocking
                    half = 0.5 * self.wiggle_ticks * dt
                    sc, dsc, _ = min_jerk(t / half)
                    th = P["wiggle_angle_rad"] * sn
                    t0, t1, t2 = self._turn.tolist()
                    rotvec_exp_into(th * l0 + sc * t0, th * l1 + sc * t1, th * l2 + sc * t2, self._E)
                    np.matmul(self._E, self._base_R, out=self.R_int)
                    u, w = P["wiggle_angle_rad"] * om * cs, dsc / half
                    wi = self.w_int
                    wi[0], wi[1], wi[2] = u * l0 + w * t0, u * l1 + w * t1, u * l2 + w * t2
                return
            cap = P["push_force_N"] / self.arm.stiffness_N_per_m  # the intent's largest lead [m]
            if self.one:
                lo, hi = c.workspace_m
                # the push is judged from the handle as felt a reaction time ago (vd[18])
                self.x_int = min(hi - c.workspace_margin_m, self.x_int + speed * dt, float(self._vd[18]) + cap)
                self.v_int, self.a_int = speed, 0.0
            else:  # scalar arithmetic: this runs every tick of the insertion
                a0, a1, a2 = self._ax
                p = self.p_int
                px, py, pz = p.tolist()
                vd = self._vd
                hx, hy, hz = float(vd[18]), float(vd[19]), float(vd[20])  # the handle as felt a reaction ago
                lead = (px - hx) * a0 + (py - hy) * a1 + (pz - hz) * a2 + speed * dt
                step = speed * dt - (lead - cap if lead > cap else 0.0)
                px, py, pz = px + step * a0, py + step * a1, pz + step * a2
                y = P["yield_rate_per_s"]
                if y > 0.0:  # the lateral intent drifts towards the handle: yielding to guidance
                    qx, qy, qz = obs.p_m.tolist()
                    dx, dy, dz = qx - px, qy - py, qz - pz
                    along = dx * a0 + dy * a1 + dz * a2
                    g = y * dt
                    px, py, pz = px + g * (dx - along * a0), py + g * (dy - along * a1), pz + g * (dz - along * a2)
                p[0], p[1], p[2] = px, py, pz
                self._clip_workspace(p)
                v = self.v_int3
                v[0], v[1], v[2] = speed * a0, speed * a1, speed * a2
                self.a_int3.fill(0.0)
                self.w_int.fill(0.0)
            return
        # wait, settle, done: hold still
        self.v_int = self.a_int = 0.0
        self.v_int3[:] = 0.0
        self.a_int3[:] = 0.0
        self.w_int[:] = 0.0

    def _hand(self, k: int, obs: OperatorObservation) -> Hand | Hand6:
        a, P = self.arm, self.p
        if not self.done:
            self._advance(k, obs)
        kk, b, ma = a.stiffness_N_per_m, a.damping_Ns_per_m, a.mass_kg
        lim = a.max_force_N
        if self.one:
            anchor = self.x_int
            lead = anchor - obs.x_m
            if kk * abs(lead) > lim:  # the arm cannot pull harder than max_force_N
                anchor = obs.x_m + math.copysign(lim / kk, lead)
            return Hand(b * self.v_int + ma * self.a_int, anchor, kk, b)
        an, hf, ht = self._anchor, self._hf, self._ht
        px, py, pz = self.p_int.tolist()
        hx, hy, hz = obs.p_m.tolist()
        dx, dy, dz = px - hx, py - hy, pz - hz
        n2 = dx * dx + dy * dy + dz * dz
        if kk * kk * n2 > lim * lim:  # the arm cannot pull harder than max_force_N
            f = lim / (kk * math.sqrt(n2))
            dx, dy, dz = f * dx, f * dy, f * dz
        an[0], an[1], an[2] = hx + dx, hy + dy, hz + dz
        vx, vy, vz = self.v_int3.tolist()
        ax, ay, az = self.a_int3.tolist()
        hf[0], hf[1], hf[2] = ma * ax + b * vx, ma * ay + b * vy, ma * az + b * vz
        rb = a.rot_damping_Nms_per_rad
        wx, wy, wz = self.w_int.tolist()
        ht[0], ht[1], ht[2] = rb * wx, rb * wy, rb * wz
        return Hand6(self._hf, self._ht, an, self.R_int, kk, b, a.rot_stiffness_Nm_per_rad, a.rot_damping_Nms_per_rad)
