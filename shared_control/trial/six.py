"""The 6-DoF loop of a trial (the methods :class:`~shared_control.trial.loop.TrialLoop` inherits).

Per tick, in Python: the operator, ``World.step``, ``Perception.tick`` when something is due and what
is rare; everything else is :func:`shared_control.trial._kernels.tick6` on the arenas of :meth:`Loop6._pack6`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared_control.teleop.channel import Channel
from shared_control.trial.signals import FINITE_CHECK_TICKS

Array = NDArray[np.float64]


class Loop6:
    """The 6-DoF master's loop; mixed into :class:`~shared_control.trial.loop.TrialLoop`, whose state it uses."""

    def _pack6(self) -> tuple[Array, NDArray[np.int64]]:
        """The 6-DoF tick's state in two arenas (layout ``T_*`` of :mod:`._kernels`); the
        components' attributes are rebound to their views, so their own methods work on the same numbers."""
        from shared_control.trial import _kernels as TRK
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
        (:func:`shared_control.trial._kernels.tick6`) for everything else; Python only for what is rare."""
        from shared_control.trial import _kernels as TRK
        from shared_control.teleop import _kernels as TK
        from shared_control.teleop.masters import Hand6

        w, m, op, perc, obs = self.world, self.master, self.operator, self.perception, self.obs
        n, fwd = self.signals.n, self.fwd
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
        F_SUCCESS, F_NONFINITE, F_REFUSED = TRK.F_SUCCESS, TRK.F_NONFINITE, TRK.F_REFUSED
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
            if est is not raw_est:  # an estimator output (100 Hz)
                raw_est = est
                self._take_estimate(k, est)
            fl = tick6(k, Fa, Ia, sd, site_xpos, site_xmat, xipos, cvel, subtree_com, qpos, P, rows,
                       FINITE_CHECK_TICKS, *h_args, m._hand_b)
            if perc.last_vision is not last_vision:  # a camera frame on this tick
                last_vision = perc.last_vision
                self._record_vision(k, last_vision)
            if fl:
                fl = self._rare_flags(k, fl, out6, Fa, Ia, P)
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
