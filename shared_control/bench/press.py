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
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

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
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--out", default="logs/bench", help="folder for press.json (default: %(default)s)")


@dataclass
class PressHand:
    """The scripted operator (:class:`shared_control.operator.protocol.Operator`): a spring-damper hand
    whose anchor starts at the handle and moves at ``speed`` [m/s, master] along ``direction`` (the
    master's unit vector that maps into the hole; 1-DoF: +1) for ``travel`` [m, master], then holds."""

    speed: float
    direction: np.ndarray
    travel: float = 0.0
    k_h: float = 350.0
    b_h: float = 15.0
    six: bool = True
    arm: Any = None
    done: bool = False
    _p0: Any = field(default=None, repr=False)
    _tick: float = 1e-3

    def __post_init__(self) -> None:
        from shared_control.operator.arm import ArmParams

        self.arm = ArmParams(mass_kg=0.5)

    def reset(self, ctx) -> None:
        self._tick = ctx.tick_s
        self._p0 = None

    def act(self, obs):
        from shared_control.teleop.masters import Hand, Hand6

        t = obs.tick * self._tick
        s = min(self.speed * t, self.travel)
        if self.six:
            if self._p0 is None:
                self._p0, self._R0 = np.array(obs.p_m, dtype=float), np.array(obs.R_master, dtype=float)
            return Hand6(np.zeros(3), np.zeros(3), self._p0 + s * self.direction, self._R0, stiffness=self.k_h,
                         damping=self.b_h, rot_stiffness=0.5, rot_damping=0.01)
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
    hand = PressHand(speed, np.zeros(3), travel, six=six)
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


def main(args: argparse.Namespace) -> int:
    from shared_control.errors import InputError

    extra: dict = {}
    for item in args.set:
        if "=" not in item:
            raise InputError(f"--set {item!r}: expected KEY=VALUE")
        k, v = item.split("=", 1)
        try:
            extra[k] = json.loads(v)
        except json.JSONDecodeError:
            extra[k] = v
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
    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "press.json").write_text(json.dumps(out, indent=1))
    if args.json:
        print(json.dumps(out, indent=1))
    return 0
