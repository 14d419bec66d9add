"""Passivity under delay: the time-domain passivity approach and wave variables.

Time-domain passivity (impedance causality: the network outputs a force ``F`` onto a device that
moves with velocity ``v``). At each port the observer sorts the sampled power into what flows in and
what flows out (Hannaford & Ryu 2002, IEEE T-RA 18(1); the sign-split form of Ryu, Artigas &
Preusche 2010, Mechatronics 20(7), "A passive bilateral control scheme for a teleoperator with
time-varying communication delay")::

    P(k) = F(k) v(k)          power the network delivers to the device
    E_in(k)  = T sum max(-P, 0)     energy into the network at this port (sent to the other side)
    E_out(k) = T sum max( P, 0)     energy out of the network at this port

The network (channel plus coupling) is passive if, at each port, ``E_out(k) <= E_in_other(k - D)``:
the energy released on one side never exceeds what the other side has put in, as far as it has been
told over the delayed channel (the energy totals travel with the packets). The controller dissipates
the excess with a series damper ``F' = F - alpha v``, ``alpha = (P T - budget) / (T v^2)``, whose
closed form is ``F' = F budget / (P T)``: a force of the same sign and smaller size, never a jump.
For a one-port (a virtual wall, no delay) the budget is the port's own input energy (the PO/PC of
Hannaford & Ryu 2002).

Wave variables (Niemeyer & Slotine 1991, IEEE JOE 16(1); 2004, IJRR 23(9)), wave impedance ``b``::

    u = (F + b xdot) / sqrt(2 b)  (forward),  v = (F - b xdot) / sqrt(2 b)  (return)

The master sends ``u_m = sqrt(2b) xdot_m + v_m`` and feels ``F_m = b xdot_m + sqrt(2b) v_m``; the
slave turns ``u_s`` into a velocity command ``xdot_sd = (sqrt(2b) u_s - F_s) / b`` for its PD
controller (the loop through ``F_s`` is solved in closed form) and returns
``v_s = (F_s - b xdot_sd) / sqrt(2b)``. The channel then stores ``(u^2 - v^2)/2`` and is passive for
any constant delay. Position drift appears because the slave integrates a velocity command.
"""

from __future__ import annotations

import math

from shared_control.errors import InputError
from shared_control.record import RecordBlock
from shared_control.teleop import _kernels as K

PASSIVITY_METHODS = ("none", "tdpa", "wave")


class EnergyPort(RecordBlock):
    """Passivity observer and controller at one port (impedance causality), energies in J.

    The controller decides on the predicted work ``F v T``. Given the displacement the device
    really made over the last tick (``displacement_m``), the observer replaces the prediction by
    the exact work of the held force, ``F(k-1) (x(k) - x(k-1))`` (the position-based observer of Ryu,
    Kwon & Hannaford 2004), so no sampling bias accumulates in the books. The books are one record
    (``PORT`` of :mod:`shared_control.teleop._kernels`), run by compiled steps.
    """

    DTYPE = K.PORT

    def __init__(self, tick_s: float) -> None:
        if not tick_s > 0:
            raise InputError(f"tick_s: expected a number > 0, got {tick_s!r}")
        self.tick_s = float(tick_s)
        self._new_record()
        self.rec["tick"] = self.tick_s

    energy_in_J = property(lambda self: float(self.rec["E_in"]), doc="Energy into the network at this port [J].")
    energy_out_J = property(lambda self: float(self.rec["E_out"]), doc="Energy out of the network at this port [J].")
    dissipated_J = property(lambda self: float(self.rec["dissipated"]), doc="Energy the controller dissipated [J].")
    active = property(lambda self: bool(self.rec["active"]), doc="The controller acted on the last tick.")

    def correct(self, displacement_m: float) -> None:
        """Replace the last tick's predicted work by the exact one, ``F(k-1) * displacement_m``
        (for a force set by :meth:`control`)."""
        K.port_correct_work(self.rec, float(self.rec["last_f"]) * displacement_m)

    def correct_work(self, work_J: float) -> None:
        """Replace the last tick's predicted work by ``work_J``, the work the network really did on
        the device (e.g. ``F(k-1) . (p(k) - p(k-1))`` for a force vector set through :meth:`scale`)."""
        K.port_correct_work(self.rec, float(work_J))

    def scale(self, power_W: float, budget_in_J: float) -> float:
        """Factor in [0, 1] for this tick's output (force or wrench) given the power it would deliver.

        ``power_W`` is ``F . v`` (any dimension), ``budget_in_J`` the energy the other side has put in.
        The closed form of the series damper: ``F' = F budget / (P T)`` when ``P T`` exceeds it.
        """
        return K.port_scale(self.rec, float(power_W), float(budget_in_J))

    def control(self, force: float, velocity: float, budget_in_J: float) -> float:
        """The force to apply this tick, given the energy the other side has put in (``budget_in_J``)."""
        f = force * K.port_scale(self.rec, float(force * velocity), float(budget_in_J))
        self.rec["last_f"] = f
        return f

    def observe_input(self, power_in_W: float) -> None:
        """Count power flowing *into* the network at a port that has no controller (e.g. the slave
        side of a position-force loop): only the positive part is added to ``energy_in_J``."""
        K.port_observe_input(self.rec, float(power_in_W))


class WaveMaster:
    """Master end of a wave-variable channel (impedance ``b`` [N s/m])."""

    __slots__ = ("b", "_r", "energy_J", "tick_s")

    def __init__(self, b: float, tick_s: float) -> None:
        if not (b > 0 and math.isfinite(b)):
            raise InputError(f"wave_impedance: expected a finite number > 0, got {b!r}")
        self.b, self._r, self.tick_s = float(b), math.sqrt(2.0 * b), float(tick_s)
        self.energy_J = 0.0  #: net energy sent into the channel at this end

    def step(self, v_master: float, v_wave_in: float) -> tuple[float, float]:
        """``(force on the master, u_wave_out)`` from the master's velocity and the returning wave."""
        F = self.b * v_master + self._r * v_wave_in
        u = self._r * v_master + v_wave_in
        self.energy_J += 0.5 * (u * u - v_wave_in * v_wave_in) * self.tick_s
        return -F, u


class WaveSlave:
    """Slave end: wave in, PD tracking of the integrated velocity command, wave back."""

    __slots__ = ("b", "_r", "kp", "kd", "tick_s", "x_desired", "energy_J")

    def __init__(self, b: float, kp: float, kd: float, tick_s: float, x0: float = 0.0) -> None:
        if not (b > 0 and math.isfinite(b)):
            raise InputError(f"wave_impedance: expected a finite number > 0, got {b!r}")
        self.b, self._r, self.kp, self.kd, self.tick_s = float(b), math.sqrt(2.0 * b), float(kp), float(kd), float(tick_s)
        self.x_desired = float(x0)
        self.energy_J = 0.0  #: net energy taken out of the channel at this end

    def step(self, x_s: float, v_s: float, u_wave_in: float) -> tuple[float, float]:
        """``(force on the slave, v_wave_out)``; integrates the velocity command into ``x_desired``."""
        b, kd = self.b, self.kd
        e = self.x_desired - x_s
        F = (kd * (self._r * u_wave_in / b - v_s) + self.kp * e) / (1.0 + kd / b)
        xd_dot = (self._r * u_wave_in - F) / b
        v = (F - b * xd_dot) / self._r
        self.x_desired += xd_dot * self.tick_s
        self.energy_J += 0.5 * (u_wave_in * u_wave_in - v * v) * self.tick_s
        return F, v
