"""Contact settings against chatter: flicker, penetration, force peaks, Coulomb checks, success and cost.

For each contact setting (named ``--preset`` and/or ``--setting`` specs; the default
:class:`~shared_control.sim.params.ContactSettings` first, as ``current``) the same checks run:

- **press**: :func:`~shared_control.sim.insertion.run_insertion` of the 20 mm peg at 0.15 mm
  clearance, setpoint 5 mm below the floor at 3000 N/m (as ``tests/test_world_contact.py``):
  deepest penetration (the ~75 N impact on the floor), penetration and axial force at rest.
- **slide**: the same insertion at 0.5 mm clearance with a 1 mm chamfer, 1 mm off the axis: the
  chamfer guides the peg in and it slides 40 mm down a wall pressed by ~2 N (the setpoint 0.75 mm
  beyond the wall); flicker fraction over the descent.
- **trials**: :func:`~shared_control.trial.run_trial` on lab_6dof (careful_expert and fast_novice,
  gains none and fixed) and interact_joystick (careful_expert, its own precision guidance: with none
  the joystick cannot align the peg), seed 1, with the scenario's ``scene.contact`` replaced.
- **coulomb**: the 1 kg box of :mod:`shared_control.sim.coulomb` on the board material: the time a
  slip from 88 mm/s takes to stop (speed below 0.1 mm/s for good) and to be arrested (within 5 um of
  its rest; Coulomb: 30 ms), its creep under a sideways 0.8 mu m g, and friction / normal when pulled
  at 5, 10 and 20 mm/s.

Flicker (new contacts per contact tick), measured on MuJoCo's contacts themselves: after each tick
the set of peg/board geom pairs with at least one MuJoCo contact
(:meth:`~shared_control.sim.world.World.contact_pairs`); a pair in contact that was not on the tick
before is a new contact; their count over the ticks with any contact (:func:`pair_flicker`): 0 for
unbroken contacts, 1 when every contact lasts a single tick. The older force-threshold variant (a
tick in contact when ``|f_env| > 0.1 N``) is kept in the JSON as ``flicker_0.1N``: light touches
straddle that threshold. Peaks: the largest
and the 99th percentile (over the ticks in contact) of ``|f_env|`` per tick and over a centred 20 ms
boxcar (:func:`shared_control.metrics.moving_average`). Penetration: ``-min(data.contact.dist)``
after each tick. Cost: CPU time (``time.process_time``) of ``World.step`` per tick, (1) pressed on
the floor (the press test's end state, 15 blocks of 500 ticks from the same state, the settings taking
turns block by block; the median) and (2) over the trials' ticks (the settings take turns trial by
trial), so the machine's load hits them alike.

``--sensor-cutoffs 100,300`` runs only the sensor-bandwidth check (:func:`sensor_bandwidth`): the
seed's careful_expert trial on lab_6dof without guidance, once through the default F/T sensors and
once per cut-off (both sensors behind that low-pass), and the spread of ``hidden_mean_N`` over them
(target: under 30 %).

Knobs of a ``--setting`` spec (space-separated ``key=value``; lists comma-separated): the fields of
ContactSettings (``solref``, ``solimp``, ``solreffriction``, ``margin``, ``impratio``, ``noslip``,
``integrator``, ``cone``, ``timestep``, ``friction`` = bristle or native, ``sigma0``, ``zeta``)
and, applied to the compiled model, ``gap`` (``geom_gap`` of every colliding geom [m]) and
``o_solref``/``o_solimp`` (MuJoCo's global contact override). ``name=`` labels it.
Example: ``--setting "name=overdamped solref=0.004,3"``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from shared_control.checks import check_writable_folder, write_result

if TYPE_CHECKING:
    from shared_control.sim.params import ContactSettings

COMMAND = "bench contact"

#: Named settings: overrides of ContactSettings' fields (``gap``/``o_*`` patch the compiled model).
PRESETS: dict[str, dict] = {
    "current": {},
    # the elasto-plastic bristle friction on MuJoCo's normal contact (condim 1)
    "bristle": {"friction_model": "bristle"},
    "bristle_soft": {"friction_model": "bristle", "bristle_stiffness_per_m": 3e4},
    "bristle_stiff": {"friction_model": "bristle", "bristle_stiffness_per_m": 3e5},
    # MuJoCo's own friction rows (condim 3; the default) and variants of it
    "native": {"friction_model": "native"},
    "native_mujoco_default": {"friction_model": "native", "solref": (0.02, 1.0), "solimp": (0.9, 0.95, 0.001, 0.5, 2.0)},
    "native_overdamped3": {"friction_model": "native", "solref": (0.004, 3.0)},
    "native_soft_onset_tc3": {"friction_model": "native", "solref": (0.003, 1.0), "solimp": (0.3, 0.99, 1e-5, 0.5, 2.0)},
    "native_friction_ref_0.2": {"friction_model": "native", "solreffriction": (0.2, 1.0)},
    # no chatter, but a slip under way is not arrested (see sim/mjcf.py)
    "native_soft_friction": {"friction_model": "native", "solref": (0.003, 1.0), "solimp": (0.3, 0.99, 1e-5, 0.5, 2.0),
                             "solreffriction": (0.2, 1.0)},
}

_FIELDS = {"solref": "solref", "solimp": "solimp", "solreffriction": "solreffriction", "margin": "margin_m", "impratio": "impratio",
           "noslip": "noslip_iterations", "integrator": "integrator", "cone": "cone", "timestep": "timestep_s",
           "friction": "friction_model", "sigma0": "bristle_stiffness_per_m", "zeta": "bristle_damping_ratio"}
_PATCHES = ("gap", "o_solref", "o_solimp")

#: (scenario, operator, gains) of the trials, seed 1.
TRIALS = (("lab_6dof", "careful_expert", "none"), ("lab_6dof", "careful_expert", "fixed"),
          ("lab_6dof", "fast_novice", "none"), ("lab_6dof", "fast_novice", "fixed"),
          ("interact_joystick", "careful_expert", "precision"))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", action="append", default=None,
                        help=f"a named setting (repeatable; known: {', '.join(PRESETS)}; default: current)")
    parser.add_argument("--setting", action="append", default=[],
                        help='a setting spec, e.g. "name=od solref=0.004,3 solimp=0.95,0.99,0.001,0.5,2" (repeatable)')
    parser.add_argument("--solref", help="one more setting: this solref on the default (with the other flags below)")
    parser.add_argument("--solimp", help="... this solimp (dmin,dmax,width,midpoint,power)")
    parser.add_argument("--margin", help="... this margin [m]")
    parser.add_argument("--gap", help="... this gap [m] (patched into the compiled model)")
    parser.add_argument("--impratio", help="... this impratio")
    parser.add_argument("--noslip", help="... this number of noslip iterations")
    parser.add_argument("--integrator", help="... this integrator")
    parser.add_argument("--trials", default="all",
                        help="'all', 'none' or comma-separated indices into the trial list 0-4 (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=1, help="trial seed (default: %(default)s)")
    parser.add_argument("--sensor-cutoffs", default=None,
                        help="run only the sensor-bandwidth check: the hidden force of the seed's careful_expert trial "
                             "without guidance through the default F/T sensor and through these low-pass cut-offs "
                             "[Hz], comma-separated, e.g. 100,300")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--out", default="logs/bench", help="folder for contact.json (default: %(default)s)")


def _value(key: str, text: str):
    from shared_control.errors import InputError

    try:
        if key in ("solref", "solimp", "solreffriction", "o_solref", "o_solimp"):
            return tuple(float(x) for x in text.split(","))
        if key == "noslip":
            return int(text)
        if key in ("integrator", "cone", "name", "friction"):
            return text
        return float(text)
    except ValueError:
        raise InputError(f"--setting {key}={text!r}: not a valid value") from None


def parse_setting(spec: str) -> tuple[str, dict]:
    """``"name=x solref=a,b ..."`` -> (name, overrides); unknown keys are refused with the allowed ones."""
    from shared_control.errors import InputError

    name, over = None, {}
    for item in spec.split():
        key, sep, text = item.partition("=")
        if not sep or (key not in _FIELDS and key not in _PATCHES and key != "name"):
            raise InputError(f"--setting {item!r}: expected key=value with key in "
                             f"{', '.join(('name', *_FIELDS, *_PATCHES))}")
        v = _value(key, text)
        if key == "name":
            name = v
        else:
            over[_FIELDS.get(key, key)] = v
    return name or spec, over


def make_settings(over: dict) -> tuple[ContactSettings, dict]:
    """(ContactSettings, model patches) for one setting's overrides."""
    from shared_control.sim.params import ContactSettings

    fields = {k: v for k, v in over.items() if k not in _PATCHES}
    patches = {k: v for k, v in over.items() if k in _PATCHES}
    return ContactSettings(**fields), patches


def patch_model(model, patches: dict) -> None:
    """Apply ``gap``/``o_solref``/``o_solimp`` to a compiled model (colliding geoms only)."""
    import mujoco

    if "gap" in patches:
        model.geom_gap[:] = patches["gap"]
        model.pair_gap[:] = patches["gap"]
    if "o_solref" in patches or "o_solimp" in patches:
        model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_OVERRIDE
        if "o_solref" in patches:
            model.opt.o_solref[:] = patches["o_solref"]
        if "o_solimp" in patches:
            model.opt.o_solimp[:] = patches["o_solimp"]
        model.opt.o_margin = float(model.geom_margin.max())


def flicker_fraction(contact) -> float:
    """Among the ticks in contact, the fraction whose contact state differs from the previous tick's."""
    import numpy as np

    c = np.asarray(contact, dtype=bool)
    n = int(c.sum())
    if n == 0:
        return 0.0
    made = c[1:] & ~c[:-1]
    return float((int(made.sum()) + int(c[0])) / n)


def pair_flicker(masks) -> float:
    """New contacts per contact tick: ``masks`` (n,) per-tick bit masks of the peg/board geom pairs in contact
    (:meth:`~shared_control.sim.world.World.contact_pairs`). Each pair that is in contact on a tick and was not
    on the tick before counts as one new contact (a pair in contact on the first tick too); divided by the
    ticks with any contact. 0 for unbroken contacts, 1 when a single pair's contacts last one tick each."""
    prev, new, ticks = 0, 0, 0
    for m in masks:
        m = int(m)
        if m:
            ticks += 1
            new += bin(m & ~prev).count("1")
        prev = m
    return new / ticks if ticks else 0.0


def force_stats(f_env, dt: float) -> dict:
    """Peak and 99th percentile of |f_env| per tick and over a 20 ms boxcar, the flicker fraction."""
    import numpy as np

    from shared_control.metrics import HIDDEN_WINDOW_S, moving_average
    from shared_control.trial.signals import CONTACT_MIN_N

    mag = np.linalg.norm(f_env, axis=1)
    c = mag > CONTACT_MIN_N
    mag_s = np.linalg.norm(moving_average(f_env, max(1, int(round(HIDDEN_WINDOW_S / dt)))), axis=1)
    c_s = mag_s > CONTACT_MIN_N
    return {"flicker_0.1N": flicker_fraction(c), "contact_ticks_0.1N": int(c.sum()),
            "peak_N": float(mag.max()) if len(mag) else 0.0,
            "p99_N": float(np.percentile(mag[c], 99)) if c.any() else 0.0,
            "peak_smoothed_N": float(mag_s.max()) if len(mag) else 0.0,
            "p99_smoothed_N": float(np.percentile(mag_s[c_s], 99)) if c_s.any() else 0.0}


class _Probe:
    """Wraps ``world.step``: CPU time per call, deepest penetration and contact state after each tick."""

    def __init__(self, world) -> None:
        self.world, self._step = world, world.step
        self.cpu_s, self.ticks, self.max_pen_m = 0.0, 0, 0.0
        self.masks: list[int] = []
        world.step = self.step

    def step(self, n: int = 1) -> None:
        t = time.process_time()
        self._step(n)
        self.cpu_s += time.process_time() - t
        self.ticks += n
        d = self.world.data
        if d.ncon:
            self.max_pen_m = max(self.max_pen_m, -float(d.contact.dist[: d.ncon].min()))
        self.masks.append(self.world.contact_pairs())


def press(settings, patches: dict) -> dict:
    """The 0.15 mm pressing test: deepest penetration (impact), penetration and force at rest."""
    from shared_control.sim.insertion import run_insertion
    from shared_control.sim.params import Scene, Taskboard
    from shared_control.sim.world import World

    scene = Scene(taskboard=Taskboard(clearance_m=0.00015), contact=settings, start_height_m=0.005)
    w = World(scene)
    patch_model(w.model, patches)
    r = run_insertion(scene, 0.0, world=w)
    return {"outcome": r.outcome, "impact_pen_um": 1e6 * r.max_penetration_m, "rest_pen_um": 1e6 * w.penetration_m(),
            "impact_peak_N": r.peak_force_N, "rest_force_N": r.axial_force_N, "noise_N": r.force_noise_N}


def pressed_world(settings, patches: dict):
    """A World of the pressing test, after the insertion: the peg at rest on the floor, 15 N."""
    from shared_control.sim.insertion import run_insertion
    from shared_control.sim.params import Scene, Taskboard
    from shared_control.sim.world import World

    scene = Scene(taskboard=Taskboard(clearance_m=0.00015), contact=settings, start_height_m=0.005)
    w = World(scene)
    patch_model(w.model, patches)
    run_insertion(scene, 0.0, world=w, settle_s=0.2, window_s=0.05)
    return w


def time_pressed(worlds: dict, ticks: int = 500, repeats: int = 15) -> dict:
    """Median CPU time [us] of one ``World.step`` pressed on the floor, the settings taking turns block by block."""
    import mujoco
    import numpy as np

    kind = mujoco.mjtState.mjSTATE_INTEGRATION
    saved = {}
    for n, w in worlds.items():
        st = np.empty(mujoco.mj_stateSize(w.model, kind))
        mujoco.mj_getState(w.model, w.data, st, kind)
        saved[n] = st
    times: dict = {n: [] for n in worlds}
    for _ in range(repeats):
        for n, w in worlds.items():
            mujoco.mj_setState(w.model, w.data, saved[n], kind)
            mujoco.mj_forward(w.model, w.data)
            t = time.process_time()
            w.step(ticks)
            times[n].append((time.process_time() - t) / ticks)
    return {n: 1e6 * float(np.median(v)) for n, v in times.items()}


def slide(settings, patches: dict, offset_m: float = 0.001) -> dict:
    """The peg guided in by the 1 mm chamfer from ``offset_m`` off the axis, sliding down a wall."""
    import numpy as np

    from shared_control.sim.insertion import run_insertion
    from shared_control.sim.params import Scene, Taskboard
    from shared_control.sim.world import World

    scene = Scene(taskboard=Taskboard(clearance_m=0.0005, chamfer_m=0.001), contact=settings, start_height_m=0.005)
    rec: list = []
    masks: list = []

    class RecordingWorld(World):  # the environment force and the pairs in contact after every tick
        def step(self, n: int = 1) -> None:
            for _ in range(n):
                super().step()
                rec.append(self.environment_wrench()[:3])
                masks.append(self.contact_pairs())

    w = RecordingWorld(scene)
    patch_model(w.model, patches)
    r = run_insertion(scene, offset_m, world=w, settle_s=0.1, window_s=0.05)
    f = np.array(rec)
    depth_ok = r.outcome == "inserted"
    out = force_stats(f, w.dt_s)
    out["flicker"] = pair_flicker(masks)
    out["contact_ticks"] = sum(1 for m in masks if m)
    out["outcome"] = r.outcome
    out["ok"] = depth_ok
    return out


def trial(settings, patches: dict, scenario: str, operator: str, gains: str, seed: int) -> dict:
    """One trial with the scenario's contact replaced; flicker, peaks, penetration, step cost."""
    from shared_control.scenario import load_scenario
    from shared_control.trial import build_components, run_trial

    sc = load_scenario(scenario).with_gains(gains).with_seed(seed)
    from shared_control.paths import OPERATORS_DIR

    sc = sc.with_operator(OPERATORS_DIR / f"{operator}.toml")
    sc = dataclasses.replace(sc, scene=dataclasses.replace(sc.scene, contact=settings))
    comp = build_components(sc)
    patch_model(comp.world.model, patches)
    probe = _Probe(comp.world)
    res = run_trial(sc, components=comp)
    sig = res.signals
    out = force_stats(sig["f_env"], sc.tick_s)
    out["flicker"] = pair_flicker(probe.masks)
    out["contact_ticks"] = sum(1 for m in probe.masks if m)
    m = res.metrics
    out.update({"status": res.status, "task_time_s": m.get("task_time_s"), "max_pen_um": 1e6 * probe.max_pen_m,
                "step_cpu_us": 1e6 * probe.cpu_s / max(1, probe.ticks), "ticks": probe.ticks,
                "hidden_mean_N": m.get("hidden_mean_N"), "hidden_smoothed_mean_N": m.get("hidden_smoothed_mean_N")})
    return out


def coulomb(settings) -> dict:
    """The 1 kg box on the board material (:mod:`shared_control.sim.coulomb`): slip from 88 mm/s, creep under
    0.8 mu m g, friction / normal pulled at 5, 10 and 20 mm/s."""
    from shared_control.sim import coulomb as C

    s = C.slip_stop(0.088, settings)
    c = C.creep(0.8, settings)
    ratios = {f"{1e3 * v:g}mm_s": C.sliding_ratio(v, settings)["ratio"] for v in (0.005, 0.01, 0.02)}
    return {"stop_ms": None if s["stop_s"] is None else 1e3 * s["stop_s"],
            "arrest_ms": None if s["arrest_s"] is None else 1e3 * s["arrest_s"], "coulomb_ms": 1e3 * s["coulomb_s"],
            "creep_um_s": 1e6 * c["creep_m_s"], "ratio": ratios}


#: The sensor-bandwidth check's target: the hidden force through the sensor variants within 30 % of each other.
BANDWIDTH_SPREAD_MAX = 0.30


def parse_cutoffs(text: str) -> list[float]:
    """``--sensor-cutoffs``: comma-separated cut-offs [Hz], each finite and > 0 (at least one)."""
    from shared_control.errors import InputError

    try:
        out = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        out = []
    if not out or not all(math.isfinite(v) and v > 0.0 for v in out):
        raise InputError(f"--sensor-cutoffs {text!r}: expected comma-separated cut-off frequencies in Hz, each > 0 "
                         "(e.g. 100,300)")
    return out


def sensor_bandwidth(cutoffs: list[float], seed: int = 1, scenario: str = "lab_6dof", operator: str = "careful_expert",
                     gains: str = "none", time_limit_s: float | None = None) -> dict:
    """The hidden force of one trial through the default F/T sensor and through variants at ``cutoffs`` [Hz].

    The same trial (``scenario`` with ``gains`` and ``operator``, ``seed``; ``time_limit_s`` shortens
    it) runs once per sensor, both F/T sensors (wrist and taskboard) replaced by
    :data:`~shared_control.sensing.ft_sensor.MINI45_SI_145_5` ``.with_cutoff(hz)``: the sensor feeds
    the master, so each variant is its own trial. Per sensor: ``hidden_mean_N`` (the metric of
    :mod:`shared_control.metrics`, through that sensor), the sensed peak, task time and status.
    ``spread`` = (largest - smallest) / smallest ``hidden_mean_N``; ``ok`` when below
    :data:`BANDWIDTH_SPREAD_MAX`.
    """
    from shared_control.errors import InputError
    from shared_control.paths import OPERATORS_DIR
    from shared_control.scenario import load_scenario
    from shared_control.sensing.ft_sensor import MINI45_SI_145_5
    from shared_control.trial import build_components, run_trial

    sc = load_scenario(scenario).with_gains(gains).with_seed(seed).with_operator(OPERATORS_DIR / f"{operator}.toml")
    if time_limit_s is not None:
        sc = dataclasses.replace(sc, time_limit_s=float(time_limit_s))
    rows: list[dict[str, Any]] = []
    for label, spec in [("default", MINI45_SI_145_5)] + [(f"{c:g} Hz", MINI45_SI_145_5.with_cutoff(c)) for c in cutoffs]:
        res = run_trial(sc, components=build_components(sc, ft_sensor=spec))
        m = res.metrics
        rows.append({"sensor": label, "cutoff_hz": spec.cutoff_hz, "hidden_mean_N": m.get("hidden_mean_N"),
                     "hidden_impulse_Ns": m.get("hidden_impulse_Ns"), "f_env_peak_N": m.get("f_env_peak_N"),
                     "task_time_s": m.get("task_time_s"), "status": res.status})
    raw = [r["hidden_mean_N"] for r in rows]
    if any(v is None or not v > 0.0 for v in raw):
        raise InputError(f"sensor bandwidth check: the {scenario} trial ({operator}, gains {gains}, seed {seed}) has no "
                         f"hidden force through some sensor (hidden_mean_N {raw}); choose a trial with contact")
    h = [float(v) for v in raw]
    spread = (max(h) - min(h)) / min(h)
    return {"scenario": scenario, "operator": operator, "gains": gains, "seed": seed, "time_limit_s": sc.time_limit_s,
            "rows": rows, "spread": spread, "target": BANDWIDTH_SPREAD_MAX, "ok": spread < BANDWIDTH_SPREAD_MAX}


def _main_bandwidth(args: argparse.Namespace) -> int:
    res = sensor_bandwidth(parse_cutoffs(args.sensor_cutoffs), seed=args.seed)
    out = Path(args.out)
    write_result(out, "contact_sensor.json", json.dumps(res, indent=1))
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    print(f"bench contact --sensor-cutoffs: {res['scenario']}, {res['operator']}, gains {res['gains']}, seed {res['seed']}; "
          "both F/T sensors replaced, one trial per sensor")
    print(f"  {'sensor':<10} {'cut-off Hz':>10} {'hidden_mean_N':>14} {'sensed peak N':>14} {'task time s':>12}  status")
    for r in res["rows"]:
        tt = "-" if r["task_time_s"] is None else f"{r['task_time_s']:.2f}"
        print(f"  {r['sensor']:<10} {r['cutoff_hz']:10.0f} {r['hidden_mean_N']:14.4f} {r['f_env_peak_N']:14.2f} {tt:>12}"
              f"  {r['status']}")
    print(f"  spread (largest - smallest) / smallest: {100 * res['spread']:.1f} % (target < {100 * res['target']:.0f} %: "
          f"{'met' if res['ok'] else 'MISSED'})")
    return 0


def _settings_list(args) -> list[tuple[str, dict]]:
    from shared_control.errors import InputError

    out = []
    for name in args.preset or (["current"] if not args.setting and not args.solref and not args.solimp else []):
        if name not in PRESETS:
            raise InputError(f"--preset {name!r}: unknown; known: {', '.join(PRESETS)}")
        out.append((name, dict(PRESETS[name])))
    out += [parse_setting(s) for s in args.setting]
    flags = {k: getattr(args, k) for k in ("solref", "solimp", "margin", "gap", "impratio", "noslip", "integrator")}
    if any(v is not None for v in flags.values()):
        spec = " ".join(f"{k}={v}" for k, v in flags.items() if v is not None)
        out.append(parse_setting(f"name=custom {spec}"))
    if "current" not in [n for n, _ in out]:
        out.insert(0, ("current", {}))
    return out


def main(args: argparse.Namespace) -> int:
    check_writable_folder("--out", args.out)  # before any work: the results go there
    import mujoco
    import numpy as np

    from shared_control.errors import InputError

    if args.sensor_cutoffs is not None:
        return _main_bandwidth(args)
    settings = [(name, *make_settings(over), over) for name, over in _settings_list(args)]
    if args.trials == "all":
        cases = list(TRIALS)
    elif args.trials == "none":
        cases = []
    else:
        try:
            cases = [TRIALS[int(i)] for i in args.trials.split(",")]
        except (ValueError, IndexError):
            raise InputError(f"--trials {args.trials!r}: expected all, none or indices in 0..{len(TRIALS) - 1}") from None
    results = {"mujoco": mujoco.__version__, "seed": args.seed, "clock": "process CPU time",
               "settings": {n: {"overrides": {k: list(v) if isinstance(v, tuple) else v for k, v in o.items()},
                                "contact": dataclasses.asdict(cs), "patches": p} for n, cs, p, o in settings}}
    rows: dict[str, dict[str, Any]] = {n: {"press": press(cs, p), "slide": slide(cs, p), "coulomb": coulomb(cs),
                                           "trials": []} for n, cs, p, _ in settings}
    worlds = {n: pressed_world(cs, p) for n, cs, p, _ in settings}
    for n, us in time_pressed(worlds).items():
        rows[n]["press"]["step_cpu_us"] = us
    for case in cases:  # settings take turns, trial by trial
        for n, cs, p, _ in settings:
            r = trial(cs, p, *case, args.seed)
            r["case"] = "/".join(case)
            rows[n]["trials"].append(r)
    for row in rows.values():
        tr = row["trials"]
        if tr:
            row["summary"] = {
                "flicker_max": max(t["flicker"] for t in tr), "flicker_mean": float(np.mean([t["flicker"] for t in tr])),
                "max_pen_um": max(t["max_pen_um"] for t in tr), "peak_N": max(t["peak_N"] for t in tr),
                "peak_smoothed_N": max(t["peak_smoothed_N"] for t in tr),
                "successes": sum(t["status"] == "success" for t in tr), "trials": len(tr),
                "step_cpu_us": float(np.sum([t["step_cpu_us"] * t["ticks"] for t in tr]) / np.sum([t["ticks"] for t in tr])),
            }
    results["rows"] = rows
    out = Path(args.out)
    write_result(out, "contact.json", json.dumps(results, indent=1))
    if args.json:
        print(json.dumps(results, indent=1))
    else:
        _print_table(results)
    return 0


def _print_table(results: dict) -> None:
    rows = results["rows"]
    base = rows.get("current", {}).get("summary", {}).get("step_cpu_us")
    print(f"bench contact: MuJoCo {results['mujoco']}, seed {results['seed']}, cost = CPU time of World.step")
    base_p = rows.get("current", {}).get("press", {}).get("step_cpu_us")
    print(f"{'setting':<22} {'press: impact/rest um, F N':>27} {'us/tick':>8} {'x cur':>5} {'slide flick':>11} | "
          f"{'trials: flicker max/mean':>24} {'pen um':>7} {'peak N':>7} {'20ms N':>7} {'succ':>5} {'us/tick':>8} {'x cur':>6}")
    for n, row in rows.items():
        pr, sl, s = row["press"], row["slide"], row.get("summary")
        left = (f"{n:<22} {pr['impact_pen_um']:8.1f} {pr['rest_pen_um']:6.2f} {pr['rest_force_N']:6.2f} {pr['outcome'][:4]:>4}"
                f" {pr['step_cpu_us']:8.1f} {pr['step_cpu_us'] / base_p:5.2f}"
                f" {sl['flicker']:6.3f} {sl['outcome'][:4]:>4} |")
        if s is None:
            print(left)
            continue
        rel = s["step_cpu_us"] / base if base else float("nan")
        print(f"{left} {s['flicker_max']:11.3f} {s['flicker_mean']:11.3f} {s['max_pen_um']:7.1f} {s['peak_N']:7.1f} "
              f"{s['peak_smoothed_N']:7.1f} {s['successes']:>2}/{s['trials']:<2} {s['step_cpu_us']:8.1f} {rel:6.2f}")
    print(f"\nCoulomb, 1 kg box on the board material: {'setting':<22} {'stop/arrest ms':>14} {'(Coulomb)':>9} "
          f"{'creep um/s @0.8mu':>17} {'f/n @5,10,20 mm/s':>22}")
    for n, row in rows.items():
        co = row["coulomb"]
        st = "-" if co["stop_ms"] is None else f"{co['stop_ms']:.0f}"
        ar = "-" if co["arrest_ms"] is None else f"{co['arrest_ms']:.0f}"
        rr = " ".join(f"{v:.4f}" for v in co["ratio"].values())
        print(f"{'':<41} {n:<22} {st:>6}/{ar:<7} {co['coulomb_ms']:9.1f} {co['creep_um_s']:17.3g} {rr:>22}")
    cases = [t["case"] for t in next(iter(rows.values()))["trials"]]
    for i, case in enumerate(cases):
        print(f"\n{case}: {'setting':<22} {'flicker':>7} {'peak N':>7} {'p99 N':>7} {'20ms pk':>7} {'20ms p99':>8} "
              f"{'pen um':>7} {'status':>8} {'time s':>7} {'hidden/smooth N':>16} {'us/tick':>8}")
        for n, row in rows.items():
            t = row["trials"][i]
            tt = "-" if t["task_time_s"] is None else f"{t['task_time_s']:.2f}"
            print(f"{'':<{len(case) + 1}} {n:<22} {t['flicker']:7.3f} {t['peak_N']:7.1f} {t['p99_N']:7.1f} "
                  f"{t['peak_smoothed_N']:7.1f} {t['p99_smoothed_N']:8.1f} {t['max_pen_um']:7.1f} {t['status']:>8} {tt:>7} "
                  f"{t['hidden_mean_N']:7.3f}/{t['hidden_smoothed_mean_N']:<8.3f} {t['step_cpu_us']:8.1f}")
