"""How far the ringing flag moves the default study's headline, and who feeds its rings (``bench ring``).

The trials of ``shared-control demo`` (:mod:`shared_control.commands.demo`: the fixed gains of
``--tune-grid`` on the training seeds ``--train-seeds``, then none, precision and the tuned fixed
gain on the held-out seeds 1..``--trials``, every operator profile that fits the scenario's master)
are each run once, as the study runs them, and their ring figures are kept for every sustain of
``--sustains`` (:func:`ring_figures`): the band-passed taskboard force and peg speed held over it
(``osc_force_rms_N``, ``osc_velocity_rms_m_per_s`` at that sustain), and, over the span that holds
the force's figure, the ring's frequency, the band power the hand and the master's motor put into
the handle and how much more the handle moves at that frequency than the hand's own command. The
flag is a function of these figures, so each setting is scored from the stored trials without
running them again (:func:`scored`): the flag off; the shipped rule
(:data:`shared_control.metrics.RING_RULE`) with its force limit at each of ``--forces`` held over
each of ``--sustains``; the shipped rule counting only rings the motor feeds (``motor_W >
hand_W``: a ring the hand drives is behaviour, not the loop's). Each setting re-decides every
trial's success (:func:`shared_control.metrics.stability_verdict` with that rule; the energy and
rating flags stay), tunes the fixed gain on the training trials by the study's rule
(:func:`shared_control.study.tuning.select_best`, bootstrap shares from
:func:`~shared_control.study.tuning.bootstrap_choice`) and compares precision with the gain it
picks on the held-out seeds (:func:`shared_control.study.headline.headline`'s numbers: paired
success and hidden-force differences, 95 % intervals, Holm p).

Held out, only the fixed gains some setting picks are run, with none and precision. Every trial is
appended to ``OUT/trials.jsonl`` as it finishes and the same command resumes from it (a trial is
known by its study id, :func:`shared_control.study.design.trial_id`: a changed scenario, operator
file or gain is a new trial); a progress line counts them and names every trial the shipped flag
marks with who fed its ring. ``--limit N`` runs at most N new trials (a subset first), then scores
what is stored; ``--train-only`` stops after the training trials. The table is printed and written
to ``OUT/ring.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shared_control.checks import check_writable_folder, write_result

COMMAND = "bench ring"
#: Version of a stored trial's fields; rows of another version are run again.
ROW_VERSION = 1


def _floats(text: str, what: str) -> tuple[float, ...]:
    from shared_control.errors import InputError

    try:
        out = tuple(float(v) for v in text.split(","))
    except ValueError:
        out = ()
    if not out or not all(v > 0 for v in out) or len(set(out)) != len(out):
        raise InputError(f"{what} {text!r}: expected distinct numbers > 0 separated by commas")
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="lab_6dof", help="scenario (default: %(default)s)")
    parser.add_argument("--train-seeds", default="101-108", help="training seeds (default: %(default)s)")
    parser.add_argument("--trials", type=int, default=8, help="held-out seeds 1..N (default: %(default)s)")
    parser.add_argument("--tune-grid", default="0.1,0.2,0.3,0.5,1", help="fixed gains tried (default: %(default)s)")
    parser.add_argument("--operators", nargs="*", default=None,
                        help="operator profiles (default: every profile that fits the scenario's master)")
    parser.add_argument("--forces", default="4,5.5,8", help="force limits of the band-passed force [N] "
                        "(default: %(default)s)")
    parser.add_argument("--sustains", default="1,2,3", help="sustains [s] (default: %(default)s)")
    parser.add_argument("--out", default="logs/bench/ring", help="folder of trials.jsonl and ring.json "
                        "(default: %(default)s)")
    parser.add_argument("--limit", type=int, default=None, help="run at most this many new trials, then score")
    parser.add_argument("--train-only", action="store_true", help="run and score the training trials only")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")


# ------------------------------------------------------------------------------------- trials
def ring_figures(sig: Any, arm: Any, sustains: Sequence[float]) -> dict[str, list[float | None]]:
    """``{"S": [force, speed, hz, hand_W, motor_W, ratio], ...}`` for each sustain ``S`` [s] (its
    ``repr``): the band-passed RMS of the taskboard sensor's force [N, slave] and of the peg tip's
    speed [m/s] held for ``S`` (:func:`shared_control.metrics.band_rms_span`, as ``compute_metrics``
    takes them), and, over the span of ``window + S`` that holds the force's figure, who drives it:

    - ``hz``: the frequency of the largest band power of the force (Welch, 1 s segments);
    - ``hand_W``, ``motor_W``: the mean power the hand's force and the master's motor force put into
      the handle in the band, ``mean(F_b . v_b)`` with ``F_b``, ``v_b`` the band-passed force and the
      master's velocity (the oscillation's source feeds it, a passive hand absorbs it);
    - ``ratio``: the master's position's power spectral density at ``hz`` over that of the hand's own
      command, the anchor it pulls the handle to, ``x_c = (F_hand + k x + b v) / k`` (the hand's force
      ``F_hand = f + k (anchor - x) - b v``, :class:`~shared_control.teleop.masters.Hand6`, with the
      operator's arm stiffness ``k`` and damping ``b``; ``None`` without an arm): a handle the hand
      drives follows its command (about 1 or less), a loop's ring moves the handle alone."""
    import numpy as np
    import scipy.signal

    from shared_control.metrics import OSC_WINDOW_S, band_pass, band_rms_span

    dt = sig.tick_s
    fs = sig["w_env_sensed"][:, :3]
    v = np.diff(sig["p_peg"], axis=0) / dt
    vm, pm = sig["v_master"], sig["p_master"]
    fb, vb = band_pass(fs, dt), band_pass(vm, dt)
    p_hand = np.einsum("ij,ij->i", band_pass(sig["f_hand"], dt), vb)
    p_motor = np.einsum("ij,ij->i", band_pass(sig["f_felt"], dt), vb)
    xc = None
    if arm is not None and arm.stiffness_N_per_m > 0:
        xc = (sig["f_hand"] + arm.stiffness_N_per_m * pm + arm.damping_Ns_per_m * vm) / arm.stiffness_N_per_m
    out: dict[str, list[float | None]] = {}
    for s in sustains:
        f, k = band_rms_span(fs, dt, sustain_s=s)
        span = slice(k, k + int(round((OSC_WINDOW_S + s) / dt)))
        seg = max(2, min(int(round(1.0 / dt)), len(fb[span])))
        hz, ratio = None, None
        if len(fb[span]) >= 2:
            freq, pf = scipy.signal.welch(fb[span], fs=1.0 / dt, nperseg=seg, axis=0)
            j = int(np.argmax(pf.sum(axis=1)))
            hz = float(freq[j])
            if xc is not None:
                _, px = scipy.signal.welch(pm[span] - pm[span].mean(axis=0), fs=1.0 / dt, nperseg=seg, axis=0)
                _, pc = scipy.signal.welch(xc[span] - xc[span].mean(axis=0), fs=1.0 / dt, nperseg=seg, axis=0)
                near = slice(max(0, j - 1), j + 2)
                den = float(pc[near].sum())
                ratio = float(px[near].sum()) / den if den > 0 else None
        out[repr(float(s))] = [f, band_rms_span(v, dt, sustain_s=s)[0], hz, float(p_hand[span].mean()),
                               float(p_motor[span].mean()), ratio]
    return out


def run_row(spec: Any, sustains: Sequence[float]) -> dict[str, Any]:
    """Run the trial of a study ``spec`` (:class:`~shared_control.study.design.TrialSpec`) as
    :func:`shared_control.trial.run_trial` does, and return its stored row: the loop's own end
    (``loop_status``, ``success_tick``), the metrics under the shipped flag and :func:`ring_figures`."""
    from shared_control.metrics import compute_metrics
    from shared_control.trial import build_components
    from shared_control.trial.loop import TrialLoop

    t0, c0 = time.perf_counter(), time.process_time()
    sc = spec.scenario
    comp = build_components(sc)
    loop = TrialLoop(sc, comp)
    status, reason = loop.run()
    metrics = compute_metrics(loop.signals, sc, loop.success_tick, status)
    figs = ring_figures(loop.signals, getattr(comp.operator, "arm", None), sustains)
    return {"version": ROW_VERSION, "trial_id": spec.trial_id, "gains": spec.gains, "operator": spec.operator,
            "seed": spec.seed, "loop_status": status, "loop_reason": reason, "success_tick": loop.success_tick,
            "tick_s": float(sc.tick_s), "metrics": metrics, "ring": figs,
            "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}


def read_rows(path: Path) -> dict[str, dict[str, Any]]:
    """The stored rows of ``trials.jsonl`` by trial id (the last of a repeated id; a torn last line,
    a run killed while writing, is skipped)."""
    out: dict[str, dict[str, Any]] = {}
    if not path.is_file():
        return out
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(row, dict) and row.get("version") == ROW_VERSION:
            out[row["trial_id"]] = row
    return out


def run_pending(specs: Sequence[Any], rows: dict[str, dict[str, Any]], path: Path, sustains: Sequence[float],
                label: str, *, limit: int | None, quiet: bool) -> int:
    """Run the ``specs`` not in ``rows`` (at most ``limit``), each row appended to ``path`` and added
    to ``rows`` as it finishes, with a progress line; returns how many ran."""
    from shared_control.metrics import RING_RULE
    from shared_control.study.runner import Progress

    shipped = Setting("shipped", RING_RULE)
    need = {repr(float(x)) for x in sustains}
    pending = [s for s in specs if s.trial_id not in rows or not need <= set(rows[s.trial_id]["ring"])]
    todo = pending if limit is None else pending[:max(0, limit)]
    stored = len(specs) - len(pending)
    prog = Progress(stored + len(todo), stored, label, enabled=not quiet)
    prog.update(force=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a") as fh:
        for spec in todo:
            row = run_row(spec, sustains)
            fh.write(json.dumps(row) + "\n")
            fh.flush()
            rows[spec.trial_id] = row
            status = scored(row, shipped)["status"]
            if row["metrics"].get("unstable"):
                f, v, hz, hand_w, motor_w, ratio = row["ring"][repr(float(RING_RULE.sustain_s))]
                prog.note(f"  {spec.gains} {spec.operator} seed {spec.seed}: {status}, the loop ended: {row['loop_status']} "
                          f"(band force {f:.3g} N, {hz} Hz; hand {1e3 * hand_w:+.3g} mW, motor {1e3 * motor_w:+.3g} mW "
                          f"into the handle; master / hand command {ratio if ratio is None else round(ratio, 1)})")
            prog.update(status, worker_s=row["wall_s"])
    prog.close()
    return len(todo)


# ------------------------------------------------------------------------------------ scoring
@dataclass(frozen=True)
class Setting:
    """One setting of the ringing flag: ``rule`` (a :class:`shared_control.metrics.RingRule`; ``None``:
    the flag off), ``loop_only`` (a ring counts only where the master's motor, not the hand, feeds the
    band: ``motor_W > hand_W`` of :func:`ring_figures`), and its ``label``."""

    label: str
    rule: Any
    loop_only: bool = False


def settings(forces: Sequence[float], sustains: Sequence[float]) -> list[Setting]:
    """The flag off; the shipped rule's force limit at each of ``forces`` held over each of ``sustains``
    (the speed limit as shipped); the shipped rule judging the loop only."""
    import dataclasses

    from shared_control.metrics import RING_RULE

    out = [Setting("off", None)]
    for s in sustains:
        for f in forces:
            shipped = f == RING_RULE.force_N and s == RING_RULE.sustain_s
            out.append(Setting(f"F > {f:g} N over {s:g} s" + (" (shipped)" if shipped else ""),
                               dataclasses.replace(RING_RULE, force_N=f, sustain_s=s)))
    out.append(Setting(f"F > {RING_RULE.force_N:g} N over {RING_RULE.sustain_s:g} s, loop-fed only", RING_RULE, True))
    return out


def scored(row: Mapping[str, Any], setting: Setting) -> dict[str, Any]:
    """The study record of a stored ``row`` under ``setting``: status, success and task time decided
    again by :func:`shared_control.metrics.stability_verdict` with its rule on the row's figures for the
    rule's sustain (the energy and rating flags as shipped); ``rang``: the ring flag fired."""
    from shared_control.metrics import stability_verdict

    m = dict(row["metrics"])
    rule = setting.rule
    rang = False
    if rule is not None:
        f, v, _, hand_w, motor_w, _ = row["ring"][repr(float(rule.sustain_s))]
        m.update(osc_force_rms_N=f, osc_velocity_rms_m_per_s=v)
        rang = rule.rang(f, v) and (not setting.loop_only or motor_w > hand_w)
        if not rang:
            rule = None
    why = stability_verdict(m, ring=rule)
    status = row["loop_status"]
    if why is not None and status != "failed":
        status = "failed"
    ok = status == "success" and row["success_tick"] is not None
    m.update(status=status, success=ok, unstable=1.0 if why else 0.0,
             task_time_s=(row["success_tick"] + 1) * row["tick_s"] if ok else None)
    return {"trial_id": row["trial_id"], "gains": row["gains"], "operator": row["operator"], "seed": row["seed"],
            "sweep": {}, "status": status, "metrics": m, "rang": rang}


def pick(records: Sequence[dict[str, Any]], specs: tuple[str, ...]) -> dict[str, Any]:
    """The tuning's choice on the training ``records`` (:func:`shared_control.study.tuning.select_best`),
    its bootstrap share and each candidate's successes."""
    from shared_control.study.tuning import bootstrap_choice, candidates_from_records, select_best

    cands = candidates_from_records(list(records), specs)
    best = select_best(cands).spec
    share = bootstrap_choice(records, specs)
    return {"best": best, "share": share[best],
            "candidates": {c.spec: {"n": c.n, "successes": c.successes, "task_time_s": c.task_time_s,
                                    "hidden_smoothed_mean_N": c.hidden_smoothed_mean_N} for c in cands}}


def compare(records: Sequence[Mapping[str, Any]], best: str) -> dict[str, Any] | None:
    """Precision against ``best`` and none on the held-out ``records``
    (:func:`shared_control.study.headline.headline`'s numbers), or None when one of them is missing."""
    from shared_control.study.headline import headline

    h = headline([r for r in records if r["gains"] in ("none", "precision", best)], best)
    return None if h is None else h.data


def score(rows: Mapping[str, Mapping[str, Any]], train: Sequence[Any], held: Sequence[Any] | None,
          specs: tuple[str, ...], setting: Setting) -> dict[str, Any]:
    """One setting's line: ring flags in training (trials, by gain), the pick, and the held-out comparison."""
    tr = [scored(rows[s.trial_id], setting) for s in train if s.trial_id in rows]
    out: dict[str, Any] = {"setting": setting.label, "train_trials": len(tr),
                           "train_rang": sorted(f"{r['gains']} {r['operator']} {r['seed']}" for r in tr if r["rang"])}
    if not tr:
        return out
    out.update(pick(tr, specs))
    if held is not None:
        ev = [scored(rows[s.trial_id], setting) for s in held if s.trial_id in rows]
        out["held_rang"] = sorted(f"{r['gains']} {r['operator']} {r['seed']}" for r in ev if r["rang"])
        out["held_out"] = compare(ev, out["best"])
    return out


# --------------------------------------------------------------------------------------- main
def _design(scenario: str, gains: Sequence[str], operators: Any, seeds: Sequence[int]) -> list[Any]:
    from shared_control.study.design import build_design

    specs: list[Any] = []
    for s in seeds:
        specs += build_design(scenario, gains=tuple(gains), operators=operators, trials=1, seed=s,
                              study="bench-ring").trials
    return specs


def _fmt_diff(d: Mapping[str, Any] | None, unit: str) -> str:
    if not d or d.get("mean") is None:
        return "-"
    lo, hi = d["ci"]
    ci = f" [{lo:+.3g}, {hi:+.3g}]" if lo is not None and hi is not None else ""
    p = d.get("p_holm")
    return f"{d['mean']:+.3g}{unit}{ci} (Holm {p:.2g})" if p is not None else f"{d['mean']:+.3g}{unit}{ci}"


def who_feeds(rows: Mapping[str, Mapping[str, Any]], specs: Sequence[Any]) -> list[dict[str, Any]]:
    """The trials of ``specs`` the shipped flag marks as rung, each with :func:`ring_figures` at the
    shipped sustain and whether the motor (``"loop"``) or the hand (``"hand"``) feeds the band."""
    from shared_control.metrics import RING_RULE

    shipped = Setting("shipped", RING_RULE)
    out = []
    for spec in specs:
        row = rows.get(spec.trial_id)
        if row is None or not scored(row, shipped)["rang"]:
            continue
        f, v, hz, hand_w, motor_w, ratio = row["ring"][repr(float(RING_RULE.sustain_s))]
        out.append({"trial": f"{row['gains']} {row['operator']} seed {row['seed']}", "loop_status": row["loop_status"],
                    "force_N": f, "speed_m_per_s": v, "hz": hz, "hand_W": hand_w, "motor_W": motor_w,
                    "master_over_command": ratio, "fed_by": "loop" if motor_w > hand_w else "hand"})
    return out


def table(lines: Sequence[Mapping[str, Any]]) -> str:
    """The printed table of :func:`score`'s lines."""
    out = []
    for r in lines:
        head = f"  {r['setting']}: training rings {len(r['train_rang'])} of {r['train_trials']}"
        if "best" not in r:
            out.append(head)
            continue
        c = r["candidates"]
        succ = ", ".join(f"{g} {v['successes']}/{v['n']}" for g, v in c.items())
        out.append(f"{head}; success by fixed gain {succ}; picks {r['best']} ({100 * r['share']:.0f} % of resamples)")
        h = r.get("held_out")
        if h is None:
            if "held_out" in r:
                out.append("    held out: not all of none, precision and the pick are stored")
            continue
        s = h["success"]
        vs = h["vs_best_fixed"]
        out.append(f"    held out ({h['pairs']} pairs, rings {len(r['held_rang'])}): success precision "
                   f"{s['precision']['k']}/{s['precision']['n']}, {r['best']} {s[r['best']]['k']}/{s[r['best']]['n']}, "
                   f"none {s['none']['k']}/{s['none']['n']}; precision - {r['best']}: success "
                   f"{_fmt_diff(vs.get('success'), '')}, hidden force {_fmt_diff(vs.get('hidden_mean_N'), ' N')}")
    return "\n".join(out)


def main(args: argparse.Namespace) -> int:
    check_writable_folder("--out", args.out)  # before any work: the results go there
    from shared_control.errors import InputError
    from shared_control.study.tuning import parse_train_seeds, parse_tune

    forces = _floats(args.forces, "--forces")
    sustains = _floats(args.sustains, "--sustains")
    from shared_control.metrics import RING_RULE

    sustains = tuple(dict.fromkeys((*sustains, float(RING_RULE.sustain_s))))  # the shipped one always stored
    if isinstance(args.trials, bool) or args.trials < 1:
        raise InputError(f"--trials {args.trials!r}: expected a whole number >= 1")
    if args.limit is not None and args.limit < 0:
        raise InputError(f"--limit {args.limit!r}: expected a whole number >= 0")
    train_seeds = parse_train_seeds(args.train_seeds)
    if set(train_seeds) & set(range(1, args.trials + 1)):
        raise InputError(f"--train-seeds {args.train_seeds!r}: overlaps the held-out seeds 1-{args.trials}")
    specs = parse_tune("fixed", args.tune_grid).specs
    out = Path(args.out)
    path = out / "trials.jsonl"
    rows = read_rows(path)
    train = _design(args.scenario, specs, args.operators, train_seeds)
    left = args.limit
    ran = run_pending(train, rows, path, sustains, "bench ring: training", limit=left, quiet=args.quiet)
    left = None if left is None else left - ran
    sets = settings(forces, sustains)
    held = None
    if not args.train_only:
        first = [score(rows, train, None, specs, s) for s in sets]
        picks = sorted({r["best"] for r in first if "best" in r}, key=specs.index)
        if picks and all(s.trial_id in rows for s in train):
            held = _design(args.scenario, ("none", "precision", *picks), args.operators, range(1, args.trials + 1))
            run_pending(held, rows, path, sustains, "bench ring: held out", limit=left, quiet=args.quiet)
    lines = [score(rows, train, held, specs, s) for s in sets]
    res = {"scenario": args.scenario, "train_seeds": list(train_seeds), "held_out_seeds": [1, args.trials],
           "grid": list(specs), "forces_N": list(forces), "sustains_s": list(sustains),
           "speed_limit_m_per_s": RING_RULE.speed_m_per_s, "load_average": os.getloadavg()[0],
           "cpu_s": sum(r.get("cpu_s", 0.0) for r in rows.values()), "lines": lines,
           "rings": who_feeds(rows, [*train, *(held or [])])}
    write_result(out, "ring.json", json.dumps(res, indent=1) + "\n")
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    n_train = sum(s.trial_id in rows for s in train)
    print(f"bench ring: {args.scenario}, {n_train}/{len(train)} training trials (seeds {args.train_seeds}, "
          f"{', '.join(specs)})" + ("" if held is None else f", {sum(s.trial_id in rows for s in held)}/{len(held)} "
                                    f"held out (seeds 1-{args.trials})"))
    print(table(lines))
    print(f"  rings of the shipped flag ({RING_RULE.force_N:g} N over {RING_RULE.sustain_s:g} s), who feeds the band:")
    for r in res["rings"]:
        ratio = "-" if r["master_over_command"] is None else f"{r['master_over_command']:.1f}"
        print(f"    {r['trial']} (the loop ended: {r['loop_status']}): {r['force_N']:.3g} N at {r['hz']:g} Hz; into the handle "
              f"hand {1e3 * r['hand_W']:+.3g} mW, motor {1e3 * r['motor_W']:+.3g} mW; handle / hand command {ratio}: "
              f"the {r['fed_by']}")
    print(f"  (rows in {path}; table in {out / 'ring.json'})")
    return 0
