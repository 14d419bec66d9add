"""The scenario's 1-DoF loop simulated tick by tick, to check the analysis against.

The same loop :mod:`shared_control.analysis.loop` linearises, run with
:func:`shared_control.teleop.bilateral1d.simulate` (exact sampled-data devices, the channel's ring
buffer, the couplings and passivity controllers) against the 1-DoF slave model:

- without passivity control: the environment is a bilateral (linear) spring, the master released
  at 1 cm/s, the hand holding; 6 s, and the loop is called unstable if the peak-to-peak of the
  slave's position grows from one 1.5 s window to the next (:func:`growth_ratio` > 1);
- with TDPA or wave variables: the hand moves the master 20 mm into a unilateral wall 10 mm away
  over 2 s, holds, comes back over 2 s and rests (16 s); the verdict is "stable" if the positions
  stay within 5 cm and settle, and the position drift ``x_m - x_s`` at the end (free space, hand at
  rest) is reported;
- a virtual wall: the master released into ``F = -K x(k - d)`` at 1 cm/s, 6 s.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shared_control.errors import SimulationError
from shared_control.scenario import TeleopScenario
from shared_control.teleop.bilateral1d import LoopConfig, Slave1Dof, Slave1DofParams, growth_ratio, simulate
from shared_control.teleop.masters import Joystick1Dof, JoystickParams, hold


def _master(sc: TeleopScenario, v0_m_s: float = 0.0) -> Joystick1Dof:
    return Joystick1Dof(JoystickParams(sc.master.mass_kg, sc.master.damping_Ns_per_m), sc.master.tick_s,
                        v0_m_s=v0_m_s)


def simulate_scenario(sc: TeleopScenario, seed: int = 0) -> dict[str, Any]:
    """``{"simulated": "stable" | "unstable", "growth_ratio": ..., "drift_m": ...}`` for the scenario."""
    T = sc.master.tick_s
    c = sc.coupling
    if c.architecture == "virtual_wall":
        dev = _master(sc, v0_m_s=0.01)
        d = c.computation_delay_ticks
        past = [0.0] * (d + 1)
        n = int(round(6.0 / T))
        xs = np.empty(n)
        x_prev = 0.0
        for k in range(n):
            past.append(dev.position_measured)
            v_bd = (past[-1] - x_prev) / T
            x_prev = past[-1]
            dev.step(-c.kp_N_per_m * past[-1 - d] - c.kd_Ns_per_m * v_bd)
            xs[k] = dev.position_m
            if abs(dev.position_m) > 1.0:
                return {"simulated": "unstable", "growth_ratio": float("inf")}
        g = growth_ratio(xs, n // 4)
        return {"simulated": "unstable" if g > 1.0 else "stable", "growth_ratio": g}
    cfg = LoopConfig(c.architecture, c.kp_N_per_m, c.kd_Ns_per_m, c.force_gain, c.wave_impedance_Ns_per_m,
                     c.passivity, c.position_scale, c.force_scale, sc.forward, sc.backward)
    env = sc.environment
    hk, hb = sc.hand.stiffness_N_per_m, sc.hand.damping_Ns_per_m
    rng = np.random.default_rng(seed)
    if c.passivity == "none" and c.architecture != "wave":
        m = _master(sc, v0_m_s=0.01)
        s = Slave1Dof(Slave1DofParams(sc.slave.mass_kg, sc.slave.damping_Ns_per_m, env.stiffness_N_per_m,
                                      env.damping_Ns_per_m, 0.0, unilateral=False), T)
        n = int(round(6.0 / T))
        try:
            r = simulate(m, s, cfg, hold(0.0, hk, hb), n, rng)
        except SimulationError:
            return {"simulated": "unstable", "growth_ratio": float("inf")}
        g = growth_ratio(r["x_s"], n // 4)
        return {"simulated": "unstable" if g > 1.0 else "stable", "growth_ratio": g}

    def script(k: int):
        t = k * T
        a = 0.02 * min(t / 2.0, 1.0) if t < 8.0 else 0.02 * max(1.0 - (t - 8.0) / 2.0, 0.0)
        return hold(a, hk, hb)

    m = _master(sc)
    s = Slave1Dof(Slave1DofParams(sc.slave.mass_kg, sc.slave.damping_Ns_per_m, env.stiffness_N_per_m,
                                  env.damping_Ns_per_m, 0.010, unilateral=True), T)
    n = int(round(16.0 / T))
    try:
        r = simulate(m, s, cfg, script, n, rng)
    except SimulationError:
        return {"simulated": "unstable", "growth_ratio": float("inf")}
    w = n // 8
    bounded = max(np.abs(r["x_m"]).max(), np.abs(r["x_s"]).max()) < 0.05
    settling = np.ptp(r["x_s"][-w:]) <= np.ptp(r["x_s"][-3 * w:-2 * w]) + 1e-6
    return {
        "simulated": "stable" if bounded and settling else "unstable",
        "growth_ratio": growth_ratio(r["x_s"], w),
        "drift_m": float(r["x_m"][-1] - r["x_s"][-1]),
        "max_abs_x_s_m": float(np.abs(r["x_s"]).max()),
        "energy_master_in_J": float(r["e_in_m"][-1]),
    }
