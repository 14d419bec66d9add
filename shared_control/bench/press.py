"""A scripted static press through each architecture in the full trial: felt contact against transparent.

A hand of stiffness ``k_h`` and damping ``b_h`` (350 N/m, 15 N s/m: a relaxed grip) whose anchor
moves at ``--speed`` towards the taskboard, beside the hole (the peg lands on the board's flat top,
``world.start_offset_m`` = 25 mm, guidance off), and stops ``--depth-mm`` past the board's surface
in the slave's coordinates, chosen so the slave presses about 2 N at rest. The trial runs through
the compiled tick of :mod:`shared_control.trial.tick` with the scenario's master, channel and the
architecture named. Reported per architecture, over the last ``--window-s`` of the trial:

- ``fraction``: the felt force along the hole's axis over the transparent value ``s_f |F_e|``
  (``F_e`` the taskboard's true contact force), 1 for a transparent link;
- ``env_N``, ``felt_N``: the means of both;
- ``sink_mm``: the deepest the master's mapped position went past the board's surface, in the
  slave's coordinates, against ``final_mm`` where it rests;
- ``impact_N``: the contact force's peak;
- ``hidden_ratio``: the trial metric ``hidden_impulse_ratio`` (:mod:`shared_control.metrics`).

``--bias-mm`` shifts the estimate along the hole's axis (``[estimate_bias] translation_m``, the
hole frame's z; negative: the model's wall above the board), the error model-mediated
teleoperation's wall inherits before the slave has touched.

``--table tdpn`` is the press of the passivity controls instead (:func:`tdpn_table`): the 6-DoF lab
scenario (``lab_6dof`` on the sigma.7) without guidance, the peg beside the hole, the hand's anchor
descending along the hole's axis at 5 and 20 mm/s to :data:`PRESS_PAST_M` past contact (about 2 N
through the 3500 N/m arm on a transparent link) and holding; over 1 ms with no passivity control (the
transparent reference) and at 425 ms each way with 1 % loss with TDPA and with the TDPN; then the
TDPN's free-motion drift (the anchor 10 mm down at 1 mm/s and back, never touching). The figures
(:func:`press_figures`) include both ports' energy books. ``--table noise``: the INTERACT golden
trial with and without TDPA, with the default and with noiseless, driftless F/T sensors
(:func:`interact_noise`).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shared_control.checks import check_writable_folder, write_result
from shared_control.errors import InputError

COMMAND = "bench press"
ARCHS = ("position_force", "position_position", "four_channel", "wave", "model_mediated")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="interact_sigma7", help="scenario file or name (default: %(default)s)")
    parser.add_argument("--archs", default=",".join(ARCHS), help="architectures, comma-separated (default: all)")
    parser.add_argument("--passivity", default="none", help="coupling.passivity (default: %(default)s)")
    parser.add_argument("--speed", type=float, default=0.005, help="the hand's approach speed [m/s] (default: 0.005)")
    parser.add_argument("--depth-mm", type=float, default=3.4,
                        help="where the hand's anchor stops past the board's surface, slave mm (default: 3.4, about 2 N)")
    parser.add_argument("--bias-mm", type=float, default=0.0, help="estimate bias along the hole's axis [mm]")
    parser.add_argument("--trust", default="covariance", help="coupling.mmt_trust (default: %(default)s)")
    parser.add_argument("--hold-s", type=float, default=4.0, help="time at rest after the anchor stops [s]")
    parser.add_argument("--window-s", type=float, default=1.0, help="the averaging window at the end [s]")
    parser.add_argument("--seed", type=int, default=1, help="seed (default: %(default)s)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="another scenario key (e.g. coupling.wave_impedance_Ns_per_m=50); repeatable")
    parser.add_argument("--table", choices=("archs", "tdpn", "noise"), default="archs",
                        help="archs: the architectures' press (default); tdpn: the passivity controls' press on "
                             "lab_6dof and the TDPN's drift; noise: the INTERACT trial's F/T noise (module docstring)")
    parser.add_argument("--speeds", default="5,20", help="--table tdpn: approach speeds [mm/s], comma-separated "
                        "(default: %(default)s)")
    parser.add_argument("--designs", default="", help="--table tdpn: the designs' labels to run, comma-separated "
                        "(default: all of TDPN_DESIGNS)")
    parser.add_argument("--no-drift", action="store_true", help="--table tdpn: skip the free-motion drift")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--out", default="logs/bench", help="folder for press.json (default: %(default)s)")


#: The hand's grip (a relaxed grip, as the 1-DoF feasibility model of the press) [N/m, N s/m].
HAND_K, HAND_B = 350.0, 15.0
#: The TDPN table's press: the peg tip starts 20 mm above the board, 30 mm beside the hole's axis.
START_OFFSET_M = (0.03, 0.0, 0.0)
CONTACT_M = 0.020
#: The anchor's travel past contact for about 2 N through the 3500 N/m arm at ``s_f = 0.5``: the setpoint
#: 0.57 mm into the board and the hand's spring 2.86 mm behind the handle.
PRESS_PAST_M = 2.0 / 3500.0 + 0.5 * 2.0 / HAND_K


@dataclass
class ScriptedHand:
    """The scripted operator (:class:`shared_control.operator.protocol.Operator`): a spring-damper hand
    (``k_h`` [N/m], ``b_h`` [N s/m]; rotational ``k_rot``, ``b_rot`` [N m/rad, N m s/rad]) whose anchor starts
    at the handle and moves at ``speed`` [m/s, master] along ``direction`` (the master's unit vector that maps
    into the hole; 1-DoF: +1) for ``travel`` [m, master], then holds; with ``back_at_s`` [s] it returns
    at the same speed from then on."""

    speed: float
    direction: np.ndarray
    travel: float = 0.0
    k_h: float = HAND_K
    b_h: float = HAND_B
    six: bool = True
    k_rot: float = 0.5
    b_rot: float = 0.01
    back_at_s: float | None = None
    arm: Any = None
    done: bool = False
    _p0: Any = field(default=None, repr=False)
    _tick: float = 1e-3

    def __post_init__(self) -> None:
        from shared_control.operator.arm import ArmParams

        self.arm = ArmParams(mass_kg=0.5, damping_Ns_per_m=self.b_h, stiffness_N_per_m=self.k_h)
        self.direction = np.asarray(self.direction, dtype=float)

    def reset(self, ctx) -> None:
        self._tick = ctx.tick_s
        self._p0 = None

    def act(self, obs):
        from shared_control.teleop.masters import Hand, Hand6

        t = obs.tick * self._tick
        s = min(self.speed * t, self.travel)
        if self.back_at_s is not None and t > self.back_at_s:
            s = max(self.travel - self.speed * (t - self.back_at_s), 0.0)
        if self.six:
            if self._p0 is None:
                self._p0, self._R0 = np.array(obs.p_m, dtype=float), np.array(obs.R_master, dtype=float)
            return Hand6(np.zeros(3), np.zeros(3), self._p0 + s * self.direction, self._R0, stiffness=self.k_h,
                         damping=self.b_h, rot_stiffness=self.k_rot, rot_damping=self.b_rot)
        if self._p0 is None:
            self._p0 = float(obs.x_m)
        return Hand(0.0, self._p0 + s, self.k_h, self.b_h)


def press(scenario, arch: str, *, speed: float = 0.005, depth_m: float = 0.0034, bias_m: float = 0.0,
          trust: str = "covariance", passivity: str = "none", hold_s: float = 4.0, window_s: float = 1.0,
          seed: int = 1, extra: dict | None = None) -> dict:
    """One press (module docstring) of ``arch`` on the scenario; returns the figures as a dict."""
    from shared_control import api
    from shared_control.metrics import compute_metrics
    from shared_control.trial import build_components
    from shared_control.trial.loop import TrialLoop

    sc0 = api.load_scenario(scenario) if isinstance(scenario, (str, Path)) else scenario
    height = float(sc0.scene.start_height_m)
    sp = float(sc0.coupling.position_scale)
    travel = (height + depth_m) / sp
    t_end = travel / speed + hold_s
    changes = {"coupling.architecture": arch, "coupling.passivity": passivity, "guidance.mode": "none",
               "world.start_offset_m": [0.025, 0.0, 0.0], "scenario.time_limit_s": round(t_end, 3),
               "scenario.seed": seed, "estimate_bias.translation_m": [0.0, 0.0, bias_m]}
    if arch == "model_mediated":
        changes["coupling.mmt_trust"] = trust
    changes.update(extra or {})
    sc = api.replace(sc0, changes)
    six = sc.master.kind == "6dof"
    hand = ScriptedHand(speed, np.zeros(3), travel, six=six)
    comp = build_components(sc, operator=hand)
    loop = TrialLoop(sc, comp)
    if six:  # the master direction that maps into the hole: R_tm^T z_hole
        hand.direction = loop.mapping.R_tm.T @ loop.T_world_hole_true[:3, 2]
    z = loop.T_world_hole_true[:3, 2]
    surface = float(z @ loop.T_world_hole_true[:3, 3])
    status, reason = loop.run()
    S = loop.signals.arrays
    n = loop.signals.used
    metrics = compute_metrics(loop.signals, sc, loop.success_tick, status)
    w = max(1, int(round(window_s / sc.tick_s)))
    env = -(S["f_env"][n - w:n] @ z)           # the peg's push on the board, along the axis
    if six:  # the handle's force in the task frame, along the axis (pushing back: -z)
        felt = -(S["f_felt"][n - w:n] @ (loop.mapping.R_tm.T @ z))
    else:
        felt = -np.einsum("ij,ij->i", S["f_felt"][n - w:n], S["axis"][n - w:n])
    p_m = S["p_master"][:n]
    if six:
        q = (loop.mapping.R_tm @ (p_m - p_m[0]).T).T * sp @ z + float(z @ loop.T_start[:3, 3])
    else:
        q = sp * (p_m[:, 0] - loop.x0) + float(z @ loop.T_start[:3, 3])
    past = q - surface
    fe_all = np.linalg.norm(S["f_env"][:n], axis=1)
    sf = float(sc.coupling.force_scale)
    return {"arch": arch, "status": status, "reason": reason, "fraction": float(felt.mean() / (sf * env.mean()))
            if env.mean() > 0.1 else float("nan"), "env_N": float(env.mean()), "felt_N": float(felt.mean()),
            "sink_mm": float(past.max() * 1e3), "final_mm": float(past[-w:].mean() * 1e3),
            "impact_N": float(fe_all.max()), "hidden_ratio": float(metrics["hidden_impulse_ratio"]),
            "speed_m_s": speed, "bias_m": bias_m, "trust": trust, "seed": seed, "passivity": passivity}


def press_scenario(delay_s: float, passivity: str, loss: float = 0.01, time_limit_s: float = 30.0,
                   base: str = "lab_6dof", coupling: dict | None = None):
    """The TDPN table's scenario: ``base`` with the peg beside the hole (:data:`START_OFFSET_M`), no
    guidance, ``delay_s`` each way, ``loss`` per packet, ``passivity``, and other ``[coupling]`` fields
    (``coupling``: :class:`~shared_control.scenario.CouplingConfig` field names)."""
    import dataclasses

    from shared_control.scenario import load_scenario

    sc = load_scenario(base).with_gains("none")
    fw = dataclasses.replace(sc.coupling.forward, delay_s=delay_s, loss_good=loss)
    bw = dataclasses.replace(sc.coupling.backward, delay_s=delay_s, loss_good=loss)
    cp = dataclasses.replace(sc.coupling, passivity=passivity, forward=fw, backward=bw, **(coupling or {}))
    return dataclasses.replace(sc, time_limit_s=time_limit_s, start_offset_m=START_OFFSET_M, coupling=cp)


def run_press(sc, speed: float, stop_m: float = CONTACT_M + PRESS_PAST_M, back_at_s: float | None = None):
    """One press (or free motion) of the TDPN table with :class:`ScriptedHand` (rotational grip 2 N m/rad,
    0.05 N m s/rad) descending along world -z (the hole's axis; the lab's master frame is the world's)
    to ``stop_m`` [m]; returns the :class:`~shared_control.trial.TrialResult`."""
    from shared_control.trial import build_components, run_trial

    hand = ScriptedHand(speed, np.array([0.0, 0.0, -1.0]), stop_m, k_rot=2.0, b_rot=0.05, back_at_s=back_at_s)
    return run_trial(sc, components=build_components(sc, operator=hand))


def press_figures(res, sc, window_s: tuple[float, float] = (15.0, 30.0)) -> dict[str, float]:
    """The TDPN table's figures of a press: over ``window_s`` the mean felt force along the press axis
    (master units), the mean of ``s_f`` times the taskboard sensor's force a delay earlier (what a
    transparent link would give the hand) and their ratio ``fraction``; the impact peak (the sensor's
    largest force), the master's sinking past contact (its largest travel past where it was when it sent
    the setpoint the slave first touched at, along the press axis) and the energy books' margins [J]
    (>= 0: passive): each port's, ``min(E_in_other(k - D) - E_out(k))`` (the TDPN without its exchange;
    with it a port may spend what the other gave back too), and the network's,
    ``min(E_in_m(k) + E_in_s(k) - E_out_m(k) - E_out_s(k))``, which every TDPN keeps."""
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
    sink = float(pz[kc] - pz[kc:].min()) if contact.size else 0.0
    e, es = s["energy"], s["energy_slave"]
    out = {"felt_N": felt, "transparent_N": transparent, "fraction": felt / transparent if transparent else 0.0,
           "f_env_N": float(fz[k0:k1].mean()),
           "impact_peak_N": float(np.linalg.norm(s["w_env_sensed"][:, :3], axis=1).max()),
           "sink_m": sink, "unstable": float(res.metrics["unstable"])}
    if sc.coupling.passivity != "none" and s.used > D + 1:
        # row k holds the books after tick k; the master's controller at tick k had the slave's input
        # of row k - D, the slave's (in the next tick's outgoing half) the master's of row k - D - 1
        out["master_margin_J"] = float(np.min(e[:len(e) - D, 3] - e[D:, 1]))
        out["slave_margin_J"] = float(np.min(e[:len(e) - D - 1, 0] - es[D + 1:, 0]))
        out["network_margin_J"] = float(np.min(e[:, 0] + e[:, 3] - e[:, 1] - es[:, 0]))
        out["master_out_J"], out["slave_out_J"] = float(e[-1, 1]), float(es[-1, 0])
        out["master_in_J"], out["slave_in_J"] = float(e[-1, 0]), float(e[-1, 3])
        out["master_dissipated_J"], out["slave_dissipated_J"] = float(e[-1, 2]), float(es[-1, 1])
    return out


#: The TDPN table's designs: (label, one-way delay [s], passivity, other ``[coupling]`` fields).
TDPN_DESIGNS: tuple[tuple[str, float, str, dict], ...] = (
    ("1 ms, none", 0.001, "none", {}),
    ("425 ms, tdpa", 0.425, "tdpa", {}),
    ("425 ms, tdpn", 0.425, "tdpn", {}),
    ("425 ms, tdpn + give back", 0.425, "tdpn", {"tdpn_exchange": "give_back", "tdpn_reserve_J": 3e-4,
                                                 "tdpn_slave_reserve_J": 3e-4, "tdpn_harvest_Ns_per_m": 20.0,
                                                 "tdpn_tank_J": 2e-3}),
    ("425 ms, tdpn + give back + toward", 0.425, "tdpn", {"tdpn_exchange": "give_back", "tdpn_toward": True,
                                                          "tdpn_reserve_J": 3e-4, "tdpn_slave_reserve_J": 3e-4,
                                                          "tdpn_harvest_Ns_per_m": 20.0, "tdpn_tank_J": 2e-3}),
    ("425 ms, tdpn + tanks", 0.425, "tdpn", {"tdpn_exchange": "tank", "tdpn_reserve_J": 1.5e-3,
                                             "tdpn_slave_reserve_J": 5e-4, "tdpn_harvest_Ns_per_m": 20.0,
                                             "tdpn_tank_J": 2e-3}),
    ("425 ms, tdpn + tanks + toward", 0.425, "tdpn", {"tdpn_exchange": "tank", "tdpn_toward": True,
                                                      "tdpn_reserve_J": 2.5e-3, "tdpn_slave_reserve_J": 5e-4,
                                                      "tdpn_harvest_Ns_per_m": 60.0, "tdpn_tank_J": 4e-3}),
)


def tdpn_table(speeds=(0.005, 0.02), designs=TDPN_DESIGNS, time_limit_s: float = 20.0, print_=print,
               on_row=None) -> list[dict]:
    """The TDPN table (module docstring) as markdown rows through ``print_``, each row's figures also
    handed to ``on_row`` as it comes (the first design is the transparent reference); returns the figures."""
    window = (time_limit_s / 2.0, time_limit_s)
    print_("| approach | link, control | felt [N] | felt / transparent link | felt / (s_f F_board) a delay earlier | "
           "board force [N] | impact peak [N] | sinking past contact [mm] | books: master, slave, network "
           "min margin [mJ] | dissipated: master, slave [mJ] |")
    print_("|---|---|---|---|---|---|---|---|---|---|")
    out = []
    for speed in speeds:
        ref = None
        for label, delay, pc, extra in designs:
            sc = press_scenario(delay, pc, time_limit_s=time_limit_s, coupling=extra)
            f = press_figures(run_press(sc, speed), sc, window_s=window)
            f.update(speed_m_s=speed, design=label)
            out.append(f)
            if on_row is not None:
                on_row(f)
            ref = f["felt_N"] if ref is None else ref
            books = diss = "-"
            if "master_margin_J" in f:
                books = ", ".join(f"{1e3 * f[k]:.3f}" for k in ("master_margin_J", "slave_margin_J", "network_margin_J"))
                diss = f"{1e3 * f['master_dissipated_J']:.2f}, {1e3 * f['slave_dissipated_J']:.2f}"
            print_(f"| {speed * 1e3:g} mm/s | {label} | {f['felt_N']:.3f} | {f['felt_N'] / ref:.2f} | "
                   f"{f['fraction']:.2f} | {f['f_env_N']:.2f} | {f['impact_peak_N']:.1f} | {1e3 * f['sink_m']:.2f} | "
                   f"{books} | {diss} |")
    return out


def free_motion_drift(coupling: dict | None = None) -> tuple[float, float]:
    """The TDPN's setpoint drift in free motion (the anchor 10 mm down at 1 mm/s and back from 12 s, 30 s,
    never touching; 425 ms each way, 1 % loss): its largest and final norm [m]."""
    sc = press_scenario(0.425, "tdpn", coupling=coupling)
    s = run_press(sc, 0.001, stop_m=0.010, back_at_s=12.0).signals
    d = np.linalg.norm(s["drift"][:, :3], axis=1)
    return float(d.max()), float(d[-1])


def interact_noise(print_=print) -> None:
    """The INTERACT golden trial (``interact``, precision, careful_expert, seed 1) with and without TDPA,
    with the default F/T sensors and with noiseless, driftless ones: task time, hidden-force split, how
    often TDPA acted."""
    import dataclasses

    from shared_control.scenario import load_scenario
    from shared_control.sensing.ft_sensor import MINI45_SI_145_5
    from shared_control.trial import build_components, run_trial

    sc = load_scenario("interact").with_gains("precision").with_operator("operators/careful_expert.toml")
    quiet = dataclasses.replace(MINI45_SI_145_5, noise_sd=np.zeros(6), drift=np.zeros(6))
    for name, spec in (("default sensors", None), ("noiseless sensors", quiet)):
        for pc in ("tdpa", "none"):
            s2 = dataclasses.replace(sc, coupling=dataclasses.replace(sc.coupling, passivity=pc))
            r = run_trial(s2, components=build_components(s2, ft_sensor=spec))
            m = r.metrics
            act = float(r.signals["energy"][:, 4].mean()) if pc == "tdpa" else 0.0
            print_(f"{name}, {pc}: {r.status} at {m['task_time_s']} s, hidden ratio {m['hidden_impulse_ratio']:.3f} = "
                   f"link {m['hidden_link_impulse_ratio']:.3f} + passivity {m['hidden_passivity_impulse_ratio']:.3f} + "
                   f"guidance {m['hidden_guidance_impulse_ratio']:.3f}; TDPA active on {100 * act:.1f} % of the ticks")


def parse_set(items: list[str]) -> dict[str, Any]:
    """The ``--set KEY=VALUE`` options as a dict: each VALUE read as JSON (a number, a boolean,
    a list) or, when it is not JSON, kept as the string it is. Raises InputError naming the item
    when it has no ``=``."""
    extra: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise InputError(f"--set {item!r}: expected KEY=VALUE")
        k, v = item.split("=", 1)
        try:
            extra[k] = json.loads(v)
        except json.JSONDecodeError:
            extra[k] = v
    return extra


def main(args: argparse.Namespace) -> int:
    check_writable_folder("--out", args.out)  # before any work: the results go there
    extra = parse_set(args.set)
    def say(line: str) -> None:
        print(line, flush=True)

    if args.table == "tdpn":
        try:
            speeds = tuple(float(v) * 1e-3 for v in args.speeds.split(","))
        except ValueError:
            raise InputError(f"--speeds {args.speeds!r}: expected speeds in mm/s, comma-separated") from None
        if not all(0.0 < v <= 0.1 for v in speeds):
            raise InputError(f"--speeds {args.speeds!r}: expected speeds in (0, 100] mm/s")
        labels = [d[0] for d in TDPN_DESIGNS]
        want = [w.strip() for w in args.designs.split(",") if w.strip()] or labels
        for w in want:
            if w not in labels:
                raise InputError(f"--designs: {w!r} is not a design; allowed: {'; '.join(labels)}")
        designs = tuple(d for d in TDPN_DESIGNS if d[0] in want)
        if designs[0][0] != labels[0]:
            designs = (TDPN_DESIGNS[0], *designs)  # the transparent reference first
        result: dict[str, Any] = {"rows": []}

        def keep(row: dict) -> None:  # saved as they come
            result["rows"].append(row)
            _save(args.out, "press_tdpn.json", result)

        tdpn_table(speeds, designs, print_=say, on_row=keep)
        if not args.no_drift:
            for label, _, pc, extra in designs:
                if pc == "tdpn":
                    dmax, dend = free_motion_drift(extra)
                    result.setdefault("drift", {})[label] = [dmax, dend]
                    say(f"{label}, free motion (10 mm down at 1 mm/s and back, 30 s): setpoint drift max "
                        f"{1e3 * dmax:.3f} mm, final {1e3 * dend:.4f} mm")
                    _save(args.out, "press_tdpn.json", result)
        return 0
    if args.table == "noise":
        interact_noise(print_=say)
        return 0
    out = []
    for arch in args.archs.split(","):
        r = press(args.scenario, arch, speed=args.speed, depth_m=args.depth_mm * 1e-3, bias_m=args.bias_mm * 1e-3,
                  trust=args.trust, passivity=args.passivity, hold_s=args.hold_s, window_s=args.window_s,
                  seed=args.seed, extra=extra)
        out.append(r)
        if not args.json:
            print(f"{arch:18s} fraction {r['fraction']:5.2f}  env {r['env_N']:5.2f} N  felt {r['felt_N']:5.2f} N  "
                  f"sink {r['sink_mm']:5.2f} mm (rest {r['final_mm']:5.2f})  impact {r['impact_N']:6.1f} N  "
                  f"hidden {r['hidden_ratio']:4.2f}  [{r['status']}]", flush=True)
    _save(args.out, "press.json", out)
    if args.json:
        print(json.dumps(out, indent=1))
    return 0


def _save(out: str, name: str, data: Any) -> None:
    """Save ``data`` as JSON in ``out`` (:func:`~shared_control.checks.write_result`: kept elsewhere if the write fails)."""
    write_result(out, name, json.dumps(data, indent=1))
