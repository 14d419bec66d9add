"""The 6-DoF loop of a trial (run by :class:`~shared_control.trial.loop.TrialLoop`).

Per tick, in Python: the operator, ``World.step``, ``Perception.tick`` when something is due and what
is rare; everything else is :func:`shared_control.trial.tick.tick6` on the loop record filled by
:func:`build6`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from shared_control.teleop.masters import Hand6
from shared_control.trial import tick as TT

if TYPE_CHECKING:
    from shared_control.trial.loop import TrialLoop

Array = NDArray[np.float64]


def _hand_arrays(hand: Hand6) -> tuple[Array, Array, Array, Array, float]:
    """The hand's force, torque, anchor position and rotation as float64 arrays (the operator's own
    arrays when they already are), and its rotational stiffness."""
    f64 = np.float64
    return (np.ascontiguousarray(hand.force, dtype=f64).reshape(3), np.ascontiguousarray(hand.torque, dtype=f64).reshape(3),
            np.ascontiguousarray(hand.anchor_p, dtype=f64).reshape(3),
            np.ascontiguousarray(hand.anchor_R, dtype=f64).reshape(3, 3), float(hand.rot_stiffness))


def build6(loop: TrialLoop) -> NDArray[np.void]:
    """The loop record (:data:`~shared_control.trial.tick.LOOP6`): the constants, the setpoint, and
    every block bound to its field (the blocks' methods then work on the same numbers)."""
    st = loop.state
    loop.fill_consts(st[0]["c"])
    st[0]["setpoint"]["T"] = loop.T_start
    for name in ("master", "mapping", "fwd", "bwd", "port_m", "port_s", "guidance"):
        getattr(loop, name).bind(st[name])
    TT.observe6(st[0])
    return st


def run6(loop: TrialLoop, progress) -> tuple[str, str]:
    """The 6-DoF loop: per tick the operator, the world's step, perception, then one compiled call
    (:func:`shared_control.trial.tick.tick6`) for everything else; Python only for what is rare."""
    w, m, op, perc, obs = loop.world, loop.master, loop.operator, loop.perception, loop.obs
    n = loop.signals.n
    st = build6(loop)
    s0 = st[0]
    world = (*w.loop_kernel_args(), w.data.qpos)  # live views
    P = world[6]
    fwd, bwd = loop.channel_args(loop.fwd), loop.channel_args(loop.bwd)
    rows = loop.signals.rows
    # the observation's arrays are views of the loop record, refreshed by tick6 (the operator
    # protocol: copy what you keep)
    obs.p_m, obs.R_master, obs.v_m_s3 = s0["obs_p"], s0["obs_R"], s0["obs_v"]
    obs.omega_rad_s, obs.force_felt3_N, obs.torque_felt_Nm = s0["obs_w"], s0["obs_f"], s0["obs_t"]
    tick6, out6 = TT.tick6, TT.outgoing6
    F_SUCCESS, F_NONFINITE, F_REFUSED = TT.F_SUCCESS, TT.F_NONFINITE, TT.F_REFUSED
    second = int(round(1.0 / loop.tick_s))
    last_vision = perc.last_vision
    last_hand: Hand6 | None = None
    h = _hand_arrays(Hand6(np.zeros(3), np.zeros(3), np.zeros(3), np.eye(3)))
    raw_est = None
    loop.fwd.refill()
    refused = not out6(0, s0, fwd, P)  # the outgoing half of tick 0
    for k in range(n):
        loop.k = k
        obs.tick = k
        loop.video_tick(k)
        hand = op.act(obs)
        if refused:
            w.set_setpoint(s0["setpoint"]["T"], s0["setpoint"]["twist"])  # raises with the reason
        if hand is not last_hand:
            # a new Hand6 of the same arrays and gains (the operator refills its arrays in place): as before
            same = (last_hand is not None and type(hand) is Hand6 and hand[0] is last_hand[0]
                    and hand[1] is last_hand[1] and hand[2] is last_hand[2] and hand[3] is last_hand[3]
                    and hand[4:] == last_hand[4:])
            last_hand = hand
            if not same:
                if (hand.stiffness, hand.damping, hand.rot_damping) != m.hand_gains:
                    m.hold(hand)
                h = _hand_arrays(hand)
        w.step()
        if w.tick >= perc.next_due:  # Perception.tick has something to do (else it returns at once)
            perc.tick(w.tick)
        est = perc.estimate
        if est is not raw_est:  # an estimator output (100 Hz)
            raw_est = est
            loop.take_estimate(k, est)
        fl = tick6(k, st, fwd, bwd, world, rows, *h)
        if perc.last_vision is not last_vision:  # a camera frame on this tick
            last_vision = perc.last_vision
            loop.record_vision(k, last_vision)
        if fl:
            fl = loop.handle_flags(k, fl, out6, fwd, P)
            refused = bool(fl & F_REFUSED)
            if fl & F_NONFINITE:
                return loop.end(k, "failed", f"a non-finite state at tick {k}")
        if progress is not None and k and not k % second:
            progress(k / n)
        if fl & F_SUCCESS:
            return loop.inserted(k)
        if op.done:
            return loop.stopped(k)
    return loop.timed_out()
