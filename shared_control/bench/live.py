"""Benchmark a paced live session: the reference adapter over loopback UDP, 10 s of the default trial.

Starts ``shared-control device-sim`` (its own process in its own session, as from another terminal,
paced at 1 kHz by its own clock) and runs ``live SCENARIO --device udp:127.0.0.1:PORT`` paced to the wall clock for ``--seconds`` of trial
(the scenario's time limit set to it; the trial may succeed earlier; no safe stop for falling
behind the wall clock, so that the lateness is measured whatever it is), recording it, then verifies the
recording (``rerun rrd verify``). Reports the real-time factor (simulated time over wall time from
tick 0's due time), the tick lateness (mean, p99, max), the missed deadlines (ticks started a whole
tick late or more), each tick's work (wall and CPU time between two waits: a slow tick against a
tick the scheduler interrupted), the command -> state round trip, the packet counters, and the
machine's load average and CPU steal over the run and the share of a core a CPU-bound loop got
before it (:func:`cpu_share`), and first the pacer alone with 60 us of work per
tick (no trial, no adapter), since the lateness is the scheduler's as much as the code's, then the trial alone
(:func:`trial_alone`: each tick's work, wall and CPU time, with its scripted operator and not paced).
The session warms its kernels up first (:func:`~shared_control.live.trial.warm_up`) as ``live`` does.
By default both loops (and the pacer alone) ask for the real-time class (``live --realtime``,
``device-sim --realtime``; :mod:`shared_control.live.realtime`), pinned to the last and the first
core: the bench measures what a session gets where it would run for a real device; the output says
what each side was granted. ``--no-realtime``: the normal class, as ``live`` runs without
``--realtime``. Results go to ``<out>/live.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path

from shared_control.checks import check_writable_folder

COMMAND = "bench live"

#: The steal sampler (its own process, so that it takes neither the session's interpreter lock nor
#: its thread): the ``cpu`` line of ``/proc/stat`` every ``period`` seconds, as ``t_ns steal total``
#: lines (``time.perf_counter_ns``, the monotonic clock the pacer uses; jiffies of all CPUs), written
#: to ``out`` when it gets SIGTERM.
STEAL_SAMPLER = r"""
import os, signal, sys, time
out, period = sys.argv[1], float(sys.argv[2])
stop = []
signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
rows = []
fd = os.open("/proc/stat", os.O_RDONLY)
while not stop:
    v = os.pread(fd, 256, 0).split(b"\n", 1)[0].split()[1:9]  # unbuffered: /proc/stat is made at each read
    rows.append(f"{time.perf_counter_ns()} {int(v[7])} {sum(map(int, v))}")
    time.sleep(period)
with open(out, "w") as g:
    g.write("\n".join(rows))
"""
#: The sampler's period [s]: the kernel counts steal in jiffies (10 ms at USER_HZ 100), so finer
#: sampling sees nothing more.
STEAL_PERIOD_S = 0.01
#: A tick this late [s] or later counts as late in :func:`late_against_steal` (the p99 target).
LATE_S = 1e-3
#: Whether the bench asks for the real-time class by default (``--realtime``; README, "Live sessions").
REALTIME = True


def late_against_steal(rows: list[tuple[int, ...]], late_ns, t0_ns: int, tick_ns: int) -> dict[str, float]:
    """How many late ticks (lateness >= :data:`LATE_S`) coincide with a steal burst: a sampling
    interval of ``rows`` (``(t_ns, steal, total)``, :data:`STEAL_SAMPLER`) in which the steal counter
    grew, overlapping the tick's wait from one sampling period before its due time ``t0_ns + k
    tick_ns`` to its start. Also the share of the run's time inside burst intervals (the share of
    late ticks that would coincide by chance, for late ticks that do not cluster) and the steal
    fraction over the run."""
    import numpy as np

    late_ns = np.asarray(late_ns)
    if len(rows) < 2 or late_ns.size == 0:
        return {}
    a = np.asarray(rows, dtype=np.int64)
    t, steal, total = a[:, 0], a[:, 1], a[:, 2]
    run0, run1 = t0_ns, t0_ns + late_ns.size * tick_ns
    inside = (t[1:] > run0) & (t[:-1] < run1)
    burst = inside & (np.diff(steal) > 0)
    lo, hi = t[:-1][burst], t[1:][burst]
    k = np.flatnonzero(late_ns >= LATE_S * 1e9)
    due = t0_ns + k * tick_ns
    start, reach = due + late_ns[k], due - int(STEAL_PERIOD_S * 1e9)
    hit = np.zeros(k.size, dtype=bool)
    for a0, a1 in zip(lo, hi):
        hit |= (a0 < start) & (a1 > reach)
    covered = float(np.sum(np.minimum(hi, run1) - np.maximum(lo, run0))) / max(1, run1 - run0)
    i = np.flatnonzero(inside)
    d_total = float(total[i[-1] + 1] - total[i[0]]) if i.size else 0.0
    d_steal = float(steal[i[-1] + 1] - steal[i[0]]) if i.size else 0.0
    return {"late_ticks": int(k.size), "late_in_steal_burst": int(hit.sum()), "burst_intervals": int(burst.sum()),
            "time_share_in_bursts": covered, "steal_fraction": d_steal / d_total if d_total > 0 else 0.0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", nargs="?", default="lab_6dof", help="scenario (default: %(default)s)")
    parser.add_argument("--seconds", type=float, default=10.0, help="trial time to run [s] (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the world and the device's operator (default: %(default)s)")
    parser.add_argument("--out", default="logs/bench/live", help="folder for the files and live.json (default: %(default)s)")
    parser.add_argument("--warmup", type=float, default=None, metavar="S",
                        help="trial time of the warm-up before the trial alone and the session [s] (default: "
                        "live's, 10; 0: none, to see the kernels load during them)")
    parser.add_argument("--pin", action="store_true",
                        help="pin the session to the last core and the adapter to the first (os.sched_setaffinity)")
    parser.add_argument("--realtime", action=argparse.BooleanOptionalAction, default=REALTIME,
                        help="the session's loop (and the pacer alone) and the adapter's loop in the real-time class "
                        "(live --realtime, device-sim --realtime), pinned to the last and the first core "
                        "(default: %(default)s; --no-realtime: the normal class, as `live` without --realtime)")
    parser.add_argument("--realtime-pin", action=argparse.BooleanOptionalAction, default=True,
                        help="with --realtime: pin the session's loop to the last core and the adapter's to the first "
                        "(default: %(default)s; --no-realtime-pin: the kernel places them)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")


def cpu_share(seconds: float = 1.0) -> float:
    """The fraction of one core a CPU-bound loop of this process gets over ``seconds`` [1]: on Linux
    with autogroups (``/proc/sys/kernel/sched_autogroup_enabled``) the scheduler shares the cores
    between sessions (terminals) first and by nice only within one, so on a shared machine this, not
    the load average, is what a session can count on."""
    import time

    t0, c0 = time.perf_counter(), time.thread_time()
    while time.perf_counter() - t0 < seconds:
        pass
    return (time.thread_time() - c0) / (time.perf_counter() - t0)


def pacer_alone(seconds: float, work_s: float = 60e-6, realtime=None):
    """The pacer with a fixed ``work_s`` of spinning per tick instead of a trial: what the scheduler
    alone leaves of the schedule on this machine now (:class:`~shared_control.live.pacer.Lateness`);
    ``realtime`` (a :class:`~shared_control.live.realtime.RealTime`, not entered yet): in that class,
    as the session's loop would be."""
    import time

    from shared_control.live.pacer import Pacer
    from shared_control.live.realtime import BUSY_LIMIT_S

    n = int(round(seconds * 1000))
    if realtime is not None:
        realtime.enter()
    busy = None if realtime is None or not realtime.granted else (
        lambda k: realtime.demote(f"the loop did not sleep for {BUSY_LIMIT_S:g} s", k))
    try:
        p = Pacer(1e-3, n, on_busy=busy, busy_limit_s=BUSY_LIMIT_S)
        p.start()
        for k in range(n):
            p.wait(k)
            end = time.perf_counter_ns() + int(work_s * 1e9)
            while time.perf_counter_ns() < end:
                pass
        p.end()
    finally:
        if realtime is not None:
            realtime.leave()
    return p.summary()


class _Timed:
    """The scenario's own operator, with :class:`~shared_control.live.pacer.Pacer` (unpaced) timing the
    trial's work between two of its ``act`` calls."""

    def __init__(self, inner, pacer) -> None:
        self.inner, self.pacer, self.arm = inner, pacer, inner.arm

    @property
    def done(self) -> bool:
        return bool(self.inner.done)

    def __getattr__(self, name: str):  # status, reason, parameters of the operator
        return getattr(self.inner, name)

    def reset(self, context) -> None:
        self.inner.reset(context)

    def act(self, obs):
        self.pacer.wait(obs.tick)
        return self.inner.act(obs)


def trial_alone(scenario, warmup_s: float):
    """The scenario's trial with its scripted operator, as a paced session runs it (kernels warmed up,
    the cyclic collector off) but not paced: each tick's work on the wall and the CPU clock, which
    tells the trial's slow ticks from the scheduler's (:class:`~shared_control.live.pacer.Lateness`;
    its lateness fields are zero)."""
    import gc

    from shared_control.live.pacer import Pacer
    from shared_control.live.trial import warm_up
    from shared_control.operator.profile import load_operator
    from shared_control.trial import build_components, child_generators, run_trial

    warm_up(scenario, warmup_s)
    pacer = Pacer(scenario.tick_s, scenario.n_ticks + 1, pace=False)
    op = _Timed(load_operator(scenario.operator_profile, child_generators(scenario.seed)["operator"]), pacer)
    comp = build_components(scenario, operator=op)
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        res = run_trial(scenario, components=comp)
    finally:
        gc.unfreeze()
        gc.enable()
    return pacer.summary(res.ticks)


def main(args: argparse.Namespace) -> int:
    check_writable_folder("--out", args.out)  # before any work: the results go there
    os.environ.setdefault("MUJOCO_GL", "egl")
    import shared_control as sc
    from shared_control.bench import StealMeter
    from shared_control.bench.recording import verify
    from shared_control.errors import InputError
    from shared_control.live.link import UdpLink
    from shared_control.live.pacer import request_low_latency
    from shared_control.live.realtime import RealTime, describe, not_requested
    from shared_control.live.session import WARMUP_S, LiveSettings
    from shared_control.live.trial import run_live
    from shared_control.recording import RecordSettings, TrialRecorder

    if not 0 < args.seconds <= 600:
        raise InputError(f"--seconds {args.seconds}: expected a number of seconds in (0, 600]")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    s = sc.replace(sc.load_scenario(args.scenario), {"scenario.time_limit_s": float(args.seconds)}).with_seed(args.seed)
    warmup = WARMUP_S if args.warmup is None else args.warmup
    if not (math.isfinite(warmup) and 0 <= warmup <= 600):
        raise InputError(f"--warmup {args.warmup}: expected seconds of trial time in [0, 600]")
    sched = request_low_latency()  # as a paced session asks: the pacer alone measures what the session gets
    share = cpu_share()
    cores = sorted(os.sched_getaffinity(0))
    # real-time: the session on the last core, the adapter on the first (with one core: neither pinned)
    rt_cpu, ad_cpu = (cores[-1], cores[0]) if len(cores) >= 2 and args.realtime_pin else (None, None)
    base_rt = RealTime(cpu=rt_cpu) if args.realtime else None
    base = pacer_alone(min(args.seconds, 10.0), realtime=base_rt)  # first: nothing else of this bench runs meanwhile
    alone = trial_alone(s, warmup)
    link = UdpLink("127.0.0.1", 0)
    host, port = link.address
    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": str(root) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    report = out / "device-sim.json"
    report.unlink(missing_ok=True)
    ad = subprocess.Popen([sys.executable, "-m", "shared_control.cli", "device-sim", "--connect", f"{host}:{port}",
                           "--seed", str(args.seed), "--wait", "120", "--warmup", str(warmup), "--report", str(report)]
                          + (["--realtime"] + ([] if ad_cpu is None else ["--cpu", str(ad_cpu)]) if args.realtime else []),
                          env=env, stderr=subprocess.PIPE, text=True, start_new_session=True)  # as from its own terminal
    pinned = ""
    if args.pin:
        if len(cores) < 2:
            pinned = f"not pinned: this process may run on {len(cores)} core only"
        else:
            try:
                os.sched_setaffinity(ad.pid, {cores[0]})
                os.sched_setaffinity(0, {cores[-1]})
                pinned = f"session on core {cores[-1]}, adapter on core {cores[0]}"
            except OSError as exc:
                pinned = f"not pinned: {exc}"
    rrd = out / "live.rrd"
    say = (lambda m: None) if args.json else (lambda m: print(m, file=sys.stderr, flush=True))
    load0 = os.getloadavg()
    steal_file = out / "steal.txt"
    steal_file.unlink(missing_ok=True)
    sampler = subprocess.Popen([sys.executable, "-c", STEAL_SAMPLER, str(steal_file), str(STEAL_PERIOD_S)])
    try:
        with StealMeter() as steal:
            live = run_live(s, link, LiveSettings(paced=True, max_behind_s=1e9, warmup_s=warmup, realtime=args.realtime,
                                                  realtime_cpu=rt_cpu), note=say,
                            recorder=TrialRecorder(rrd, RecordSettings(images=False)))
    finally:
        sampler.terminate()
        if args.pin:
            os.sched_setaffinity(0, set(cores))
        try:
            ad.wait(30)
            sampler.wait(10)
        except subprocess.TimeoutExpired:  # pragma: no cover
            ad.kill()
            sampler.kill()
    load1 = os.getloadavg()
    rows = [tuple(int(x) for x in line.split()) for line in steal_file.read_text().splitlines()] \
        if steal_file.is_file() else []
    pc = live.pacer
    bursts = late_against_steal(rows, pc.late_ns[:pc.n], pc.t0_ns, pc.tick_ns) if pc is not None and pc.t0_ns else {}
    ok, text = verify(rrd)
    sess = live.session
    side = json.loads(report.read_text()) if report.is_file() else {}
    res = {"scenario": s.name, "seconds": args.seconds, "seed": args.seed, "status": live.result.status,
           "reason": live.result.reason, "ticks": live.result.ticks, **sess.get("real_time", {}),
           "round_trip_s": sess.get("round_trip_s"), "counters": sess["counters"],
           "safe_stop_reason": sess["safe_stop_reason"], "recording": str(rrd), "recording_verifies": ok,
           "load_average_1min": [load0[0], load1[0]], "cpu_steal_fraction": steal.fraction, "steal_bursts": bursts,
           "warmup_s": warmup, "cores": os.cpu_count(), "scheduling": sched, "pinned": pinned, "cpu_share_of_a_core": share,
           "realtime": sess.get("realtime", not_requested()), "realtime_pacer_alone": base_rt.report() if base_rt
           else not_requested(), "pacer_alone_60us": base.to_dict(),
           "trial_alone": {k: v for k, v in alone.to_dict().items() if k.startswith("work") or k == "ticks"},
           "exchange_s": sess.get("exchange_s", {}), "adapter_timing": side,
           "adapter": (ad.stderr.read() if ad.stderr else "").strip().splitlines()[-1:]}
    (out / "live.json").write_text(json.dumps(res, indent=1))
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    print(f"bench live {s.name}: {res['ticks']} ticks ({res['status']}), seed {args.seed}, adapter device-sim over "
          f"loopback UDP, paced, {'real-time class asked for' if args.realtime else 'normal class (--no-realtime)'}")
    print(f"  real-time factor   {res.get('real_time_factor', 0):.4f}")
    print(f"  tick lateness      mean {1e6 * res.get('lateness_mean_s', 0):.0f} us, p99 "
          f"{1e6 * res.get('lateness_p99_s', 0):.0f} us, max {1e3 * res.get('lateness_max_s', 0):.2f} ms")
    print(f"  missed deadlines   {res.get('missed_deadlines', 0)} of {res['ticks']}")
    stl = '-' if steal.fraction is None else f'{100 * steal.fraction:.1f} %'
    print(f"  the machine then   load average {load0[0]:.1f} -> {load1[0]:.1f}, hypervisor steal {stl}, the session's "
          f"thread switched out {res.get('involuntary_switches', -1)} times involuntarily "
          f"({res.get('voluntary_switches', -1)} voluntary: its sleeps), {res.get('minor_faults', -1)} minor and "
          f"{res.get('major_faults', -1)} major page faults")
    print(f"  session's class    {describe(res['realtime'])}")
    if side.get("realtime"):
        print(f"  adapter's class    {describe(side['realtime'])}; switched out {side.get('involuntary_switches', -1)} "
              "times involuntarily")
    if bursts:
        print(f"  late vs steal      {bursts['late_in_steal_burst']} of the {bursts['late_ticks']} ticks >= "
              f"{LATE_S * 1e3:g} ms late waited through a steal burst ({bursts['burst_intervals']} intervals of "
              f"{STEAL_PERIOD_S * 1e3:g} ms with steal, {100 * bursts['time_share_in_bursts']:.1f} % of the run: the "
              "share expected by chance)")
    print(f"  tick work          wall p50 {1e6 * res.get('work_p50_s', 0):.0f} us, p99 {1e6 * res.get('work_p99_s', 0):.0f} us, "
          f"max {1e3 * res.get('work_max_s', 0):.2f} ms; CPU p50 {1e6 * res.get('work_cpu_p50_s', 0):.0f} us, p99 "
          f"{1e6 * res.get('work_cpu_p99_s', 0):.0f} us, max "
          f"{1e3 * res.get('work_cpu_max_s', 0):.2f} ms at tick {res.get('work_cpu_max_tick', -1)} (the trial's tick between "
          "two waits)")
    if res["round_trip_s"]:
        r = res["round_trip_s"]
        print(f"  round trip         mean {1e3 * r['mean']:.2f} ms, p99 {1e3 * r['p99']:.2f} ms (command -> state)")
    ex = res["exchange_s"]
    if ex:
        print("  exchange           " + "; ".join(
            f"{name} p50 {1e6 * ex[name]['p50']:.0f} us, p99 {1e6 * ex[name]['p99']:.0f} us, max "
            f"{1e3 * ex[name]['max']:.2f} ms" for name in ("send", "receive", "hand", "total") if name in ex)
            + " (the session's side of each tick)")
        print("  rest of the tick   " + "; ".join(
            f"{name} p50 {1e6 * ex[name]['p50']:.0f} us, p99 {1e6 * ex[name]['p99']:.0f} us, max "
            f"{1e3 * ex[name]['max']:.2f} ms" for name in ("trial", "sleep", "spin") if name in ex)
            + " (trial: the loop's tick and the operator's Python around the exchange; then the wait)")
        if "sample_age" in ex:
            a = ex["sample_age"]
            print(f"  sample age         p50 {1e6 * a['p50']:.0f} us, p99 {1e6 * a['p99']:.0f} us, max {1e3 * a['max']:.2f} ms "
                  f"(sent -> taken; a new sample in {100 * a['fraction_of_ticks']:.1f} % of the ticks)")
    if side.get("step_s"):
        print(f"  adapter            tick lateness p99 {1e6 * side['lateness_p99_s']:.0f} us, max "
              f"{1e3 * side['lateness_max_s']:.2f} ms, {side['missed_deadlines']} of {side['ticks']} missed; "
              + "; ".join(f"{name[:-2]} p50 {1e6 * side[name]['p50']:.0f} us, p99 {1e6 * side[name]['p99']:.0f} us, "
                          f"max {1e3 * side[name]['max']:.2f} ms" for name in ("drain_s", "step_s", "send_s", "step_cpu_s"))
              + f" (slowest step: tick {side['step_max_tick']})")
    print("  packets            " + ", ".join(f"{k} {v}" for k, v in res["counters"].items()))
    if res["safe_stop_reason"]:
        print(f"  safe stop          {res['safe_stop_reason']}")
    print(f"  pacer alone        {base.line()[len('real time: '):]} (60 us of work per tick, no trial"
          + (f"; {describe(base_rt.report())}" if base_rt else "") + ")")
    print(f"  trial alone        {alone.work_line()[len('tick work: '):]} (its scripted operator, "
          f"{'warmed up' if warmup > 0 else 'not warmed up'}, not paced)")
    print(f"  machine            load average {load0[0]:.1f} -> {load1[0]:.1f} on {os.cpu_count()} cores, a CPU-bound loop "
          f"got {100 * share:.0f} % of a core before the run, CPU steal "
          f"{'-' if steal.fraction is None else f'{100 * steal.fraction:.1f} %'}; {sched}" + (f"; {pinned}" if pinned else ""))
    print(f"  recording          {rrd} (rerun rrd verify: {'ok' if ok else 'FAIL: ' + text[-200:]})")
    print(f"results: {out / 'live.json'}")
    return 0
