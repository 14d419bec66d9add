"""The 6-DoF master's side of a trial's loop (:class:`Side6`, run by :class:`~shared_control.trial.loop.TrialLoop`).

The loop record's 6-DoF fields, the operator's observation as views of its master's record, and the hand handed to
the compiled tick :func:`shared_control.trial.tick.tick6` (through the operator's record).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shared_control.teleop.masters import Hand6
from shared_control.trial import tick as TT

if TYPE_CHECKING:
    from shared_control.trial.loop import TrialLoop


class Side6:
    """The 6-DoF master's side of the loop: the loop record, the operator's observation as views of
    the master's record in it (encoders, twist, motor wrench), and the hand of :func:`~shared_control.trial.tick.tick6`."""

    tick = staticmethod(TT.tick6)
    run = staticmethod(TT.run6)
    outgoing = staticmethod(TT.outgoing6)
    observe = None  # the observation's arrays are views of the master's record, stepped by tick6

    def __init__(self, loop: TrialLoop) -> None:
        st = loop.state
        loop.master.bind(st["master"])
        loop.mapping.bind(st["mapping"])
        m, obs = st[0]["master"], loop.obs  # (the operator protocol: copy what you keep)
        obs.p_m, obs.R_master, obs.v_m_s3 = m["p_meas"], m["R_meas"], m["v"]
        obs.omega_rad_s, obs.force_felt3_N, obs.torque_felt_Nm = m["w"], m["f"], m["t"]
        self.master = loop.master
        #: the operator's record the compiled tick reads the hand from; None when it is the operator's own
        self._op = None if loop.record_operator else loop.op_state[0]

    def hand_args(self, hand: Hand6) -> None:
        """A new hand: the master takes its gains (with their step coefficients) when they change, and
        its wrench, anchor and rotational stiffness go into the operator's record unless they are
        already its own (``compiled_record``)."""
        if (hand.stiffness, hand.damping, hand.rot_damping) != self.master.hand_gains:
            self.master.hold(hand)
        r = self._op
        if r is not None:
            r["hf"], r["ht"], r["anchor"], r["R_int"] = hand.force, hand.torque, hand.anchor_p, hand.anchor_R
            r["arm_kr"] = hand.rot_stiffness
