"""Real-time factor of the default trial (no camera images) against bare physics on the same model.

In one process, after the same trial once untimed (every compiled kernel loaded): the default
scenario's trial (scenarios/lab_6dof.toml unless --scenario; the loop of
shared_control.trial.loop timed alone, after the components are built) and, on a fresh World of
the same scene, the same number of ticks of bare ``mj_step`` (controls held) and of ``World.step``
(arm 2's impedance law and arm 1's camera servo). Real-time factor = simulated time / time spent;
the ratio trial / bare says what the loop costs beyond the physics. Bare ``mj_step`` from the
model's initial state steps in free air; the trial's peg spends part of its time in contact, where
MuJoCo's own step costs more. So a second figure, beside the first: bare ``mj_step`` replayed over
the trial's own states (MuJoCo's integration state, ``mj_getState`` with ``mjSTATE_INTEGRATION``:
positions, velocities, controls, applied forces, the solver's warm start, kept after the world's
step on every tick the loop calls perception, i.e. every 10th tick by default, during the untimed
trial), each set (``mj_setState``) and stepped once, the time of the sets alone subtracted, and the
trial's ratio to that; and ``World.step`` (one tick, called from Python) on the same states
(``World.set_state``: the controller's and the friction's state too), what the world's step
costs on them beside MuJoCo's own. --repeats runs everything again (the medians are reported). Timings on a
shared machine vary with its load; --cpu-time counts this process's CPU time only.

``--friction native,bristle`` compares friction models in one process instead: the same trial with
each ``ContactSettings.friction_model`` in turn (the models take turns, repeat by repeat, so the
machine's load hits them alike), each on its own trajectory. Per model: the loop's cost per tick,
``World.step``'s cost per tick split into ticks in contact and ticks without (MuJoCo's contact list
after the tick; the per-call timer adds the same to both models) and the fraction of ticks in
contact; the whole tick's ratio to the first model is the figure that counts (a model that changes
how long the peg stays in contact changes the mix as well as the per-tick cost). There the loop
steps every tick through ``World.step`` (its compiled runs off, ``TrialLoop.compiled_runs``), so
that each step can be timed: its cost per tick is the per-tick path's, above the default loop's.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from shared_control.checks import check_writable_folder, write_result

COMMAND = "bench trial"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="lab_6dof", help="scenario file or name (default: %(default)s)")
    parser.add_argument("--gains", default=None, help="guidance mode (default: the scenario's)")
    parser.add_argument("--operator", default=None, help="operator profile file (default: the scenario's)")
    parser.add_argument("--seed", type=int, default=None, help="seed (default: the scenario's)")
    parser.add_argument("--repeats", type=int, default=1, help="trials (and physics blocks) to time (default: %(default)s)")
    parser.add_argument("--cpu-time", action="store_true", help="CPU time of this process instead of wall time")
    parser.add_argument("--breakdown", action="store_true",
                        help="also time each component's per-tick Python calls (the operator's act on the ticks "
                             "its decisions run, perception on the ticks it has something to do) and the loop's "
                             "estimate hand-over (wrapped timers, which add their own cost; the rest is the world's "
                             "steps, the compiled tick with the video channel and the operator's compiled step, "
                             "the compiled runs of both on the ticks without Python, and the loop's own Python)")
    parser.add_argument("--friction", default=None,
                        help="compare friction models in one run, e.g. native,bristle (module docstring)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--out", default="logs/bench", help="folder for trial.json (default: %(default)s)")


#: The per-tick calls timed by --breakdown: (component attribute, method names).
#: (World.step is not wrapped: a wrapped step would be called on every tick, the loop's compiled runs
#: off; it is in the rest with the runs.)
BREAKDOWN = (("operator", ("act",)), ("master", ("step", "pose_measured")), ("world", ("set_setpoint",)),
             ("perception", ("tick",)), ("guidance", ("update", "wrench", "axial_force", "alignment")))
#: The loop's own Python steps timed by --breakdown (:class:`~shared_control.trial.loop.TrialLoop` methods): an
#: estimator output's hand-over to the guidance and its record (100 Hz). (The video channel and, on the
#: ticks its decisions have nothing to do, the operator's compiled step run inside the compiled tick.)
LOOP_BREAKDOWN = ("take_estimate",)


def _wrap(comp, clock, totals: dict, loop=None) -> None:
    for attr, names in (*BREAKDOWN, *((("loop", LOOP_BREAKDOWN),) if loop is not None else ())):
        obj = loop if attr == "loop" else getattr(comp, attr)
        for name in names:
            fn = getattr(obj, name, None)
            if fn is None:
                continue
            key = f"{attr}.{name}"
            totals.setdefault(key, 0.0)

            def timed(*a, _fn=fn, _key=key, **kw):
                t = clock()
                try:
                    return _fn(*a, **kw)
                finally:
                    totals[_key] += clock() - t
                    totals["_calls"] += 1

            setattr(obj, name, timed)


def measure(scenario, repeats: int = 1, cpu: bool = False, breakdown: bool = False) -> dict:
    """Time the trial loop, bare mj_step and World.step for the same ticks; see the module docstring.

    The same trial runs once first, untimed, so that every compiled kernel is loaded (or compiled)
    before anything is timed: kernels first called at the first contact are compiled then, which a
    short warm-up before any contact would leave inside the first timed trial.
    """
    import mujoco

    from shared_control.sim.world import World
    from shared_control.trial import build_components
    from shared_control.trial.loop import TrialLoop

    clock = time.process_time if cpu else time.perf_counter
    states = trial_states(TrialLoop(scenario, build_components(scenario)))
    rows = []
    totals: dict[str, float] = {"_calls": 0}
    for _ in range(max(1, repeats)):
        comp = build_components(scenario)
        loop = TrialLoop(scenario, comp)
        if breakdown:
            _wrap(comp, clock, totals, loop)
        t = clock()
        status, _ = loop.run()
        t_trial = clock() - t
        ticks = loop.signals.used
        w = World(scenario.scene)
        m, d = w.model, w.data
        t = clock()
        for _k in range(ticks):
            mujoco.mj_step(m, d)
        t_bare = clock() - t
        w2 = World(scenario.scene)
        t = clock()
        w2.step(ticks)
        t_world = clock() - t
        us_replay, in_contact = replay_bare(m, states, clock)
        us_world_replay = replay_world(scenario.scene, states, clock)
        sim = ticks * scenario.tick_s
        rows.append({"status": status, "ticks": ticks, "rtf_trial": sim / t_trial, "rtf_bare": sim / t_bare,
                     "rtf_world": sim / t_world, "ratio_trial_over_bare": t_trial / t_bare,
                     "us_per_tick_trial": 1e6 * t_trial / ticks, "us_per_tick_bare": 1e6 * t_bare / ticks,
                     "us_per_step_bare_replay": us_replay, "ratio_trial_over_bare_replay": 1e6 * t_trial / ticks / us_replay,
                     "replay_contact_fraction": in_contact, "us_per_step_world_replay": us_world_replay,
                     "compiled_fraction": loop.compiled_ticks / ticks})
    out = {k: statistics.median(r[k] for r in rows) for k in rows[0] if k != "status"}
    out["statuses"] = [r["status"] for r in rows]
    out["replay_states"] = len(states)
    if breakdown:
        n_ticks = sum(r["ticks"] for r in rows)
        calls = totals.pop("_calls")
        out["breakdown_us_per_tick"] = {k: 1e6 * v / n_ticks for k, v in totals.items()}
        t = clock()
        for _ in range(10000):
            clock()
        out["timer_us_per_tick"] = 2 * calls / n_ticks * 1e6 * (clock() - t) / 10000  # two reads a timed call
    out["clock"] = "cpu" if cpu else "wall"
    return out


def trial_states(loop) -> list:
    """Run ``loop``'s trial (untimed) and return the world's state (``World.state``: MuJoCo's
    integration state, the controller's record, the friction's state) after its step on every tick
    the loop calls ``perception.tick``."""
    w, perc = loop.world, loop.perception
    states: list = []
    inner = perc.tick

    def tick(t: int, _inner=inner) -> None:
        states.append(w.state())
        _inner(t)

    perc.tick = tick
    loop.run()
    return states


def _replay(states: list, set_state, step, clock, passes: int) -> float:
    """The time of one ``step()`` [us] after ``set_state(s)`` for each of ``states``, ``passes`` times,
    less the time of the sets alone."""
    t_both = t_set = 0.0
    for _ in range(passes):
        t = clock()
        for s in states:
            set_state(s)
            step()
        t_both += clock() - t
        t = clock()
        for s in states:
            set_state(s)
        t_set += clock() - t
    return 1e6 * (t_both - t_set) / max(1, passes * len(states))


def replay_bare(model, states: list, clock, passes: int = 3) -> tuple[float, float]:
    """Bare ``mj_step`` on ``model`` from the MuJoCo state of each of ``states`` (:func:`trial_states`):
    ``(us, in_contact)``, the time of one step [us] and the fraction of the steps that ended with
    contacts."""
    import mujoco

    d = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION

    def set_state(s) -> None:
        mujoco.mj_setState(model, d, s[1], spec)

    def step() -> None:
        mujoco.mj_step(model, d)

    contact = 0
    for s in states:  # once untimed: the contacts, and the caches warmed alike for both loops
        set_state(s)
        step()
        contact += d.ncon > 0
    return _replay(states, set_state, step, clock, passes), contact / max(1, len(states))


def replay_world(scene, states: list, clock, passes: int = 3) -> float:
    """``World.step`` (one tick, called from Python) from each of ``states`` (:func:`trial_states`) on a
    world of ``scene``: the time of one step [us]."""
    from shared_control.sim.world import World

    w = World(scene)
    for s in states:  # once untimed, as replay_bare
        w.set_state(s)
        w.step()
    return _replay(states, w.set_state, w.step, clock, passes)


def compare_friction(scenario, models: list[str], repeats: int = 1, cpu: bool = False) -> dict:
    """The trial with each friction model in turn: loop and ``World.step`` cost per tick, in and out of contact.

    Returns ``{"models": {model: {...}}, "ratio_trial": {model: us_trial / us_trial of models[0]}}``
    with medians over ``repeats`` of ``us_per_tick_trial``, ``us_step_contact``, ``us_step_free``,
    ``contact_fraction`` and the trial's status.
    """
    import dataclasses

    from shared_control.trial import build_components
    from shared_control.trial.loop import TrialLoop

    clock = time.process_time if cpu else time.perf_counter

    def variant(model: str):
        return dataclasses.replace(scenario, scene=dataclasses.replace(
            scenario.scene, contact=dataclasses.replace(scenario.scene.contact, friction_model=model)))

    scs = {m: variant(m) for m in models}
    for m in models:  # every compiled kernel loaded before anything is timed (see measure)
        TrialLoop(scs[m], build_components(scs[m])).run()
    rows: dict[str, list[dict]] = {m: [] for m in models}
    for _ in range(max(1, repeats)):
        for m in models:
            comp = build_components(scs[m])
            loop = TrialLoop(scs[m], comp)
            w = comp.world
            inner = w.step
            acc = [0.0, 0.0, 0, 0]  # time in contact, time free, ticks in contact, ticks free

            def step(n: int = 1, _inner=inner, _d=w.data, _acc=acc) -> None:
                t0 = clock()
                _inner(n)
                dt = clock() - t0
                if _d.ncon:
                    _acc[0] += dt
                    _acc[2] += n
                else:
                    _acc[1] += dt
                    _acc[3] += n

            w.step = step  # type: ignore[method-assign]
            loop.compiled_runs = False  # every tick through World.step, so that each step is timed
            t = clock()
            status, _ = loop.run()
            t_trial = clock() - t
            ticks = loop.signals.used
            rows[m].append({"status": status, "ticks": ticks, "us_per_tick_trial": 1e6 * t_trial / ticks,
                            "us_step_contact": 1e6 * acc[0] / max(1, acc[2]),
                            "us_step_free": 1e6 * acc[1] / max(1, acc[3]),
                            "contact_fraction": acc[2] / max(1, acc[2] + acc[3])})
    out: dict = {"models": {}, "clock": "cpu" if cpu else "wall", "repeats": max(1, repeats)}
    for m, rs in rows.items():
        o = {k: statistics.median(r[k] for r in rs) for k in rs[0] if k != "status"}
        o["statuses"] = [r["status"] for r in rs]
        out["models"][m] = o
    base = out["models"][models[0]]["us_per_tick_trial"]
    out["ratio_trial"] = {m: o["us_per_tick_trial"] / base for m, o in out["models"].items()}
    return out


def _main_friction(args: argparse.Namespace, sc) -> int:
    from shared_control.errors import ScenarioError

    models = [m.strip() for m in args.friction.split(",") if m.strip()]
    bad = [m for m in models if m not in ("native", "bristle")]
    if bad or not models:
        raise ScenarioError(f"--friction {args.friction!r}: expected a comma-separated list of native, bristle")
    res = compare_friction(sc, models, args.repeats, args.cpu_time)
    res["scenario"], res["gains"] = sc.name, sc.guidance.mode
    out = Path(args.out)
    write_result(out, "trial_friction.json", json.dumps(res, indent=1))
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    print(f"bench trial --friction: {sc.name}, gains {sc.guidance.mode}, {res['clock']} clock, "
          f"{res['repeats']} repeat(s), medians")
    print(f"  {'model':<8} {'trial us/tick':>13} {'x ' + models[0]:>9} {'World.step in contact':>22} {'free':>7} "
          f"{'in contact':>10}  status")
    for m, o in res["models"].items():
        print(f"  {m:<8} {o['us_per_tick_trial']:13.1f} {res['ratio_trial'][m]:9.2f} {o['us_step_contact']:19.1f} us "
              f"{o['us_step_free']:7.1f} {100 * o['contact_fraction']:9.1f} %  {', '.join(o['statuses'])}")
    return 0


def main(args: argparse.Namespace) -> int:
    check_writable_folder("--out", args.out)  # before any work: the results go there
    from shared_control.errors import ScenarioError
    from shared_control.scenario import load_scenario

    if args.repeats < 1:
        raise ScenarioError(f"--repeats {args.repeats}: expected a whole number >= 1")
    sc = load_scenario(args.scenario)
    if args.gains:
        sc = sc.with_gains(args.gains)
    if args.seed is not None:
        sc = sc.with_seed(args.seed)
    if args.operator:
        sc = sc.with_operator(args.operator)
    if args.friction:
        return _main_friction(args, sc)
    res = measure(sc, args.repeats, args.cpu_time, args.breakdown)
    res["scenario"] = sc.name
    res["gains"] = sc.guidance.mode
    out = Path(args.out)
    write_result(out, "trial.json", json.dumps(res, indent=1))
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    print(f"bench trial: {sc.name}, gains {sc.guidance.mode}, {res['ticks']:.0f} ticks, {res['clock']} clock, "
          f"trial status {', '.join(res['statuses'])}")
    print(f"  trial loop     {res['us_per_tick_trial']:9.1f} us/tick  {res['rtf_trial']:7.2f}x real time")
    print(f"  World.step                        {res['rtf_world']:7.2f}x real time")
    print(f"  bare mj_step   {res['us_per_tick_bare']:9.1f} us/tick  {res['rtf_bare']:7.2f}x real time")
    print(f"  trial / bare   {res['ratio_trial_over_bare']:.2f}x the physics' cost (bare mj_step from the initial "
          "state: free air)")
    print(f"  bare mj_step on the trial's own states {res['us_per_step_bare_replay']:6.1f} us/step "
          f"({res['replay_states']} states, {100 * res['replay_contact_fraction']:.1f} % in contact after the step)")
    print(f"  trial / bare on the trial's states  {res['ratio_trial_over_bare_replay']:.2f}x")
    print(f"  World.step on the trial's own states {res['us_per_step_world_replay']:6.1f} us/step (one tick called from "
          f"Python: {res['us_per_step_world_replay'] / res['us_per_step_bare_replay']:.2f}x bare mj_step on them)")
    print(f"  ticks in compiled runs  {100 * res['compiled_fraction']:.1f} % (the world's step and the compiled tick "
          "in one call, no Python between)")
    if args.breakdown:
        rest = res["us_per_tick_trial"]
        b = dict(res["breakdown_us_per_tick"])
        for k, v in b.items():
            if v == 0.0:
                continue  # not called by this loop (the compiled tick does it)
            note = "  (the ticks its decisions run; its compiled step on the others is in the rest)" if k == "operator.act" else ""
            print(f"    {k:<24} {v:8.1f} us/tick{note}")
            rest -= v
        print(f"    {'loop (the rest)':<24} {rest:8.1f} us/tick  (the world's steps, the compiled tick with the video and "
              f"the operator's compiled step, in compiled runs or called from Python, and the loop's Python; of the "
              f"total, about {res['timer_us_per_tick']:.1f} us/tick are the timers' own)")
    return 0
