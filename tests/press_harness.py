"""A scripted hand that presses the peg on the taskboard through the 6-DoF master, and the figures
of such a press (for ``tests/test_tdpn.py`` and the README's "Passivity across 850 ms").

The hand (a spring-damper, 350 N/m and 15 N s/m, as the 1-DoF feasibility model of the press) holds
the handle's start pose and moves its anchor straight down (the hole's axis, world -z, mapped to
the master) at ``speed`` until ``stop_m`` past the start, then holds it: a press whose transparent
static force is about ``2 N`` with the lab arm's 3500 N/m (the setpoint 0.57 mm into the board and
the hand's spring 2.86 mm behind the handle at ``s_f = 0.5``). Free motion: the anchor goes
down 10 mm and back over 30 s (never touching) for the setpoint's drift. No guidance in either.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

import shared_control

shared_control.configure_numba_cache()  # before the kernels' modules are imported (run as a script)


from shared_control.operator.arm import ArmParams  # noqa: E402
from shared_control.scenario import Scenario, load_scenario  # noqa: E402
from shared_control.teleop.masters import Hand6  # noqa: E402
from shared_control.trial import TrialResult, build_components, run_trial  # noqa: E402

#: The hand's grip (as in a 1-DoF feasibility model of the press) and the press's geometry.
HAND_K, HAND_B = 350.0, 15.0
#: The peg tip starts 20 mm above the board, beside the hole (a flat press on the board).
START_OFFSET_M = (0.03, 0.0, 0.0)
CONTACT_M = 0.020
#: Anchor travel past contact for about 2 N through the 3500 N/m arm at s_f = 0.5 (module docstring).
PRESS_PAST_M = 2.0 / 3500.0 + 0.5 * 2.0 / HAND_K


class ScriptedHand:
    """An operator (the :class:`~shared_control.operator.protocol.Operator` protocol) whose hand anchor moves
    along ``direction`` (master frame, unit) at ``speed`` [m/s] to ``stop_m`` [m] and holds (``back``: then
    returns at the same speed, from ``t_back`` [s])."""

    def __init__(self, direction: np.ndarray, speed: float, stop_m: float, back_at_s: float | None = None) -> None:
        self.d, self.speed, self.stop, self.back_at = np.asarray(direction, float), speed, stop_m, back_at_s
        self.arm = ArmParams(mass_kg=0.5, damping_Ns_per_m=HAND_B, stiffness_N_per_m=HAND_K)
        self.done, self.status, self.reason = False, "pressing", ""
        self.p0: np.ndarray | None = None
        self.R0 = np.eye(3)
        self.tick_s = 1e-3
        self._z = np.zeros(3)

    def reset(self, ctx: Any) -> None:
        self.tick_s, self.p0 = ctx.tick_s, None

    def act(self, obs: Any) -> Hand6:
        if self.p0 is None:
            self.p0, self.R0 = np.array(obs.p_m, float), np.array(obs.R_master, float)
        t = obs.tick * self.tick_s
        s = min(self.speed * t, self.stop)
        if self.back_at is not None and t > self.back_at:
            s = max(self.stop - self.speed * (t - self.back_at), 0.0)
        return Hand6(self._z, self._z, self.p0 + s * self.d, self.R0, HAND_K, HAND_B, 2.0, 0.05)


def press_scenario(delay_s: float, passivity: str, loss: float = 0.01, time_limit_s: float = 30.0,
                   base: str = "lab_6dof") -> Scenario:
    """The lab scenario with the peg beside the hole, no guidance, ``delay_s`` each way, ``loss`` per packet."""
    sc = load_scenario(base).with_gains("none")
    fw = dataclasses.replace(sc.coupling.forward, delay_s=delay_s, loss_good=loss)
    bw = dataclasses.replace(sc.coupling.backward, delay_s=delay_s, loss_good=loss)
    return dataclasses.replace(sc, time_limit_s=time_limit_s, start_offset_m=START_OFFSET_M,
                               coupling=dataclasses.replace(sc.coupling, passivity=passivity, forward=fw, backward=bw))


def run_press(sc: Scenario, speed: float, stop_m: float = CONTACT_M + PRESS_PAST_M,
              back_at_s: float | None = None) -> TrialResult:
    """One press (or free motion) trial with the scripted hand, pressing along the hole's axis."""
    hand = ScriptedHand(np.array([0.0, 0.0, -1.0]), speed, stop_m, back_at_s)
    return run_trial(sc, components=build_components(sc, operator=hand))


def press_figures(res: TrialResult, sc: Scenario, window_s: tuple[float, float] = (15.0, 30.0)) -> dict[str, float]:
    """The press's figures: over ``window_s`` the mean felt force along the press axis (master units), the
    mean of ``s_f`` times the taskboard sensor's force a delay earlier (what a transparent link would give
    the hand) and their ratio; the impact peak (the sensor's largest force), the master's sinking past
    contact (the largest handle travel past where it was when it sent the setpoint the slave first touched
    at, along the press axis) and the energy
    books' margins: ``min(E_in_other(k - D) - E_out(k))`` for each port [J] (>= 0: passive)."""
    s, dt = res.signals, sc.tick_s
    sf = sc.coupling.force_scale
    D = int(round(sc.coupling.backward.delay_s / dt))
    k0, k1 = (int(w / dt) for w in window_s)
    k1 = min(k1, s.used)
    fz = s["w_env_sensed"][:, 2]
    lagged = np.concatenate([np.full(D, fz[0]), fz[:len(fz) - D]])
    felt = float(s["f_felt"][k0:k1, 2].mean())
    transparent = float(sf * lagged[k0:k1].mean())
    contact = np.flatnonzero(np.linalg.norm(s["f_env"], axis=1) > 0.1)
    pz = s["p_master"][:, 2]
    kc = max(int(contact[0]) - int(round(sc.coupling.forward.delay_s / dt)), 0) if contact.size else 0
    sink = float(pz[kc] - pz[kc:].min()) if contact.size else 0.0  # past the master's pose the slave touched at
    e, es = s["energy"], s["energy_slave"]
    out = {"felt_N": felt, "transparent_N": transparent, "fraction": felt / transparent if transparent else 0.0,
           "f_env_N": float(fz[k0:k1].mean()), "impact_peak_N": float(np.linalg.norm(s["w_env_sensed"][:, :3], axis=1).max()),
           "sink_m": sink, "unstable": float(res.metrics["unstable"])}
    if sc.coupling.passivity != "none" and s.used > D + 1:
        # row k holds the books after tick k; the master's controller at tick k had the slave's input
        # of row k - D, the slave's (in the next tick's outgoing half) the master's of row k - D - 1
        out["master_margin_J"] = float(np.min(e[:len(e) - D, 3] - e[D:, 1]))
        out["slave_margin_J"] = float(np.min(e[:len(e) - D - 1, 0] - es[D + 1:, 0]))
        out["master_out_J"], out["slave_out_J"] = float(e[-1, 1]), float(es[-1, 0])
        out["master_in_J"], out["slave_in_J"] = float(e[-1, 0]), float(e[-1, 3])
    return out


def main() -> None:
    """The README's table: the press at 5 and 20 mm/s over a 1 ms link without passivity control (the
    transparent reference), and at 425 ms each way with 1 % loss with TDPA and with the TDPN; then the
    TDPN's free-motion drift. ``PYTHONPATH=. python tests/press_harness.py``"""
    print("| approach | link, control | felt [N] | felt / transparent link | felt / (s_f F_board) a delay earlier | "
          "board force [N] | impact peak [N] | sinking past contact [mm] | master books: min margin [mJ] | "
          "slave books: min margin [mJ] |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for speed in (0.005, 0.02):
        ref = None
        for delay, pc in ((0.001, "none"), (0.425, "tdpa"), (0.425, "tdpn")):
            sc = press_scenario(delay, pc)
            f = press_figures(run_press(sc, speed), sc)
            ref = f["felt_N"] if ref is None else ref
            mm = f"{1e3 * f['master_margin_J']:.3f}" if "master_margin_J" in f else "-"
            sm = f"{1e3 * f['slave_margin_J']:.3f}" if "slave_margin_J" in f and pc == "tdpn" else "-"
            print(f"| {speed * 1e3:g} mm/s | {delay * 1e3:g} ms, {pc} | {f['felt_N']:.3f} | {f['felt_N'] / ref:.2f} | "
                  f"{f['fraction']:.2f} | {f['f_env_N']:.2f} | {f['impact_peak_N']:.1f} | {1e3 * f['sink_m']:.2f} | "
                  f"{mm} | {sm} |", flush=True)
    sc = press_scenario(0.425, "tdpn")
    s = run_press(sc, 0.001, stop_m=0.010, back_at_s=12.0).signals
    d = np.linalg.norm(s["drift"][:, :3], axis=1)
    print(f"TDPN free motion (10 mm down at 1 mm/s and back, 30 s): setpoint drift max {1e3 * d.max():.3f} mm, "
          f"final {1e3 * d[-1]:.4f} mm")


def interact_noise() -> None:
    """The INTERACT golden trial (``interact``, precision, careful_expert, seed 1) with and without TDPA,
    with the default F/T sensors and with noiseless, driftless ones: task time, hidden-force split, how
    often TDPA acted. ``PYTHONPATH=. python tests/press_harness.py interact``"""
    from shared_control.sensing.ft_sensor import MINI45_SI_145_5

    sc = load_scenario("interact").with_gains("precision").with_operator("operators/careful_expert.toml")
    quiet = dataclasses.replace(MINI45_SI_145_5, noise_sd=np.zeros(6), drift=np.zeros(6))
    for name, spec in (("default sensors", None), ("noiseless sensors", quiet)):
        for pc in ("tdpa", "none"):
            s2 = dataclasses.replace(sc, coupling=dataclasses.replace(sc.coupling, passivity=pc))
            r = run_trial(s2, components=build_components(s2, ft_sensor=spec))
            m = r.metrics
            act = float(r.signals["energy"][:, 4].mean()) if pc == "tdpa" else 0.0
            print(f"{name}, {pc}: {r.status} at {m['task_time_s']} s, hidden ratio {m['hidden_impulse_ratio']:.3f} = "
                  f"link {m['hidden_link_impulse_ratio']:.3f} + passivity {m['hidden_passivity_impulse_ratio']:.3f} + "
                  f"guidance {m['hidden_guidance_impulse_ratio']:.3f}; TDPA active on {100 * act:.1f} % of the ticks",
                  flush=True)


if __name__ == "__main__":
    import sys

    interact_noise() if sys.argv[1:] == ["interact"] else main()
