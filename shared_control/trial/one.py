"""The joystick's side of a trial's loop (:class:`Side1`, run by :class:`~shared_control.trial.loop.TrialLoop`).

The loop record's 1-DoF fields (the alignment's start among them), the operator's observation, and
the hand handed to the compiled tick :func:`shared_control.trial.tick.tick1` (through the
operator's record).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shared_control.trial import tick as TT

if TYPE_CHECKING:
    from shared_control.trial.loop import TrialLoop


class Side1:
    """The joystick's side of the loop: the loop record (the alignment's start among it), the
    operator's observation, and the hand of :func:`~shared_control.trial.tick.tick1`."""

    tick = staticmethod(TT.tick1)
    run = staticmethod(TT.run1)
    outgoing = staticmethod(TT.outgoing1)

    def __init__(self, loop: TrialLoop) -> None:
        s, m = loop.scenario, loop.master
        st = loop.state
        r = st[0]
        r["T_ref"] = r["T_start"] = loop.T_start
        r["k_set"] = loop.arm_stiffness
        r["x0"], r["k_axial"] = loop.x0, float(s.arm.stiffness[2])
        r["floor"], r["k_nom"] = s.arm.alignment_floor, loop.guidance.config.stiffness
        r["f_guid_max"], r["guided"] = loop.guidance.config.max_force_N, s.guidance.mode != "none"
        m.bind(st["joystick"])
        self.master = m
        #: the operator's record the compiled tick reads the hand from; None when it is the operator's own
        self._op = None if loop.record_operator else loop.op_state[0]

    def observe(self, obs) -> None:
        """The joystick's encoder, velocity and motor force for the operator (scalars)."""
        m = self.master
        obs.x_m, obs.v_m_s, obs.force_felt_N = m.position_measured, m.velocity_m_s, m.force_applied_N

    def hand_args(self, hand) -> None:
        """A new hand: the joystick takes its gains' step coefficients, and its fields go into the
        operator's record unless they are already its own (``compiled_record``)."""
        self.master.hold(hand)
        r = self._op
        if r is not None:
            r["hand_f1"], r["hand_a1"], r["arm_k"], r["arm_b"] = hand.force, hand.anchor, hand.stiffness, hand.damping
