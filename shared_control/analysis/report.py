"""One scenario's loop analysis as a report: numbers, a verdict naming the limiting parameter, a plot.

The verdict is plain: ``stable``, ``marginal`` (within :data:`MARGIN` of the limit) or
``unstable``. For a virtual wall the limit is the sampled stability limit of the wall stiffness;
for a coupled loop without passivity control it is the critical one-way delay (exact delay,
continuous plants) together with the sampled loop's poles at the scenario's delay (integer ticks).
With TDPA or wave variables the loop is passive by construction whatever the delay (a passive
operator and environment cannot destabilise it); the uncontrolled loop's figures are still
reported, for context.

``ispassive`` of python-control needs cvxopt, which is not a dependency: the passivity checks here
are Colgate's bound, Llewellyn's criterion and the frequency-domain condition on the hybrid matrix.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from shared_control.analysis.loop import (
    W_GRID,
    LinearLoop,
    colgate_bound,
    wall_closed_loop,
    wall_stiffness_limit,
)
from shared_control.clock import whole_ticks
from shared_control.scenario import TeleopScenario

#: Relative distance to a limit below which the verdict is "marginal".
MARGIN = 0.05
#: Largest sampled state (delay registers) for which the sampled poles are computed.
MAX_DISCRETE_STATES = 900
#: Frequencies (rad/s) of the Bode plot.
PLOT_W = np.logspace(-1, 3.5, 2000)


def _verdict(value: float, limit: float) -> str:
    if not math.isfinite(limit):
        return "stable"
    if value < (1 - MARGIN) * limit:
        return "stable"
    if value > (1 + MARGIN) * limit:
        return "unstable"
    return "marginal"


def analyze_wall(sc: TeleopScenario) -> dict[str, Any]:
    m, b, T = sc.master.mass_kg, sc.master.damping_Ns_per_m, sc.master.tick_s
    K, B, d = sc.coupling.kp_N_per_m, sc.coupling.kd_Ns_per_m, sc.coupling.computation_delay_ticks
    limit = wall_stiffness_limit(m, b, B, T, d)
    poles = wall_closed_loop(m, b, K, B, T, d).poles()
    rho = float(np.max(np.abs(poles)))
    verdict = "unstable" if rho >= 1.0 else _verdict(K, limit)
    return {
        "kind": "virtual_wall", "stiffness_N_per_m": K, "damping_Ns_per_m": B, "computation_delay_ticks": d,
        "sampled_limit_N_per_m": limit, "colgate_bound_N_per_m": colgate_bound(b, B, T),
        "colgate_passive": bool(b > K * T / 2 + abs(B)), "spectral_radius": rho,
        "poles": [complex(p) for p in poles], "verdict": verdict,
        "limiting_parameter": f"coupling.kp_N_per_m (wall stiffness {K:g} N/m; sampled limit {limit:.1f} N/m)",
    }


def analyze_coupled(sc: TeleopScenario, w: np.ndarray = W_GRID) -> dict[str, Any]:
    arch = sc.coupling.architecture
    base_arch = "position_position" if arch == "wave" else arch
    L = LinearLoop.from_scenario(sc) if arch != "wave" else LinearLoop.from_scenario(
        TeleopScenario(**{**sc.__dict__, "coupling": type(sc.coupling)(**{**sc.coupling.__dict__, "architecture": base_arch})})
    )
    T = sc.master.tick_s
    nf, nb = whole_ticks("channel.forward.delay_s", L.delay_fwd_s, T), whole_ticks("channel.backward.delay_s", L.delay_bwd_s, T)
    rt = L.delay_fwd_s + L.delay_bwd_s
    crit_rt = L.critical_round_trip_s(w)
    margins = L.margins(w)
    n_states = 4 + 2 * nf + 3 * nb
    rho = L.discrete_spectral_radius(nf, nb) if n_states <= MAX_DISCRETE_STATES else None
    crit_ticks = L.discrete_critical_ticks(max_ticks=100) if nf == nb else None
    eta, abs_stable = L.llewellyn_eta(w)
    w_t = np.array([0.01, 1.0, 10.0])
    Zt, Ze = L.transmitted_impedance(w_t)
    ratio = np.abs(Zt / (L.s_f * L.s_p * Ze))
    out: dict[str, Any] = {
        "kind": arch, "passivity": sc.coupling.passivity,
        "delay_fwd_s": L.delay_fwd_s, "delay_bwd_s": L.delay_bwd_s,
        "critical_one_way_delay_s": crit_rt / 2, "critical_round_trip_s": crit_rt,
        "sampled_critical_one_way_ticks": crit_ticks, "sampled_spectral_radius": rho,
        "gain_margin": margins["gain_margin"], "phase_margin_deg": margins["phase_margin_deg"],
        "w_gain_crossover": margins["w_gain_crossover"],
        "poles_no_delay": [complex(p) for p in L.continuous_poles()],
        "llewellyn_eta_min": float(np.min(eta)), "llewellyn_absolutely_stable": abs_stable,
        "llewellyn_limit_one_way_s": L.llewellyn_limit_s(),
        "transparency_w": w_t.tolist(), "transparency_Zt_over_Ze": ratio.tolist(),
        # the stiffness and damping the master renders with the slave held still: s_f s_p (kp, kd)
        "rendered_stiffness_N_per_m": L.s_f * L.s_p * L.kp if base_arch == "position_position" else None,
        "colgate_bound_N_per_m": colgate_bound(L.b_m, L.s_f * L.s_p * L.kd, T) if base_arch == "position_position" else None,
        "colgate_passive": (bool(L.b_m > L.s_f * L.s_p * (L.kp * T / 2 + abs(L.kd)))
                            if base_arch == "position_position" else None),
    }
    if arch == "wave" or sc.coupling.passivity == "tdpa":
        how = "wave variables" if arch == "wave" else "TDPA (time-domain passivity network)"
        out["verdict"] = "stable"
        out["limiting_parameter"] = f"none: passive by construction with {how}; the figures are the uncontrolled loop's"
        return out
    unstable_sampled = rho is not None and rho >= 1.0
    v = _verdict(rt, crit_rt) if rt > 0 else ("stable" if (rho is None or rho < 1 - 1e-3) else "marginal")
    if unstable_sampled:
        v = "unstable"
    elif v == "unstable" and rho is not None and rho < 1.0:
        v = "marginal"  # continuous says unstable, the sampled loop is (just) stable
    out["verdict"] = v
    out["limiting_parameter"] = (
        f"channel.delay_s (one way {L.delay_fwd_s * 1e3:g}/{L.delay_bwd_s * 1e3:g} ms; critical "
        f"{crit_rt / 2 * 1e3:.2f} ms each way, exact delay; sampled: unstable from {crit_ticks} ticks)"
    )
    return out


def analyze(sc: TeleopScenario) -> dict[str, Any]:
    """The report of one scenario (JSON-ready apart from complex poles)."""
    if sc.coupling.architecture == "virtual_wall":
        return analyze_wall(sc)
    return analyze_coupled(sc)


def plot(sc: TeleopScenario, path: Path, w: np.ndarray = PLOT_W) -> Path:
    """Bode plot of the loop gain with the exact delay, Llewellyn's eta and |Z_t| vs |Z_e|, as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    if sc.coupling.architecture == "virtual_wall":
        import control as ct

        m, b, T = sc.master.mass_kg, sc.master.damping_Ns_per_m, sc.master.tick_s
        K, B, d = sc.coupling.kp_N_per_m, sc.coupling.kd_Ns_per_m, sc.coupling.computation_delay_ticks
        P = ct.c2d(ct.tf([1.0], [m, b, 0.0]), T, "zoh")
        Cz = ct.tf([K + B / T, -B / T], [1.0, 0.0], T) * ct.tf([1.0], [1.0] + [0.0] * d, T)
        wd = w[w < math.pi / T]
        resp = (P * Cz)(np.exp(1j * wd * T))
        fig, ax = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
        ax[0].semilogx(wd, 20 * np.log10(np.abs(resp)))
        ax[0].axhline(0, color="k", lw=0.5)
        ax[0].set_ylabel("|L| [dB]")
        ax[1].semilogx(wd, np.degrees(np.unwrap(np.angle(resp))))
        ax[1].axhline(-180, color="k", lw=0.5)
        ax[1].set_ylabel("phase [deg]")
        ax[1].set_xlabel("w [rad/s]")
        ax[0].set_title(f"virtual wall K = {K:g} N/m, {d} tick(s) delay")
    else:
        rep_arch = "position_position" if sc.coupling.architecture == "wave" else sc.coupling.architecture
        c = type(sc.coupling)(**{**sc.coupling.__dict__, "architecture": rep_arch})
        L = LinearLoop.from_scenario(TeleopScenario(**{**sc.__dict__, "coupling": c}))
        G = -L.loop_gain(w)
        eta, _ = L.llewellyn_eta(w)
        Zt, Ze = L.transmitted_impedance(w)
        fig, ax = plt.subplots(4, 1, figsize=(7, 10), sharex=True)
        ax[0].semilogx(w, 20 * np.log10(np.abs(G)))
        ax[0].axhline(0, color="k", lw=0.5)
        ax[0].set_ylabel("|L| [dB]")
        ax[0].set_title(f"{rep_arch}, one way {L.delay_fwd_s * 1e3:g} ms (exact delay)")
        ax[1].semilogx(w, np.degrees(np.unwrap(np.angle(G))))
        ax[1].axhline(-180, color="k", lw=0.5)
        ax[1].set_ylabel("phase of -L [deg]")
        ax[2].semilogx(w, eta)
        ax[2].axhline(1, color="r", lw=0.5)
        ax[2].set_ylabel("Llewellyn eta")
        ax[2].set_ylim(0, 5)
        ax[3].loglog(w, np.abs(Zt), label="|Z_t|")
        ax[3].loglog(w, np.abs(L.s_f * L.s_p * Ze), "--", label="s_f s_p |Z_e|")
        ax[3].set_ylabel("impedance [N s/m]")
        ax[3].set_xlabel("w [rad/s]")
        ax[3].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
