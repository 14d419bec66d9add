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

The decisions (the phases above, glances, planning a sub-movement) are the Python below, run only
on the ticks where they can change something (a glance, a felt push over force_limit_N, a phase's
time-out); what runs every tick (the delay line, the intent's motion in the current phase, the
hand) is one compiled call, :mod:`shared_control.operator._kernels`, on a flat arena of which this
object's arrays (``p_int``, ``R_int``, the segment, the hand's buffers) are views.

Parameter bounds are the ranges that make sense for a human operator; the shipped profiles pick
sub-ranges, which are estimates (see each profile's comments).
"""

from __future__ import annotations

import math

import numpy as np

from shared_control.errors import InputError
from shared_control.operator import _kernels as K
from shared_control.operator.motion import duration_s, ticks_for
from shared_control.operator.perception import OperatorPerception, angle_of
from shared_control.operator.profile import Bound, OperatorDraw
from shared_control.operator.protocol import OperatorContext, OperatorObservation
from shared_control.sim._kernels import rotation_log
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
#: The compiled motion of each phase (shared_control.operator._kernels).
_MOTION = {"wait": K.HOLD, "settle": K.HOLD, "done": K.HOLD, "reach": K.SEGMENT, "align": K.SEGMENT,
           "backoff": K.SEGMENT, "insert": K.INSERT, "wiggle": K.WIGGLE}
_SHAPES = ("box", "sphere", "cylinder", "range")
_F_SEEN, _F_INSERTED, _F_PUSHED, _F_CLIP = K.F_SEEN, K.F_INSERTED, K.F_PUSHED, K.F_CLIP
_NEVER = 1 << 62


def _slot(offset: int) -> property:
    """A float attribute kept in the arena slot ``offset`` (the compiled tick reads and writes it)."""
    return property(lambda self: float(self._S[offset]), lambda self, v: self._S.__setitem__(offset, v))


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
        self._prime = True  # act checks the context on its first tick
        self.done = False
        self.status = "running"
        self.phase = "wait"

    # 1-DoF intent [m] and its rate, in the arena (the compiled tick moves them)
    x_int, v_int, a_int = _slot(K.X), _slot(K.V), _slot(K.A)

    # ---------------------------------------------------------------- set-up
    def reset(self, context: OperatorContext) -> None:
        if not isinstance(context, OperatorContext):
            raise InputError(f"context: expected an OperatorContext, got {type(context).__name__}")
        self.ctx = c = context
        P, a = self.p, self.arm
        dt = c.tick_s
        self.one = c.one_dof
        self.n_react = int(round(P["reaction_time_s"] / dt))
        self.perc = OperatorPerception(self.draw.perception, self._rng, dt)  # type: ignore[arg-type]
        self.stuck_ticks = ticks_for(P["stuck_time_s"], dt)
        self.wiggle_ticks = ticks_for(P["wiggle_time_s"], dt)
        self.limit_ticks = c.ticks
        # the per-tick state and parameters in one arena (layout of shared_control.operator._kernels);
        # the arrays below are views into it
        self._S = S = np.zeros(K.arena_size(self.n_react))
        S[K.RING_N] = self.n_react + 1
        S[K.DT], S[K.V_INS], S[K.PSCALE] = dt, P["insert_speed_m_s"], c.position_scale
        S[K.CAP] = P["push_force_N"] / a.stiffness_N_per_m  # the intent's largest lead while inserting [m]
        S[K.YIELD] = P["yield_rate_per_s"]
        S[K.OMEGA] = 2.0 * math.pi * P["wiggle_freq_hz"]
        S[K.AMP] = P["wiggle_amplitude_m"] / c.position_scale
        S[K.HALF] = 0.5 * self.wiggle_ticks * dt  # the wiggle's orientation correction takes its first half
        S[K.ANGLE] = P["wiggle_angle_rad"]
        S[K.WS_SHAPE], S[K.MARGIN] = _SHAPES.index(c.workspace_shape), c.workspace_margin_m
        S[K.WS:K.WS + len(c.workspace_m)] = c.workspace_m
        S[K.ARM_K], S[K.ARM_B], S[K.ARM_M] = a.stiffness_N_per_m, a.damping_Ns_per_m, a.mass_kg
        S[K.ARM_LIM], S[K.ARM_RB] = a.max_force_N, a.rot_damping_Nms_per_rad
        S[K.FORCE_LIMIT] = P["force_limit_N"]

        def view(offset: int, shape: tuple[int, ...] = (3,)) -> np.ndarray:
            return S[offset:offset + math.prod(shape)].reshape(shape)

        # intent and its rate (6-DoF; 1-DoF: x_int, v_int, a_int)
        self.p_int, self.v_int3, self.a_int3 = view(K.P_INT), view(K.V_INT), view(K.A_INT)
        self.R_int, self.w_int = view(K.R_INT, (3, 3)), view(K.W_INT)
        # current sub-movement (the 1-DoF one in S[SEG_X0], S[SEG_DX])
        self._seg_k0, self._seg_n = 0, 0
        self._seg_p0, self._seg_dp = view(K.SEG_P0), view(K.SEG_DP)
        self._seg_R0, self._seg_phi = view(K.SEG_R0, (3, 3)), view(K.SEG_PHI)
        self._seg_w = view(K.SEG_W)  # R0 phi: the segment's rotation axis in the base frame
        self._E = view(K.E, (3, 3))  # scratch rotation
        # insertion
        self.axis_m = view(K.AXIS)  # insertion direction in the master frame (6-DoF)
        self._lat1, self._lat2 = view(K.LAT1), view(K.LAT2)
        self._base_p, self._base_R = view(K.BASE_P), view(K.BASE_R, (3, 3))
        self._turn = view(K.TURN)  # the wiggle's orientation correction, base frame [rad]
        for R in (self.R_int, self._seg_R0, self._E, self._base_R):
            R[:] = np.eye(3)
        self.axis_m[:], self._lat1[:], self._lat2[:] = _EZ, (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)
        # the hand handed to the master (arrays reused; the master reads them within the tick)
        self._hf, self._ht, self._anchor = view(K.HF), view(K.HT), view(K.ANCHOR)
        # what the decisions of this tick react to: felt and seen a reaction time ago (see act)
        self._vd = view(K.OUT, (30,))  # T (16), seen, inserted, handle x or p (3) and R (9)
        self._vdT = view(K.OUT, (4, 4))
        self._flags = 0
        self._prime = True
        self._glance_at = 0  # the first tick the next glance may be taken (when the hole is seen)
        self._wake = self.limit_ticks  # the first tick a decision or the time-out can be due without a glance or a push
        self._hand_items: tuple = (self._hf, self._ht, self._anchor, self.R_int, a.stiffness_N_per_m,
                                   a.damping_Ns_per_m, a.rot_stiffness_Nm_per_rad, a.rot_damping_Nms_per_rad)
        self.done, self.status = False, "running"
        self._enter("wait", 0)
        self.retries = self.wiggles = self.corrections = 0
        self._started = False
        self._best_depth = -math.inf
        self._progress_k = 0
        self._from = "wait"

    # ---------------------------------------------------------------- one tick
    def act(self, obs: OperatorObservation) -> Hand | Hand6:
        """The hand for tick ``obs.tick``: decide (Python) on what was felt and seen a reaction time ago,
        then one compiled call stores this tick's observation in the delay line, moves the intent
        and computes the hand (:func:`shared_control.operator._kernels.tick6` / ``tick1``)."""
        if self._prime:  # the first tick (every tick without a reaction delay): the delay line's first value
            if self.ctx is None:
                raise InputError("act: call reset(context) first")
            S = self._S
            if not self._started:
                self._started = True
                self.x_int = obs.x_m
                self.p_int[:] = obs.p_m
                self.R_int[:] = obs.R_master
            if self.one:
                self._flags = K.prime1(S, obs.x_m, obs.force_felt_N, obs.T_peg_hole_seen, obs.seen, obs.inserted_seen)
            else:
                self._flags = K.prime6(S, obs.p_m, obs.R_master, obs.force_felt3_N, obs.torque_felt_Nm,
                                       obs.T_peg_hole_seen, obs.seen, obs.inserted_seen)
            self._prime = self.n_react == 0
        k, S, fl = obs.tick, self._S, self._flags
        new = False
        if fl & _F_SEEN and k >= self._glance_at:  # a period after the last glance (any tick before the first)
            new = self.perc.update(k, self._vdT, True)
            self._glance_at = self.perc.glance_tick + self.perc.period_ticks
        if not self.done:
            if fl & _F_INSERTED:
                self._finish("inserted", obs)
            elif new or fl & _F_PUSHED or k >= self._wake:  # on the other ticks _decide does nothing
                if k >= self.limit_ticks:
                    self._finish("time_out", obs)
                else:
                    self._decide(k, obs, new)
                    self._wake = min(self._wake_tick(), self.limit_ticks)
        if self.one:
            self._flags = K.tick1(S, k, obs.x_m, obs.force_felt_N, obs.T_peg_hole_seen, obs.seen, obs.inserted_seen)
            return Hand(float(S[K.HAND_F1]), float(S[K.HAND_A1]), self.arm.stiffness_N_per_m, self.arm.damping_Ns_per_m)
        fl = K.tick6(S, k, obs.p_m, obs.R_master, obs.force_felt3_N, obs.torque_felt_Nm, obs.T_peg_hole_seen,
                     obs.seen, obs.inserted_seen)
        self._flags = fl
        if fl & _F_CLIP:  # near a round workspace's edge: clipped as the plan is, then the hand
            self._clip_workspace(self.p_int)
            K.hand6(S, obs.p_m)
        # a new Hand6 each tick (a master repacks a hand object it has not seen) of the same arrays and
        # gains; tuple.__new__ skips the NamedTuple's Python-level __new__
        return tuple.__new__(Hand6, self._hand_items)

    # ---------------------------------------------------------------- decisions
    def _decide(self, k: int, obs: OperatorObservation, new: bool) -> None:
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
        # insert / wiggle: react to the felt force against the insertion (-f_d . axis_m, 1-DoF -f_d)
        if self._S[K.RESIST] > P["force_limit_N"]:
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
                self._S[K.BASE_X] = self._vd[18]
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

    def _wake_tick(self) -> int:
        """The first tick at which :meth:`_decide` can act without a new percept or a felt push.

        Its time-outs: the end of a sub-movement, ``stuck_time_s`` without progress while inserting,
        the end of a wiggle. Waiting and settling end only on a glance, an insertion on a push too.
        """
        ph = self.phase
        if ph in ("reach", "align", "backoff"):
            return self._seg_k0 + self._seg_n
        if ph == "insert":
            return self._progress_k + self.stuck_ticks + 1
        if ph == "wiggle":
            return self._phase_k + self.wiggle_ticks
        return _NEVER

    def _enter(self, phase: str, k: int) -> None:
        self.phase, self._phase_k = phase, k
        self._S[K.PHASE], self._S[K.PHASE_K] = _MOTION[phase], k

    def _finish(self, status: str, obs: OperatorObservation) -> None:
        self.done, self.status = True, status
        self._enter("done", self._phase_k)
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
        self._seg_k0, self._seg_n = k, ticks_for(duration_s(xf - x0, P["reach_speed_m_s"], P["min_move_s"]), c.tick_s)
        S = self._S
        S[K.SEG_K0], S[K.SEG_N], S[K.SEG_X0], S[K.SEG_DX] = k, self._seg_n, x0, xf - x0

    def _segment_6(self, k: int, p_f: np.ndarray, R_f: np.ndarray) -> None:
        c, P = self.ctx, self.p
        p_f = self._clip_workspace(p_f.copy())
        self._seg_p0[:] = self.p_int
        self._seg_dp[:] = p_f - self.p_int
        self._seg_R0[:] = self.R_int
        rotation_log(self.R_int.T @ R_f, self._seg_phi)
        self._seg_w[:] = self._seg_R0 @ self._seg_phi
        self._S[K.SEG_ROT] = 1.0 if np.any(self._seg_phi != 0.0) else 0.0
        dist = float(np.linalg.norm(self._seg_dp))
        # rotations: about 1 rad/s at the reach speed of 0.1 m/s (an estimate: wrist and arm together)
        ang = float(np.linalg.norm(self._seg_phi)) * 0.1
        T = max(duration_s(dist, P["reach_speed_m_s"], P["min_move_s"]), duration_s(ang, P["reach_speed_m_s"], P["min_move_s"]))
        self._seg_k0, self._seg_n = k, ticks_for(T, c.tick_s)
        self._S[K.SEG_K0], self._S[K.SEG_N] = k, self._seg_n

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
        self._best_depth, self._progress_k = self._depth(), k
        self._S[K.INS_K0] = k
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
