"""Time the guidance fixture's tick: the 1 kHz path and the 100 Hz target-gain update, wall and CPU time.

A peg wanders near a tilted hole; a new estimate (random covariance around the tolerance) arrives
every 10 ticks (100 Hz), the same one is passed on the ticks between. Timed per tick with
``time.perf_counter_ns`` (wall) and ``time.thread_time_ns`` (CPU, excludes time the thread was
descheduled on a loaded machine): ``update`` + ``wrench`` (6-DoF master) and ``update`` +
``axial_force`` + ``alignment`` (1-DoF master), split into ticks that take a new estimate and the
rest. The first ticks (compilation) are discarded.
"""

from __future__ import annotations

import argparse
import json

COMMAND = "bench guidance"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ticks", type=int, default=20000, help="1 kHz ticks to time (default: %(default)s)")
    parser.add_argument("--mode", choices=("fixed", "precision", "thesis"), default="precision")
    parser.add_argument("--seed", type=int, default=1, help="seed of the peg path and covariances (default: %(default)s)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")


def run(ticks: int, mode: str, seed: int) -> dict:
    import time

    import numpy as np

    from shared_control.estimation import Estimate, Flag
    from shared_control.guidance import GuidanceConfig, GuidanceField
    from shared_control.uncertainty import se3

    rng = np.random.default_rng(seed)
    cfg = GuidanceConfig(mode=mode)
    T_wh = se3.transform(se3.rot_zyx(0.7, -0.4, 2.1), np.array([0.55, -0.2, 0.31]))
    warm = 200
    n = ticks + warm
    xi = np.cumsum(rng.normal(size=(n, 6)) * np.array([2e-6] * 3 + [2e-5] * 3), axis=0)
    T_peg = T_wh @ se3.exp(xi)
    twist = rng.normal(size=(n, 6)) * 1e-2
    n_est = n // 10 + 1
    A = rng.normal(size=(n_est, 6, 6)) * cfg.tolerance * 10.0 ** rng.uniform(-1, 1, size=(n_est, 1, 1))
    covs = np.einsum("kji,kjl->kil", A, A)
    results = {}
    for master in ("6dof", "1dof"):
        f = GuidanceField(cfg)
        est = None
        wall, cpu, new = np.empty(n), np.empty(n), np.zeros(n, dtype=bool)
        pc, tc = time.perf_counter_ns, time.thread_time_ns
        for k in range(n):
            if k % 10 == 0:
                est = Estimate(se3.inv(T_peg[k]) @ T_wh, covs[k // 10], np.linalg.inv(covs[k // 10]), Flag.OK, k)
                new[k] = True
            Tp, tw = T_peg[k], twist[k]
            w0, c0 = pc(), tc()
            f.update(est, Tp)
            if master == "6dof":
                f.wrench(Tp, tw)
            else:
                f.axial_force(Tp, tw)
                f.alignment(3000.0)
            c1, w1 = tc(), pc()
            wall[k], cpu[k] = (w1 - w0) * 1e-3, (c1 - c0) * 1e-3
        sl = slice(warm, None)
        for label, mask in (("between_estimates", ~new[sl]), ("new_estimate", new[sl])):
            w, c = wall[sl][mask], cpu[sl][mask]
            results[f"{master}.{label}"] = {
                "ticks": int(mask.sum()),
                "wall_mean_us": float(w.mean()), "wall_p99_us": float(np.percentile(w, 99)),
                "cpu_mean_us": float(c.mean()), "cpu_p99_us": float(np.percentile(c, 99)),
            }
        w, c = wall[sl], cpu[sl]
        results[f"{master}.all"] = {"ticks": int(w.size), "wall_mean_us": float(w.mean()),
                                    "wall_p99_us": float(np.percentile(w, 99)), "cpu_mean_us": float(c.mean()),
                                    "cpu_p99_us": float(np.percentile(c, 99))}
    return {"mode": mode, "ticks": ticks, "seed": seed, "results": results}


def main(args: argparse.Namespace) -> int:
    from shared_control.checks import as_positive

    as_positive("--ticks", args.ticks)
    out = run(int(args.ticks), args.mode, int(args.seed))
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"guidance fixture tick, mode {out['mode']}, {out['ticks']} ticks (per-tick microseconds)")
    print(f"{'path':32s} {'ticks':>7s} {'wall mean':>10s} {'wall p99':>10s} {'cpu mean':>10s} {'cpu p99':>10s}")
    for name, r in out["results"].items():
        print(f"{name:32s} {r['ticks']:7d} {r['wall_mean_us']:10.2f} {r['wall_p99_us']:10.2f} "
              f"{r['cpu_mean_us']:10.2f} {r['cpu_p99_us']:10.2f}")
    return 0
