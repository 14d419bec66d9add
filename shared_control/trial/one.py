"""The 1-DoF (joystick) loop of a trial (the methods :class:`~shared_control.trial.loop.TrialLoop` inherits).

Per tick, in Python: the operator, ``World.step``, ``Perception.tick`` when something is due and what
is rare (a changed alignment stiffness among it); everything else is
:func:`shared_control.trial._kernels.tick1` on the arenas of :meth:`Loop1._pack1`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from shared_control.teleop.channel import Channel
from shared_control.trial.signals import FINITE_CHECK_TICKS

Array = NDArray[np.float64]

#: The loop's "no hand read yet".
_NO_HAND = object()


class Loop1:
    """The 1-DoF master's loop; mixed into :class:`~shared_control.trial.loop.TrialLoop`, whose state it uses."""

    def _pack1(self) -> tuple[Array, NDArray[np.int64]]:
        """The 1-DoF tick's state in two arenas (layout ``T1_*`` of :mod:`._kernels`); the channels',
        ports' and guidance field's attributes are rebound to their views, so their own methods work on
        the same numbers. The joystick's state is copied in (:meth:`_joystick_back` writes it back)."""
        from shared_control.trial import _kernels as TRK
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
        from shared_control.trial import _kernels as TRK

        m, J = self.master, self._js.tolist()
        m.position_m, m.velocity_m_s, m.friction_N = J[TRK.J_X], J[TRK.J_V], J[TRK.J_FRIC]
        m.force_applied_N, m.hand_force_N = J[TRK.J_F], J[TRK.J_HF]
        m.saturated, m.at_limit = J[TRK.J_SAT] != 0.0, J[TRK.J_LIM] != 0.0

    def _run1(self, progress) -> tuple[str, str]:
        """The 1-DoF loop (joystick): per tick the operator, the world's step, perception, then one
        compiled call (:func:`shared_control.trial._kernels.tick1`) for everything else; Python only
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
        from shared_control.trial import _kernels as TRK

        w, m, op, perc, obs = self.world, self.master, self.operator, self.perception, self.obs
        n, fwd, video = self.signals.n, self.fwd, self.video
        Fa, Ia = self._pack1()
        rows = self._rows1 = np.zeros((n, TRK.ROW1_QPOS + w.model.nq))
        sd, site_xpos, site_xmat, xipos, cvel, subtree_com, P, _ = w.loop_kernel_args()
        qpos = w.data.qpos  # a live view
        ob, coef = self._ob, self._js[TRK.J_C:TRK.J_C + 6]
        axis, damping = m._axis, m.params.damping_Ns_per_m
        tick1, out1 = TRK.tick1, TRK.outgoing1
        F_SUCCESS, F_NONFINITE, F_REFUSED = TRK.F_SUCCESS, TRK.F_NONFINITE, TRK.F_REFUSED
        video_every = video.period_ticks
        video_any, video_off = video.jitter_ticks > 0, video.delay_ticks % video_every
        second = int(round(1.0 / self.tick_s))
        last_vision = perc.last_vision
        last_hand: object = _NO_HAND  # never an operator's answer: the first hand is always read
        h_key = None  # the hand's (stiffness, damping) of the coefficients in the arena
        raw_est = None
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
            if est is not raw_est:  # an estimator output (100 Hz)
                raw_est = est
                self._take_estimate(k, est)
            fl = tick1(k, Fa, Ia, sd, site_xpos, site_xmat, xipos, cvel, subtree_com, qpos, P, rows,
                       FINITE_CHECK_TICKS, h_f, h_a, h_k, h_b)
            if perc.last_vision is not last_vision:  # a camera frame on this tick
                last_vision = perc.last_vision
                self._record_vision(k, last_vision)
            if fl:
                fl = self._rare_flags(k, fl, out1, Fa, Ia, P)
                refused = bool(fl & F_REFUSED)
                if fl & F_NONFINITE:
                    return self._end(k, "failed", f"a non-finite state at tick {k}")
            if progress is not None and k and not k % second:
                progress(k / n)
            if fl & F_SUCCESS:
                return self._inserted(k)
            if op.done:
                return self._stopped(k)
        return self._timeout()
