"""The 1 kHz loop of one trial around its compiled tick (see :mod:`shared_control.trial` for the data flow).

:class:`TrialLoop` builds the trial's state (pre-positioning, mapping, channels, passivity ports) and
runs :meth:`TrialLoop._ticks`, one loop for both masters. Each master's side (:class:`.six.Side6`,
:class:`.one.Side1`) fills its part of the loop record :attr:`TrialLoop.state`
(:mod:`shared_control.trial.tick`: ``LOOP6``, ``LOOP1``), to which every block binds its own
record. Per tick, in order: on the ticks the operator's decisions are due (every tick for an
operator without ``compiled_record``), its observation and its ``act`` with the hand's arguments;
``World.step``; ``Perception.tick`` on the ticks it has something to do, an estimator output taken
by the guidance (:meth:`TrialLoop.take_estimate`) and a camera frame's record; then one compiled
call (:func:`.tick.tick6` or :func:`.tick.tick1`) does the rest of the tick and the next tick's
video, operator step (when its decisions are not due) and outgoing half, writing the tick's row of
:class:`Signals` by name; then what the tick's flags ask for (:meth:`TrialLoop.handle_flags`: the
operator's decisions, refills, a refused pose, the alignment's stiffness). On the ticks where
Python has nothing to do (no perception due after the step, no flag, no progress report), the world's
step and the compiled tick run in one compiled call for as many ticks in a row as that lasts
(:func:`.tick.run6`, :func:`.tick.run1`; :attr:`TrialLoop.compiled_runs`): the same calls in the
same order, the same results. The few
signals derived from others (contact, the gain diagonal, the held estimate's error) are filled after
the loop by :meth:`TrialLoop._derived_signals` (or, while a recording streams, for the rows it asks
for with :meth:`TrialLoop.fill_rows`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared_control import checks
from shared_control.clock import whole_ticks
from shared_control.errors import SharedControlError
from shared_control.guidance import _kernels as GK
from shared_control.operator import _kernels as OK
from shared_control.operator.motion import min_jerk
from shared_control.scenario import Scenario
from shared_control.sensing.ft_sensor import MINI45_SI_145_5, FTSensor
from shared_control.sim import _kernels as SK
from shared_control.teleop import architectures as AR
from shared_control.teleop.channel import Channel
from shared_control.teleop.mapping import Mapping6
from shared_control.teleop.passivity import EnergyPort, SlavePort6
from shared_control.trial import one, six
from shared_control.trial import tick as TT
from shared_control.trial.signals import CONTACT_MIN_N, FINITE_CHECK_TICKS, SIGNALS, Signals
from shared_control.uncertainty import se3

Array = NDArray[np.float64]

#: The loop's "no hand read yet".
_NO_HAND = object()

#: Master newton-metres per slave newton-metre of the contact torque fed back to a 6-DoF master.
#: A jammed peg's torque grows with the arm's rotational stiffness ``K_rot`` (250 Nm/rad) times the
#: master's rotation, so the hand feels a spring ``s_t K_rot`` behind the loop's delay ``tau`` (about
#: 3.5 ms at 1 ms each way: the channel, the tick, the F/T sensor's low-pass); a delayed spring acts as
#: a negative damping ``s_t K_rot tau``, which the handle's and the hand's rotational damping (about
#: 0.055 Nms/rad, the sigma.7's estimate and an operator's) must exceed. ``s_t = sf`` (0.5) gives
#: 125 Nm/rad and a limit cycle at the master's 0.4 Nm (measured: 800-900 N contact peaks on the
#: seed-1 fixed-gain trials); 0.03 keeps ``s_t K_rot tau`` (0.026 Nms/rad) below half that damping, and
#: maps the wrist sensor's 5 Nm range to 0.15 Nm, within the sigma.7's 0.4 Nm.
TORQUE_SCALE = 0.03


def compiled_overload(dispatcher: Any, args: tuple) -> Any:
    """The machine code ``dispatcher`` (a numba-compiled function) runs for arguments of the types of
    ``args`` (compiled, or loaded from numba's cache, as its first call would), as a function to call
    with arguments of exactly those types.

    A call through the dispatcher works out every argument's numba type (nested tuples in Python)
    and looks the overload up on each call; the loop's arguments keep their types for the whole trial
    (the same arrays, the hand's arrays and floats of fixed shapes), so the loop resolves the
    overload once. The arithmetic is the dispatcher's own: the results are the same bits. Anything
    but a numba dispatcher (e.g. a wrapped tick) is returned as it is. The arrays' numba types are
    kept for the process (:func:`_numba_type`: the loop record's type takes milliseconds to work out).
    """
    if not hasattr(dispatcher, "typeof_pyval"):
        return dispatcher
    return dispatcher.compile(tuple(_numba_type(dispatcher, a) for a in args))


#: The numba types of arrays seen by :func:`compiled_overload`, by what numba's type of an array
#: depends on (its class, dtype, number of dimensions, layout, writability and alignment).
_ARRAY_TYPES: dict[tuple, Any] = {}


def _numba_type(dispatcher: Any, a: Any) -> Any:
    """``dispatcher.typeof_pyval(a)``, an array's from :data:`_ARRAY_TYPES` once worked out, a
    tuple's from its items'."""
    if isinstance(a, tuple):
        from numba.core import types

        return types.BaseTuple.from_types([_numba_type(dispatcher, x) for x in a], type(a))
    if isinstance(a, np.ndarray):
        f = a.flags
        key = (type(a), a.dtype, a.ndim, f.c_contiguous, f.f_contiguous, f.writeable, f.aligned)
        t = _ARRAY_TYPES.get(key)
        if t is None:
            t = _ARRAY_TYPES[key] = dispatcher.typeof_pyval(a)
        return t
    return dispatcher.typeof_pyval(a)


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
        self._filled = 0  # rows 0 .. _filled-1 filled by fill_rows (derived and held signals final)
        self._scenario_record: tuple[dict[str, Any], str] | None = None
        #: the tick being run, and the loop record the compiled tick steps (:mod:`shared_control.trial.tick`)
        self.k = 0
        self.state = np.zeros(1, dtype=TT.LOOP1 if self.one_dof else TT.LOOP6)
        #: True: the ticks on which Python has nothing to do run in compiled runs (:meth:`_ticks`); False:
        #: every tick through the per-tick calls (e.g. to time ``World.step`` alone); the same results
        self.compiled_runs = True
        #: how many ticks the compiled runs did (the rest went through the per-tick calls)
        self.compiled_ticks = 0
        n = self.signals.n
        #: the rows written at estimator outputs (held after the loop)
        self.estimate_rows = np.zeros(n, dtype=bool)
        # the estimate and the peg's pose at each output; the estimate in the world and its error are
        # computed from them in one batch after the loop (:meth:`_hold_estimate_rows`)
        self._T_est_rows = np.zeros((n, 4, 4))
        self._T_peg_rows = np.zeros((n, 4, 4))
        # the arm's impedance, then the pre-positioning move to the start
        w.set_stiffness(np.asarray(s.arm.stiffness), damping_ratio=np.full(6, s.arm.damping_ratio), immediately=True)
        w.set_stiffness_rate(np.asarray(s.arm.stiffness_rate))
        self._preposition()
        self.tick0 = w.tick
        T0 = self.T_start = w.T_world_peg_true()
        T0[:3, 3] = self._p_start
        T0[:3, :3] = self._R_start
        self.T_world_hole_true = w.T_world_hole_true()  # the board is fixed
        # the wrist and taskboard F/T sensors, at rest on the truth after the pre-positioning (tared)
        g = comp.rngs
        self.ft_wrist = comp.ft_wrist if comp.ft_wrist is not None else FTSensor(MINI45_SI_145_5, self.tick_s,
                                                                                  g["ft_wrist"])
        self.ft_board = comp.ft_board if comp.ft_board is not None else FTSensor(MINI45_SI_145_5, self.tick_s,
                                                                                  g["ft_board"])
        self.ft_wrist.settle(w.contact_wrench_from_flange())
        self.ft_board.settle(w.environment_wrench())
        self.arm_stiffness = np.asarray(s.arm.stiffness, dtype=float)
        # mapping, channels, passivity ports
        if self.one_dof:
            p = m.params
            ctx = OperatorContext(master_kind="1dof", tick_s=self.tick_s, time_limit_s=s.time_limit_s,
                                  position_scale=self.sp, force_scale=self.sf, workspace_shape="range",
                                  workspace_m=tuple(p.range_m), **self._operator_knows(s))
            self.x0 = float(m.position_measured)
            self.fwd = Channel(c.forward, self.tick_s, TT.FWD1, g["channel_forward"],
                               np.array([self.x0] + [0.0] * (TT.FWD1 - 1)))
        else:
            p = m.params
            self.mapping = Mapping6(self.sp, self.sf, TORQUE_SCALE)
            pm, Rm = m.pose_measured()
            self.mapping.engage(pm, Rm, T0[:3, 3], T0[:3, :3])
            ctx = OperatorContext(master_kind="6dof", tick_s=self.tick_s, time_limit_s=s.time_limit_s,
                                  position_scale=self.sp, force_scale=self.sf, workspace_shape=p.workspace,
                                  workspace_m=tuple(p.workspace_m),
                                  R_handle_peg=handle_peg_rotation(Rm, self.mapping.R_tm, T0[:3, :3]),
                                  **self._operator_knows(s))
            init = np.concatenate([T0[:3, 3], T0[:3, :3].ravel(), np.zeros(TT.FWD6 - 12)])
            self.fwd = Channel(c.forward, self.tick_s, TT.FWD6, g["channel_forward"], init)
        z0 = T0[:3, 2].copy()
        back0 = np.zeros(TT.BACK)
        back0[TT.BACK_AXIS:TT.BACK_AXIS + 3] = z0
        back0[TT.BACK_XS:TT.BACK_XS + 3] = T0[:3, 3]
        back0[TT.BACK_M + 3] = 1.0  # no model wall yet (model_mediated renders the delayed force)
        self.bwd = Channel(c.backward, self.tick_s, TT.BACK, g["channel_backward"], back0)
        import dataclasses

        video_cfg = dataclasses.replace(c.backward, period_s=s.video_period_s)
        self.video = Channel(video_cfg, self.tick_s, 17, g["video"], np.concatenate([self._T_peg_hole().ravel(), [0.0]]))
        self.video.bind(self.state["video"])
        self.port_m, self.port_s = EnergyPort(self.tick_s), EnergyPort(self.tick_s)
        #: the passivity control's code in the tick (0 none, ``TT.PC_TDPA``, ``TT.PC_TDPN``)
        self.tdpa = {"tdpa": TT.PC_TDPA, "tdpn": TT.PC_TDPN}.get(c.passivity, 0)
        if self.tdpa == TT.PC_TDPN:  # the TDPN's slave port, its record in the loop record
            self.pc_s = SlavePort6(self.tick_s, self.sf / self.sp, TORQUE_SCALE, c.drift_time_s)
            self.pc_s.bind(self.state["pc_s"])
            self.pc_s.exchange(c.tdpn_exchange, c.tdpn_slave_reserve_J, c.tdpn_toward)
            self.port_m.exchange(c.tdpn_exchange, c.tdpn_reserve_J, c.tdpn_harvest_Ns_per_m, c.tdpn_tank_J)
        b = np.asarray(s.estimate_bias, dtype=float)
        self.bias_T = se3.exp(b) if np.any(b != 0.0) else None
        # an estimate's hand-over (:func:`.tick.take_estimate`): the bias as (4, 4), or (0, 4) for none
        self._bias4 = np.zeros((0, 4)) if self.bias_T is None else np.ascontiguousarray(self.bias_T)
        #: the world's arrays the compiled steps read (:func:`.tick.tick6`'s ``world``; live views)
        self.world_args = (*w.loop_kernel_args(), w.data.qpos)
        self.fill_consts(self.state[0]["c"])
        self.obs = OperatorObservation()
        self.obs.T_peg_hole_seen = self.state[0]["obs_T"]  # what the operator's screen shows (tick.video)
        self.operator.reset(ctx)
        self._operator_record()
        w.set_setpoint(T0)

    def _operator_record(self) -> None:
        """The operator's record and delay ring that the compiled tick steps
        (:func:`.tick.tick6`): the operator's own when it offers them (``compiled_record``,
        :mod:`shared_control.operator.protocol`), else the loop's, never quiet (``prime`` set), into
        which :meth:`~.six.Side6.hand_args` writes each hand."""
        get = getattr(self.operator, "compiled_record", None)
        #: True when the compiled tick runs the operator's step itself on its quiet ticks
        self.record_operator = get is not None
        if get is None:
            self.op_state, self.op_ring = np.zeros(1, dtype=OK.OPERATOR), np.zeros((1, OK.W))
            self.op_state[0]["prime"] = 1.0
            return
        st, ring = get()
        if not (isinstance(st, np.ndarray) and st.dtype == OK.OPERATOR and st.shape == (1,)
                and isinstance(ring, np.ndarray) and ring.dtype == np.float64 and ring.ndim == 2
                and ring.shape[1] == OK.W and ring.flags.c_contiguous):
            raise SharedControlError(f"operator {type(self.operator).__name__}: compiled_record() must return a (1,) "
                                     f"array of shared_control.operator._kernels.OPERATOR and a C-contiguous (n, {OK.W}) "
                                     f"float64 ring, got {getattr(st, 'dtype', type(st).__name__)} and "
                                     f"{getattr(ring, 'shape', type(ring).__name__)}")
        self.op_state, self.op_ring = st, ring

    def scenario_record(self) -> tuple[dict[str, Any], str]:
        """The scenario's ``to_dict()`` and ``digest()``, computed once for the trial (its result and its
        recording's properties both carry them); the dict is shared: read it, do not change it."""
        if self._scenario_record is None:
            self._scenario_record = (self.scenario.to_dict(), self.scenario.digest())
        return self._scenario_record

    # ------------------------------------------------------------------------------------------ setup
    @staticmethod
    def _operator_knows(s: Scenario) -> dict[str, Any]:
        """What the operator sees of the task before it starts: the lateral offset that still enters
        (half the clearance plus the chamfer), the screen's lag behind the hand (both channels' delays)
        and the handle's own mass and damping (the device's, unloaded: a practised hand has learned them)."""
        tb, c, dev = s.scene.taskboard, s.coupling, s.master.params()
        return {"entry_tolerance_m": 0.5 * float(tb.clearance_m) + float(tb.chamfer_m),
                "video_lag_s": float(c.forward.delay_s) + float(c.backward.delay_s),
                "handle_mass_kg": float(dev.mass_kg), "handle_damping_Ns_per_m": float(dev.damping_Ns_per_m)}

    def _preposition(self) -> None:
        """Move the peg from its aligned start to ``start_offset_m`` (min-jerk, 80 % of the time, then hold)."""
        s, w = self.scenario, self.world
        T = w.T_world_peg_true()
        p0, R0 = T[:3, 3].copy(), T[:3, :3].copy()
        d = np.asarray(s.start_offset_m, dtype=float)
        n = whole_ticks("world.preposition_s", s.preposition_s, self.tick_s, exact=False)
        n_move = int(0.8 * n)
        tw = np.zeros(6)
        for k in range(n):
            if n_move > 0 and k < n_move:
                u, du, _ = min_jerk((k + 1) / n_move)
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
            self.signals.used = self.k
            out = "failed", f"{type(exc).__name__}: {exc}"
        except FloatingPointError as exc:
            self.signals.used = self.k
            out = "failed", f"non-finite arithmetic: {exc}"
        self.fill_rows(self._filled, self.signals.used)  # the rows filled from the start on are final
        return out

    def fill_rows(self, k0: int, k1: int) -> None:
        """Fill the derived and held signals of rows ``k0 .. k1-1`` now, as the end of :meth:`run` does for all.

        For streaming a running trial's signals (:mod:`shared_control.recording`): call it from the
        ``progress`` callback with rows the loop has finished (``k1`` at most the current tick). A row's
        derived and held values depend on that row and earlier ones only, and are computed row by row
        alike in any batch, so calling this changes no signal and no metric; the end of :meth:`run`
        fills only the rows after those filled without a gap from row 0, and so does this (a row is
        filled once: those are final, each row depending on earlier rows only).
        """
        if k0 <= self._filled:
            k0, self._filled = self._filled, max(self._filled, k1)
        if k1 <= k0:
            return
        self._hold_estimate_rows(k0, k1)
        self._derived_signals(k0, k1)

    def _derived_signals(self, k0: int = 0, k1: int | None = None) -> None:
        """Signals derived from others after the loop: contact, the gain diagonal, the 6-DoF slave's
        stiffness (constant after the start; the 1-DoF tick records its own)."""
        n, A = self.signals.used if k1 is None else k1, self.signals.arrays
        fe = A["f_env"][k0:n]
        A["contact"][k0:n] = np.einsum("ij,ij->i", fe, fe) > CONTACT_MIN_N * CONTACT_MIN_N
        A["gain_diag"][k0:n] = A["gain_scale"][k0:n] * np.asarray(self.scenario.guidance.stiffness, dtype=float)
        if not self.one_dof:  # only the 1-DoF alignment changes the slave's stiffness after the start
            A["stiffness"][k0:n] = self.world.controller.k_cur

    def _hold_estimate_rows(self, k0: int = 0, k1: int | None = None) -> None:
        """The estimate in the world (``T_world_peg T_peg_hole_est``), its error and NEES at each
        estimator output, then a sample-and-hold between outputs.

        ``e = log(T_peg_hole_est^-1 T_peg_hole_true)`` (hole frame, as
        :func:`shared_control.vision.perception.estimate_error`) and ``NEES = e^T cov_hole^-1 e``
        (a pseudo-inverse where the covariance is singular, e.g. error models scaled to 0).
        """
        rows = self.estimate_rows
        n = self.signals.used if k1 is None else k1
        A = self.signals.arrays
        out = k0 + np.flatnonzero(rows[k0:n])
        if out.size:  # the estimate in the world, T_world_peg T_peg_hole_est
            A["T_world_hole_est"][out] = self._T_peg_rows[out] @ self._T_est_rows[out]
        valid = out[A["est_valid"][out] > 0.5]
        if valid.size:
            T_true = se3.inv(self._T_peg_rows[valid]) @ self.T_world_hole_true  # T_peg_world T_world_hole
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
        self.k = 0
        st = self.state  # the blocks both sides have bound to the loop record, then the side's own
        self.fill_arch(st[0]["arch"])
        st[0]["setpoint"]["T"] = self.T_start
        for block, name in ((self.fwd, "fwd"), (self.bwd, "bwd"), (self.port_m, "port_m"), (self.port_s, "port_s"),
                            (self.guidance, "guidance"), (self.ft_wrist, "wrist"), (self.ft_board, "board")):
            block.bind(st[name])
        return self._ticks(progress, one.Side1(self) if self.one_dof else six.Side6(self))

    def _ticks(self, progress, side: one.Side1 | six.Side6) -> tuple[str, str]:
        """The loop over ticks, for either master (``side``: :class:`.six.Side6`, :class:`.one.Side1`).

        Tick ``k`` in order: the operator's ``act`` when its decisions are due (the hand's arguments
        when it hands a new one); then either the world's step, perception when something is due
        (an estimator output taken and recorded, a camera frame recorded) and one compiled call
        (``side.tick``: :func:`.tick.tick6` or :func:`.tick.tick1`) for everything else (the next
        tick's video and, on its quiet ticks, the operator's compiled step among it), or, when the
        step leaves perception nothing to do, one compiled run (``side.run``: :func:`.tick.run6`,
        :func:`.tick.run1`) of the world's step and that compiled tick for this tick and the ticks
        after it that have nothing for Python either (no perception due, no operator's decisions, no
        flag, no progress report) and were not begun with the operator's ``act`` (its ``done`` is
        read after that tick); then, for the last tick done, what its flags ask for, the progress
        report, the end. The run does what the per-tick calls do, tick by tick: the same results."""
        w, op, perc, obs = self.world, self.operator, self.perception, self.obs
        n, st, rows = self.signals.n, self.state, self.signals.rows
        s0 = st[0]
        world = self.world_args
        P = world[6]
        fwd, bwd, vid = self.channel_args(self.fwd), self.channel_args(self.bwd), self.channel_args(self.video)
        sens = (self.ft_wrist.noise, self.ft_board.noise)  # refilled in place
        ops, ring = self.op_state, self.op_ring
        outgoing, observe, hand_args = side.outgoing, side.observe, side.hand_args
        tick = compiled_overload(side.tick, (0, st, ops, ring, fwd, bwd, vid, world, sens, rows))
        step = w.loop_step_args() if self.compiled_runs else None
        run = None if step is None else compiled_overload(side.run, (0, 0, 0, st, ops, ring, fwd, bwd, vid, world, sens,
                                                                     rows, step))
        F_SUCCESS, F_NONFINITE, F_REFUSED, F_ACT = TT.F_SUCCESS, TT.F_NONFINITE, TT.F_REFUSED, TT.F_ACT
        second = whole_ticks("the progress period", 1.0, self.tick_s, exact=False)
        next_progress = second if progress is not None else n
        last_vision = perc.last_vision
        last_hand: object = _NO_HAND  # never an operator's answer: the first hand is always read
        raw_est = None
        self.fwd.refill()
        refused = not outgoing(0, s0, fwd, P)  # the outgoing half of tick 0
        self.video_tick(0)
        act = True  # the first tick's decisions (the operator primes its delay line)
        k = 0
        while k < n:
            self.k = k
            acted = act
            if act:  # the operator's decisions (else tick k - 1 ran its compiled step)
                obs.tick = k
                if observe is not None:
                    observe(obs)
                obs.seen, obs.inserted_seen = bool(s0["obs_seen"] > 0.5), bool(s0["obs_ins"] > 0.5)
                hand = op.act(obs)
                if hand is not last_hand:
                    last_hand = hand
                    hand_args(hand)
            if refused:
                w.set_setpoint(s0["setpoint"]["T"], s0["setpoint"]["twist"])  # raises with the reason
            # the ticks from k whose step leaves perception nothing to do (the world's tick after the
            # step below its next_due), the progress report's tick the last
            k_end = min(n, k + perc.next_due - 1 - w.tick, next_progress + 1, k + 1 if acted else n)
            if run is not None and k_end > k:
                j, fl, status = run(k, k_end, w.tick, st, ops, ring, fwd, bwd, vid, world, sens, rows, step)
                self.k = j
                w.loop_stepped(j - k + (status != SK.STEP_ERROR), status)  # raises if a step failed
                if status:  # pragma: no cover - loop_stepped raised
                    raise SharedControlError(f"the world's step at tick {j} failed")
                self.compiled_ticks += j - k + 1
                k = j
            else:
                w.step()
                if w.tick >= perc.next_due:  # Perception.tick has something to do (else it returns at once)
                    perc.tick(w.tick)
                    est = perc.estimate
                    if est is not raw_est:  # an estimator output (100 Hz)
                        raw_est = est
                        self.take_estimate(k, est)
                    if perc.last_vision is not last_vision:  # a camera frame on this tick
                        last_vision = perc.last_vision
                        self.record_vision(k, last_vision)
                fl = tick(k, st, ops, ring, fwd, bwd, vid, world, sens, rows)
            act = False
            if fl:
                fl = self.handle_flags(k, fl, outgoing, fwd, P)
                refused, act = bool(fl & F_REFUSED), bool(fl & F_ACT)
                if fl & F_NONFINITE:
                    return self.end(k, "failed", f"a non-finite state at tick {k}")
            if k >= next_progress:
                next_progress += second
                progress(k / n)
            if fl & F_SUCCESS:
                return self.inserted(k)
            if acted and op.done:
                return self.stopped(k)
            k += 1
        return self.timed_out()

    # ------------------------------------------------------------------------------------------ shared steps
    def fill_arch(self, rec: np.void) -> None:
        """The architecture's record (:data:`~shared_control.teleop.architectures.ARCH`) into ``rec``."""
        s = self.scenario
        tb = s.scene.taskboard
        AR.fill(rec, s.coupling.arch, self.T_start[:3, 3], self.arm_stiffness, self.tick_s, float(tb.depth_m),
                0.5 * float(tb.clearance_m) + float(tb.chamfer_m), float(tb.chamfer_m))

    def fill_consts(self, c: np.void) -> None:
        """The tick's constants (:data:`~shared_control.trial.tick.CONSTS`) into ``c``."""
        T_hole = self.T_world_hole_true
        board = self.world.board_sensor()
        c["z_hole"] = T_hole[:3, 2]
        c["d_hole"] = float(T_hole[:3, 2] @ T_hole[:3, 3])
        c["goal"], c["tol"] = self.scenario.insertion_depth_m, checks.ROTATION_TOL
        c["board_force"], c["board_torque"], c["board_site"] = board["force_adr"], board["torque_adr"], board["site"]
        c["board_weight"], c["board_com"] = board["weight"], board["com"]
        c["sp"], c["sf"], c["tdpa"] = self.sp, self.sf, self.tdpa
        c["refill_at"], c["check_every"] = Channel.REFILL_AT, FINITE_CHECK_TICKS
        c["T_hole"] = T_hole

    @staticmethod
    def channel_args(ch: Channel) -> tuple:
        """A channel's arrays as the compiled tick takes them: ``(ring, send_ticks, uniforms, held)``."""
        return ch.ring, ch.send_ticks, ch.uniforms, ch.held

    def video_tick(self, k: int) -> None:
        """The video channel's tick ``k`` in one compiled call (:func:`.tick.video`, which the
        compiled tick runs for the ticks after the first): a frame pushed on its send ticks, what
        arrives shown on the operator's screen (the observation's ``T_peg_hole_seen`` views it;
        ``seen``, ``inserted_seen`` set here)."""
        if TT.video(k, self.state, self.channel_args(self.video), self.world_args):
            self.video.refill()
        s0 = self.state[0]
        self.obs.seen, self.obs.inserted_seen = bool(s0["obs_seen"] > 0.5), bool(s0["obs_ins"] > 0.5)

    def take_estimate(self, k: int, est: Any) -> None:
        """An estimator output (100 Hz) at tick ``k`` in one compiled call (:func:`.tick.take_estimate`):
        the scenario's bias applied, recorded (row ``k``'s covariance and validity, the estimate and the
        peg's pose from which :meth:`_hold_estimate_rows` computes the estimate in the world and its
        error) and taken by the guidance, anchored at the peg's pose of this tick (a policy whose target
        is not compiled computes it after: ``GuidanceField.take_target``); the model-mediated slave's
        model takes it too. None (no estimate): the guidance fades."""
        if est is None:
            self.guidance.take(None)
            return
        cov, valid = est.cov_hole, est.valid
        status = TT.take_estimate(k, self.state, est.T_peg_hole_est, cov, valid, self._bias4, self.world_args,
                                  self.signals.rows, self._T_est_rows, self._T_peg_rows, self.estimate_rows)
        if status == GK.TAKE_TARGET_LEFT:
            self.guidance.take_target(cov)
        elif status:
            self.guidance.take_arrays(self._T_peg_rows[k].copy(), self._T_est_rows[k].copy(), cov, valid)  # raises
            raise SharedControlError("the guidance refused the estimate")  # pragma: no cover - it raised
        if self.scenario.coupling.architecture == "model_mediated":  # the slave's model takes it too
            AR.take_estimate(self.state[0]["arch"], self.scenario.coupling.arch,
                             self._T_peg_rows[k] @ self._T_est_rows[k], cov, bool(valid))

    def handle_flags(self, k: int, fl: int, outgoing, fwd: tuple, P: Array) -> int:
        """What a compiled tick's flags ask of Python (``F_*`` of :mod:`.tick`): the guidance's error
        for a refused pose, the alignment's new stiffness, channel and sensor refills and then the next tick's
        ``outgoing`` half; returns the flags, ``F_REFUSED`` added if that setpoint was refused."""
        s0 = self.state[0]
        if fl & TT.F_WRENCH:
            r = s0["reads"]
            self.guidance.wrench(r["T_peg"].copy(), r["twist"].copy())  # raises with the reason
            raise SharedControlError("the guidance refused the peg's pose or twist")  # pragma: no cover
        if fl & TT.F_STIFF:  # the alignment's stiffness changed (the 1-DoF tick recorded it as set)
            self.world.set_stiffness(s0["k_align"].copy(), damping_ratio=np.full(6, self.scenario.arm.damping_ratio))
        if fl & TT.F_REFILL_B:
            self.bwd.refill()
        if fl & TT.F_REFILL_V:
            self.video.refill()
        if fl & TT.F_REFILL_S:
            for sensor in (self.ft_wrist, self.ft_board):
                if sensor.needs_refill:
                    sensor.refill()
        if fl & TT.F_OUT:  # channel m->s refilled first, then the next tick's outgoing half
            self.fwd.refill()
            if not outgoing(k + 1, s0, fwd, P):
                fl |= TT.F_REFUSED
        return fl

    def inserted(self, k: int) -> tuple[str, str]:
        return self.end(k, "success", f"inserted to {self.scenario.insertion_depth_m:g} m at {k * self.tick_s:.3f} s")

    def record_vision(self, k: int, lv: Any) -> None:
        row = self.signals.arrays["vision"][k]
        row[0], row[1], row[2], row[3] = 1.0, lv.found, lv.dropped, lv.score

    def end(self, k: int, status: str, reason: str) -> tuple[str, str]:
        self.signals.used = k + 1
        if status == "success":
            self.success_tick = k
        return status, reason

    def stopped(self, k: int) -> tuple[str, str]:
        st = str(getattr(self.operator, "status", "done"))
        why = getattr(self.operator, "reason", "")
        why = f": {why}" if why else ""
        return self.end(k, "gave_up", f"the operator stopped ({st}{why}) at {k * self.tick_s:.3f} s before the insertion depth")

    def timed_out(self) -> tuple[str, str]:
        s = self.scenario
        self.signals.used = self.signals.n
        return "timeout", f"the insertion depth {s.insertion_depth_m:g} m was not reached within {s.time_limit_s:g} s"
