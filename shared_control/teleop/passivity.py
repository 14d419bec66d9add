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

The two-port time-domain passivity network (TDPN; Ryu, Kwon & Hannaford 2004, IEEE T-RA 20(1),
"Stable teleoperation with time-domain passivity control"; Artigas, Ryu, Preusche & Hirzinger 2011,
IROS, "Network representation and passivity of delayed teleoperation systems"). The network is the
channel with its scales between two ports, both counted in master units:

- the master port ``(F_m, v_m)``: the motor's wrench on the handle and its twist (impedance
  causality: the network outputs the force), ``P_m = F_m . v_m + tau_m . w_m``;
- the slave port ``(F_s, v_d)``: the setpoint the slave's impedance controller tracks and the wrench
  the slave sends back (the wrist sensor's reading; admittance causality: the network outputs the
  setpoint's motion), ``P_s = -(s_f / s_p) F_s . v_d - s_t tau_s . w_d``. Without delay the two sum to
  zero: a lossless scaled link (the arm, its controller and the board are the slave's termination,
  the master device and the hand the master's).

Each port's input energy travels to the other side in the packets, and each port has its controller:
``E_out_m(k) <= E_in_s(k - D)`` and ``E_out_s(k) <= E_in_m(k - D)``, so the network's output never
exceeds its input. The master's controller scales the wrench (:meth:`EnergyPort.scale_exact`: on the
exact work the scaled wrench does over the master's next step, so the books hold without the
prediction's leak); the slave's (:class:`SlavePort6`) scales the setpoint's received increment, the
admittance form of the controller, and leaves the setpoint behind the received one: a drift. Position-
drift compensation (after Chawda & O'Malley 2015, IEEE/ASME T-Mech 20(1), "Position synchronization in
bilateral teleoperation under time-varying communication delays"): each tick the setpoint also moves
``gamma = T / drift_time_s`` of the drift toward the received one, paid from what the budget has left
after the received increment, so compensation never makes the port active.

The energy exchange (``[coupling] tdpn_exchange``, ``tdpn_reserve_J``, ``tdpn_slave_reserve_J``,
``tdpn_harvest_Ns_per_m``, ``tdpn_tank_J``, ``tdpn_toward``; off by default). A port's books bound its output by the other side's
grant, and in a press at 850 ms round trip that grant is nearly empty when it is needed: the master's
input before the force returns is what the hand did against a force that was not yet there, and at
rest the sensors' noise ratchets both ports (the handle's upward steps need a budget and are scaled,
its downward ones are free; the setpoint's withdrawals are free and its advances need a budget), so the
master's force and the slave's press both decay. Three remedies, each keeping the network passive:
each port gives back to the other the part of its grant above a reserve it keeps
(``give_back``), or keeps its own input in a local tank and sends what is above the reserve (``tank``;
:func:`~shared_control.teleop._kernels.port_give_back`; the tanks of Franken et al. 2011, IEEE T-RO
27(4)), so energy the slave did not use pays the master's force and a port's noise pays itself back; the master refills its tank by a
damping ``b_h (1 - A / E_t)`` while the energy it may spend ``A`` is below ``E_t``
(:func:`~shared_control.teleop._kernels.port_harvest`, after the same paper), the only new energy the
network gets from the hand in free motion; the slave steps toward the received setpoint as one step
(``tdpn_toward``), so the master's jiggle does not withdraw it from the wall.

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

PASSIVITY_METHODS = ("none", "tdpa", "tdpn", "wave")


#: The TDPN's energy exchanges (``[coupling] tdpn_exchange``; the record's ``give`` is the index).
EXCHANGES = ("none", "give_back", "tank")


def _exchange_checked(mode, reserve_J, harvest, tank_J) -> float:
    if mode not in EXCHANGES:
        raise InputError(f"tdpn_exchange: {mode!r}; allowed: {', '.join(EXCHANGES)}")
    for name, v in (("tdpn_reserve_J", reserve_J), ("tdpn_harvest_Ns_per_m", harvest), ("tdpn_tank_J", tank_J)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise InputError(f"{name}: expected a finite number >= 0, got {v!r}")
    return float(EXCHANGES.index(mode))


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

    def exchange(self, mode: str, reserve_J: float, harvest_Ns_per_m: float = 0.0, tank_J: float = 0.0) -> None:
        """The TDPN's energy exchange ``mode`` (:data:`EXCHANGES`;
        :func:`~shared_control.teleop._kernels.port_give_back`, :func:`~shared_control.teleop._kernels.port_harvest`):
        give back (or, with local tanks, send) what is above ``reserve_J`` [J] to the other port, and
        (master port) refill to ``tank_J`` [J] with a damping of up to ``harvest_Ns_per_m`` [N s/m]."""
        give = _exchange_checked(mode, reserve_J, harvest_Ns_per_m, tank_J)
        self.rec["give"], self.rec["reserve"] = give, float(reserve_J)
        self.rec["harvest_b"], self.rec["harvest_J"] = float(harvest_Ns_per_m), float(tank_J)

    returned_J = property(lambda self: float(self.rec["returned"]), doc="Energy given back to the other port [J].")

    def give_back(self, received_J: float) -> None:
        """Give back (send) what is above the reserve (:func:`~shared_control.teleop._kernels.port_give_back`),
        ``received_J`` what the other side's packet carries; call after this tick's output is booked."""
        K.port_give_back(self.rec, float(received_J))

    def budget(self, received_J: float) -> float:
        """The budget this port's output is bounded by (:func:`~shared_control.teleop._kernels.port_budget`) [J]."""
        return float(K.port_budget(self.rec, float(received_J)))

    def sent_J(self) -> float:
        """What this port's packet carries to the other side (:func:`~shared_control.teleop._kernels.port_sent`) [J]."""
        return float(K.port_sent(self.rec))

    def harvest_damping(self, budget_in_J: float) -> float:
        """The tank's refill damping [N s/m] for this tick (:func:`~shared_control.teleop._kernels.port_harvest`)."""
        return float(K.port_harvest(self.rec, float(budget_in_J)))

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
        The closed form of the series damper: ``F' = F budget / (P T)`` when ``P T`` exceeds it (the exact
        work's scale of :meth:`scale_exact` with ``W(s) = P T s``).
        """
        return K.port_scale_exact(self.rec, float(power_W) * float(self.rec["tick"]), 0.0, float(budget_in_J))

    def scale_exact(self, a: float, b: float, budget_in_J: float) -> float:
        """Factor in [0, 1] for this tick's output whose exact work over the tick is ``W(s) = a s + b s^2``
        (``b >= 0``; e.g. :func:`~shared_control.teleop._kernels.master6_work_terms`): 1 if ``W(1)`` is
        within the budget, else the largest ``s`` with ``W(s) <= max(budget - E_out, 0)``."""
        if not (b >= 0 and math.isfinite(a) and math.isfinite(b)):
            raise InputError(f"scale_exact: expected finite a and b >= 0, got a={a!r}, b={b!r}")
        return K.port_scale_exact(self.rec, float(a), float(b), float(budget_in_J))

    def control(self, force: float, velocity: float, budget_in_J: float) -> float:
        """The force to apply this tick, given the energy the other side has put in (``budget_in_J``)."""
        f = force * self.scale(force * velocity, budget_in_J)
        self.rec["last_f"] = f
        return f

    def observe_input(self, power_in_W: float) -> None:
        """Count power flowing *into* the network at a port that has no controller (e.g. the slave
        side of a position-force loop): only the positive part is added to ``energy_in_J``."""
        K.port_observe_input(self.rec, float(power_in_W))


class SlavePort6(RecordBlock):
    """The TDPN's slave port on a 6-DoF setpoint (module docstring), books in J (master units).

    ``force_energy_scale`` is ``s_f / s_p``, ``torque_energy_scale`` the torque scale ``s_t`` (the mapping
    turns rotations 1:1), ``drift_time_s`` the drift compensation's time constant. The state is one record
    (``SLAVE6`` of :mod:`shared_control.teleop._kernels`), run by the compiled step the trial's tick calls.
    """

    DTYPE = K.SLAVE6

    def __init__(self, tick_s: float, force_energy_scale: float, torque_energy_scale: float,
                 drift_time_s: float) -> None:
        for name, v in (("tick_s", tick_s), ("force_energy_scale", force_energy_scale), ("drift_time_s", drift_time_s)):
            if not (v > 0 and math.isfinite(v)):
                raise InputError(f"{name}: expected a finite number > 0, got {v!r}")
        if not (torque_energy_scale >= 0 and math.isfinite(torque_energy_scale)):
            raise InputError(f"torque_energy_scale: expected a finite number >= 0, got {torque_energy_scale!r}")
        self._new_record()
        self.rec["kf"], self.rec["kt"] = float(force_energy_scale), float(torque_energy_scale)
        self.rec["gamma"] = min(1.0, float(tick_s) / float(drift_time_s))

    energy_in_J = property(lambda self: float(self.rec["E_in"]), doc="Energy into the network at this port [J].")
    energy_out_J = property(lambda self: float(self.rec["E_out"]), doc="Energy out of the network at this port [J].")
    dissipated_J = property(lambda self: float(self.rec["dissipated"]), doc="Energy the controller dissipated [J].")
    active = property(lambda self: bool(self.rec["active"]), doc="The controller scaled the last increment.")
    returned_J = property(lambda self: float(self.rec["returned"]), doc="Energy given back to the master port [J].")

    def exchange(self, mode: str, reserve_J: float, toward: bool = False) -> None:
        """The energy exchange ``mode`` (:data:`EXCHANGES`) with the master port, keeping ``reserve_J`` [J]
        (:func:`~shared_control.teleop._kernels.port_give_back`); with ``toward``, step toward the received
        setpoint as one (:func:`~shared_control.teleop._kernels.slave6_step`)."""
        give = _exchange_checked(mode, reserve_J, 0.0, 0.0)
        if not isinstance(toward, bool):
            raise InputError(f"tdpn_toward: expected true or false, got {toward!r}")
        self.rec["give"], self.rec["reserve"] = give, float(reserve_J)
        self.rec["toward"] = float(toward)
    drift_m = property(lambda self: self.rec["drift"].copy(), doc="Received less loaded setpoint position (3,) [m].")
    position_m = property(lambda self: self.rec["p_u"].copy(), doc="The setpoint position to load (3,) [m].")
    rotation = property(lambda self: self.rec["R_u"].copy(), doc="The setpoint rotation to load (3, 3).")

    def step(self, p_received, R_received, force_N, torque_Nm, budget_in_J: float) -> float:
        """The setpoint to load for the received one (world frame), given the slave's reading sent back
        and the master port's input energy received; returns the increment's factor in [0, 1]."""
        import numpy as np

        p = np.ascontiguousarray(p_received, dtype=float).reshape(3)
        R = np.ascontiguousarray(R_received, dtype=float).reshape(3, 3)
        f = np.ascontiguousarray(force_N, dtype=float).reshape(3)
        t = np.ascontiguousarray(torque_Nm, dtype=float).reshape(3)
        return float(K.slave6_step(self.rec, p, R, f, t, float(budget_in_J)))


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
