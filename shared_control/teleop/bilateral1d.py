"""The 1-DoF bilateral loop at the haptic rate: master, channel both ways, coupling, passivity, slave.

This is the loop that :mod:`shared_control.analysis` linearises, simulated tick by tick with the
same blocks the full simulator uses (:mod:`masters`, :mod:`channel`, :mod:`coupling`,
:mod:`passivity`). The slave here is a 1-DoF mass-damper pressing on a spring environment
(:class:`Slave1Dof`): the reference model the analysis is checked against, and the stand-in for the
MuJoCo slave where the world is not needed.

One tick ``k`` (integer; time ``k T``)::

    master state -> channel m->s (push k) ; slave pulls its newest master sample
    slave force (coupling, passivity) ; slave state -> channel s->m ; master pulls, master force
    both forces held over [k T, (k+1) T]; devices propagated exactly (hand and contact included)

With TDPA both ports keep their books with the exact work of the held force over each tick
(:meth:`EnergyPort.correct`), in slave units (position and force scaled alike, so the scaled
network is what is kept passive).

Controllers use the sampled velocity of each device (the true one when the encoder resolution is 0,
else the backward difference of encoder readings).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shared_control.errors import InputError, SimulationError
from shared_control.teleop._axis import ExactAxis
from shared_control.teleop.channel import Channel, ChannelConfig
from shared_control.teleop.coupling import PositionForce, PositionPosition
from shared_control.teleop.masters import Hand, Joystick1Dof
from shared_control.teleop.passivity import EnergyPort, WaveMaster, WaveSlave


@dataclass(frozen=True)
class Slave1DofParams:
    """A 1-DoF slave: mass [kg], damping [N s/m]; environment spring [N/m] and damper [N s/m] whose
    surface is at ``wall_m``; ``unilateral`` contact (pushes only) or a bilateral (linear) spring."""

    mass_kg: float = 1.0
    damping_Ns_per_m: float = 2.0
    env_stiffness_N_per_m: float = 1e4
    env_damping_Ns_per_m: float = 0.0
    wall_m: float = 0.0
    unilateral: bool = True


class Slave1Dof:
    """The 1-DoF slave with its environment in the plant (exact per tick, contact state per tick)."""

    def __init__(self, params: Slave1DofParams, tick_s: float, x0_m: float = 0.0) -> None:
        self.params = params
        self._axis = ExactAxis(params.mass_kg, tick_s)
        self.position_m = float(x0_m)
        self.velocity_m_s = 0.0

    @property
    def contact(self) -> bool:
        return (not self.params.unilateral) or self.position_m > self.params.wall_m

    @property
    def env_force_N(self) -> float:
        """Force of the slave on the environment along +x [N] (>= 0 for a unilateral contact)."""
        p = self.params
        if not self.contact:
            return 0.0
        f = p.env_stiffness_N_per_m * (self.position_m - p.wall_m) + p.env_damping_Ns_per_m * self.velocity_m_s
        return max(f, 0.0) if p.unilateral else f

    def step(self, force_N: float) -> None:
        p = self.params
        k, b = (p.env_stiffness_N_per_m, p.env_damping_Ns_per_m) if self.contact else (0.0, 0.0)
        self.position_m, self.velocity_m_s, _ = self._axis.step(
            self.position_m, self.velocity_m_s, force_N, k, p.damping_Ns_per_m + b, p.wall_m
        )


@dataclass(frozen=True)
class LoopConfig:
    """The loop's coupling and channel. ``architecture``: ``position_position``, ``position_force``
    or ``wave``; ``passivity``: ``none`` or ``tdpa``. Scales map master [m] to slave [m] and slave
    force [N] to master force [N]."""

    architecture: str = "position_position"
    kp: float = 2000.0
    kd: float = 5.0
    force_gain: float = 1.0
    wave_impedance: float = 20.0
    passivity: str = "none"
    position_scale: float = 1.0
    force_scale: float = 1.0
    forward: ChannelConfig = ChannelConfig()
    backward: ChannelConfig = ChannelConfig()


def simulate(
    master: Joystick1Dof,
    slave: Slave1Dof,
    config: LoopConfig,
    hand: Callable[[int], Hand] | Hand,
    n_ticks: int,
    rng: np.random.Generator,
) -> dict[str, NDArray[np.float64]]:
    """Run ``n_ticks`` of the loop; returns the record (arrays of length ``n_ticks``, SI).

    Keys: ``t``, ``x_m``, ``x_s``, ``f_master`` (motor force applied), ``f_hand`` (hand on handle),
    ``f_env`` (slave on environment), ``e_in_m``, ``e_out_m``, ``e_in_s``, ``e_out_s`` (TDPA
    energies), ``wave_e_m``, ``wave_e_s`` and ``x_sd`` (wave variables).
    """
    T = master.tick_s
    if abs(slave._axis.tick_s - T) > 1e-15:
        raise InputError(f"slave tick {slave._axis.tick_s!r} s differs from the master tick {T!r} s")
    arch = config.architecture
    law: PositionPosition | PositionForce | None = None
    if arch == "position_position":
        law = PositionPosition(config.kp, config.kd, config.force_gain)
    elif arch == "position_force":
        law = PositionForce(config.kp, config.kd, config.force_gain)
    elif arch != "wave":
        raise InputError(f"architecture: unknown {arch!r}; allowed: position_position, position_force, wave")
    if config.passivity not in ("none", "tdpa"):
        raise InputError(f"passivity: unknown {config.passivity!r}; allowed: none, tdpa (wave is an architecture)")
    tdpa = config.passivity == "tdpa"
    sp, sf = config.position_scale, config.force_scale
    g_fwd, g_bwd = rng.spawn(2)
    fwd = Channel(config.forward, T, 3, g_fwd, np.array([sp * master.position_m, 0.0, 0.0]))
    bwd = Channel(config.backward, T, 4, g_bwd, np.array([slave.position_m, 0.0, 0.0, 0.0]))
    port_m, port_s = EnergyPort(T), EnergyPort(T)
    if arch == "wave":
        wm = WaveMaster(config.wave_impedance, T)
        ws = WaveSlave(config.wave_impedance, config.kp, config.kd, T, slave.position_m)
    hand_fn = hand if callable(hand) else (lambda k, h=hand: h)
    use_enc = master.params.encoder_m > 0.0
    rec = {k: np.zeros(n_ticks) for k in ("x_m", "x_s", "f_master", "f_hand", "f_env", "e_in_m", "e_out_m",
                                           "e_in_s", "e_out_s", "wave_e_m", "wave_e_s", "x_sd")}
    x_prev = master.position_measured
    xm_last, xs_last = sp * x_prev, slave.position_m
    fm_vec = np.zeros(3)
    fs_vec = np.zeros(4)
    for k in range(n_ticks):
        xm_meas = master.position_measured
        vm = (xm_meas - x_prev) / T if use_enc else master.velocity_m_s
        x_prev = xm_meas
        xm, vm_s = sp * xm_meas, sp * vm
        xs, vs = slave.position_m, slave.velocity_m_s
        f_env = slave.env_force_N
        if arch == "wave":
            # master side: needs the returning wave first (pulled), sends u
            v_in = bwd.pull(k)[0] if k else 0.0
            fm, u = wm.step(vm_s, v_in)
            fm_vec[0] = u
            fwd.push(k, fm_vec)
            fs, v_out = ws.step(xs, vs, fwd.pull(k)[0])
            fs_vec[0] = v_out
            fs_vec[2] = f_env
            bwd.push(k, fs_vec)
            f_master = sf * fm / sp if sp else 0.0
        else:
            assert law is not None  # not wave: one of the two laws above
            fm_vec[0], fm_vec[1], fm_vec[2] = xm, vm_s, port_m.energy_in_J
            fwd.push(k, fm_vec)
            m_rem = fwd.pull(k)
            fs = law.slave_force(xs, vs, m_rem[0], m_rem[1])
            if tdpa:
                if k:
                    port_s.correct(xs - xs_last)
                    port_m.correct(xm - xm_last)
                xs_last, xm_last = xs, xm
                fs = port_s.control(fs, vs, m_rem[2])
            fs_vec[0], fs_vec[1], fs_vec[2], fs_vec[3] = xs, vs, f_env, port_s.energy_in_J
            bwd.push(k, fs_vec)
            s_rem = bwd.pull(k)
            fm = law.master_force(xm, vm_s, s_rem[0], s_rem[1], s_rem[2])
            # the coupling force acts on the master in slave units; scale it to the master's
            if tdpa:
                fm = port_m.control(fm, vm_s, s_rem[3])
            f_master = sf * fm
        h = hand_fn(k)
        master.step(f_master, h)
        slave.step(fs)
        rec["x_m"][k] = master.position_m
        rec["x_s"][k] = slave.position_m
        rec["f_master"][k] = master.force_applied_N
        rec["f_hand"][k] = master.hand_force_N
        rec["f_env"][k] = f_env
        rec["e_in_m"][k], rec["e_out_m"][k] = port_m.energy_in_J, port_m.energy_out_J
        rec["e_in_s"][k], rec["e_out_s"][k] = port_s.energy_in_J, port_s.energy_out_J
        if arch == "wave":
            rec["wave_e_m"][k], rec["wave_e_s"][k], rec["x_sd"][k] = wm.energy_J, ws.energy_J, ws.x_desired
        if not math.isfinite(master.position_m + slave.position_m) or abs(slave.position_m) > 1e3:
            raise SimulationError(f"bilateral loop diverged at tick {k} (x_m={master.position_m!r}, x_s={slave.position_m!r})")
    rec["t"] = np.arange(n_ticks, dtype=np.float64) * T
    return rec


def growth_ratio(x: NDArray[np.float64], window: int) -> float:
    """Ratio of the oscillation (peak-to-peak about the mean) in the last ``window`` samples to the
    window before: > 1 grows (unstable), < 1 decays. Used to call a simulation stable or not."""
    a = x[-2 * window:-window]
    b = x[-window:]
    pa = float(np.ptp(a))
    pb = float(np.ptp(b))
    return pb / pa if pa > 0 else (math.inf if pb > 0 else 0.0)
