"""The 1-DoF (joystick) loop of a trial (run by :class:`~shared_control.trial.loop.TrialLoop`).

Per tick, in Python: the operator, ``World.step``, ``Perception.tick`` when something is due and what
is rare (a changed alignment stiffness among it); everything else is
:func:`shared_control.trial.tick.tick1` on the loop record built by :func:`build1`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from shared_control.trial import tick as TT

if TYPE_CHECKING:
    from shared_control.trial.loop import TrialLoop

#: The loop's "no hand read yet".
_NO_HAND = object()


def build1(loop: TrialLoop) -> NDArray[np.void]:
    """The loop record (:data:`~shared_control.trial.tick.LOOP1`): constants, the alignment's start,
    and every block bound to its field."""
    s, m = loop.scenario, loop.master
    st = loop.state
    r = st[0]
    loop.fill_consts(r["c"])
    r["setpoint"]["T"] = r["T_ref"] = r["T_start"] = loop.T_start
    r["k_set"] = loop.arm_stiffness
    r["x0"], r["k_axial"] = loop.x0, float(s.arm.stiffness[2])
    r["floor"], r["k_nom"] = s.arm.alignment_floor, loop.guidance.config.stiffness
    r["f_guid_max"], r["guided"] = loop.guidance.config.max_force_N, s.guidance.mode != "none"
    r["obs_x"], r["obs_v"], r["obs_f"] = m.position_measured, m.velocity_m_s, m.force_applied_N
    for name in ("fwd", "bwd", "port_m", "port_s", "guidance"):
        getattr(loop, name).bind(st[name])
    m.bind(st["joystick"])
    return st


def run1(loop: TrialLoop, progress) -> tuple[str, str]:
    """The 1-DoF loop (joystick): per tick the operator (the step's coefficients for a hand of new
    gains), the world's step, perception, the estimate taken and recorded at an estimator output,
    :func:`~shared_control.trial.tick.tick1`, and what its flags ask for."""
    w, m, op, perc, obs = loop.world, loop.master, loop.operator, loop.perception, loop.obs
    n = loop.signals.n
    st = build1(loop)
    s0 = st[0]
    world = (*w.loop_kernel_args(), w.data.qpos)
    P = world[6]
    fwd, bwd = loop.channel_args(loop.fwd), loop.channel_args(loop.bwd)
    rows = loop.signals.rows
    tick1, out1 = TT.tick1, TT.outgoing1
    F_SUCCESS, F_NONFINITE, F_REFUSED = TT.F_SUCCESS, TT.F_NONFINITE, TT.F_REFUSED
    second = int(round(1.0 / loop.tick_s))
    last_vision = perc.last_vision
    last_hand: object = _NO_HAND  # never an operator's answer: the first hand is always read
    h_f = h_a = h_k = h_b = 0.0
    raw_est = None
    loop.fwd.refill()
    refused = not out1(0, s0, fwd, P)  # the outgoing half of tick 0
    for k in range(n):
        loop.k = k
        obs.tick = k
        obs.x_m, obs.v_m_s, obs.force_felt_N = float(s0["obs_x"]), float(s0["obs_v"]), float(s0["obs_f"])
        loop.video_tick(k)
        hand = op.act(obs)
        if refused:
            w.set_setpoint(s0["setpoint"]["T"], s0["setpoint"]["twist"])  # raises with the reason
        if hand is not last_hand:
            last_hand = hand
            h_f, h_a, h_k, h_b = hand.force, hand.anchor, hand.stiffness, hand.damping
            m.hold(hand)
        w.step()
        if w.tick >= perc.next_due:  # Perception.tick has something to do (else it returns at once)
            perc.tick(w.tick)
        est = perc.estimate
        if est is not raw_est:  # an estimator output (100 Hz)
            raw_est = est
            loop.take_estimate(k, est)
        fl = tick1(k, st, fwd, bwd, world, rows, h_f, h_a, h_k, h_b)
        if perc.last_vision is not last_vision:  # a camera frame on this tick
            last_vision = perc.last_vision
            loop.record_vision(k, last_vision)
        if fl:
            fl = loop.handle_flags(k, fl, out1, fwd, P)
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
