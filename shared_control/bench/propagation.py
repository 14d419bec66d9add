"""Benchmark chain propagation: latency and throughput per method, against pytransform3d in the same run.

On the same random 6-link chains (rotations anywhere, translations up to 1 m, full covariances with
sigmas up to 10 mm and 5 degrees), it times

- one chain (latency, best of several repeats of many calls): first order (numpy reference and
  compiled kernel) and fourth order (compiled: its one body); pytransform3d's ``concat_locally_uncertain_transforms`` (first
  order, Meyer et al. 2022) and ``concat_globally_uncertain_transforms`` (fourth order, Barfoot &
  Furgale 2014) chained five times, on the same chains converted to its convention;
- one compound (two poses) of the fourth order, ours against pytransform3d's;
- batched chains (throughput, chains per second on one core) for each method;
- the Monte-Carlo sampler (10,000 runs of a 100-link chain);

and checks that the results agree (max relative difference of the covariances), so the ratios
compare equal accuracy. Timings depend on the machine's load, which is printed with them.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable
from functools import partial
from typing import Any, Literal

import numpy as np

COMMAND = "bench propagation"

_SWAP = np.r_[3:6, 0:3]


def _best_per_call(fn: Callable[[], object], calls: int, repeats: int,
                   clock: Callable[[], float] = time.perf_counter) -> float:
    """Best over ``repeats`` of the mean time of ``calls`` calls [s], by ``clock``."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        t0 = clock()
        for _ in range(calls):
            fn()
        best = min(best, (clock() - t0) / calls)
    return best


def _random_chains(rng: np.random.Generator, n: int, links: int) -> tuple[np.ndarray, np.ndarray]:
    from shared_control.uncertainty import se3

    xi = np.concatenate([rng.uniform(-1, 1, (n, links, 3)), rng.uniform(-np.pi, np.pi, (n, links, 3))], axis=-1)
    Q, _ = np.linalg.qr(rng.standard_normal((n, links, 6, 6)))
    u = rng.uniform(0.04, 1.0, (n, links, 1, 6))
    D = np.array([0.01] * 3 + [np.radians(5.0)] * 3)
    C = (Q * u) @ np.swapaxes(Q, -1, -2) * D[:, None] * D[None, :]
    return se3.exp(xi), 0.5 * (C + np.swapaxes(C, -1, -2))


def run(n_batch: int = 100000, repeats: int = 7, seed: int = 1, calls: int = 2000, mc_runs: int = 10000) -> dict[str, Any]:
    """All measurements, as a JSON-ready dict (times in seconds unless the key says otherwise).

    ``calls`` is the number of calls per timed repeat of the fast single-chain methods (slower
    ones use a fraction of it); ``mc_runs`` the Monte-Carlo sample count.
    """
    from shared_control.uncertainty import _kernels, compound, montecarlo
    from shared_control.uncertainty.pose import UncertainPose

    t0 = time.perf_counter()
    _kernels.warm_up()
    warm_s = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    Ts, Cs = _random_chains(rng, n_batch, 6)
    T1, C1 = Ts[0], Cs[0]
    out: dict[str, Any] = {"load_average_1min": os.getloadavg()[0], "cpus": os.cpu_count(), "kernel_warm_up_s": warm_s,
                           "n_batch": n_batch, "links": 6}
    lat: dict[str, float] = {}
    thr: dict[str, float] = {}
    many = max(int(calls), 10)
    lat["first_order numba"] = _best_per_call(lambda: compound.compiled_chain(T1, C1, "first_order"), many, repeats)
    lat["first_order numpy"] = _best_per_call(lambda: compound.compound_chain_first_order(T1, C1), many // 4, repeats)
    lat["fourth_order numba"] = _best_per_call(lambda: compound.compiled_chain(T1, C1, "fourth_order"), many, repeats)
    poses = [UncertainPose(T1[k], C1[k]) for k in range(6)]
    lat["first_order compose_chain (validated UncertainPose)"] = _best_per_call(
        lambda: compound.compose_chain(poses), many // 10, repeats)
    pair4 = _best_per_call(lambda: compound.compiled_chain(T1[:2], C1[:2], "fourth_order"), many, repeats)

    m = min(n_batch, 20000)
    thr_cpu: dict[str, float] = {}
    for method in ("first_order", "fourth_order"):
        t = _best_per_call(partial(compound.compiled_chain, Ts, Cs, method), 1, repeats)
        thr[f"{method} numba"] = n_batch / t
        # per CPU-second of this process: what one core does when the others' load takes it away
        t = _best_per_call(partial(compound.compiled_chain, Ts, Cs, method), 1, repeats, time.process_time)
        thr_cpu[f"{method} numba"] = n_batch / t
    t = _best_per_call(partial(compound.compound_chain_first_order, Ts[:m], Cs[:m]), 1, max(2, repeats // 2))
    thr["first_order numpy"] = m / t

    # Monte-Carlo: 10,000 runs of the 100-link banana chain
    from shared_control.reproduce.banana import banana_chain

    Tb, Cb = banana_chain()
    mc: dict[str, float] = {}

    def mc_run(backend: Literal["numpy", "numba"]) -> object:
        return montecarlo.monte_carlo_chain(Tb, Cb, mc_runs, np.random.default_rng(0), backend=backend)

    backends: tuple[Literal["numpy", "numba"], ...] = ("numpy", "numba")
    for backend in backends:
        mc[backend] = _best_per_call(partial(mc_run, backend), 1, max(2, repeats // 2))
    out["monte_carlo_runs"] = mc_runs
    out["monte_carlo_100_links_s"] = mc

    try:
        from pytransform3d import uncertainty as pt_unc
    except ImportError:  # pragma: no cover - the bench extra is missing
        out["pytransform3d"] = None
    else:
        g = [UncertainPose(T1[k], C1[k]).to_pytransform3d() for k in range(6)]
        sw = [c[np.ix_(_SWAP, _SWAP)] for c in C1]

        def pt_global() -> tuple[np.ndarray, np.ndarray]:
            T, C = g[0]
            for k in range(1, 6):
                T, C = pt_unc.concat_globally_uncertain_transforms(g[k][0], g[k][1], T, C)
            return T, C

        def pt_local() -> tuple[np.ndarray, np.ndarray]:
            T, C = T1[0], sw[0]
            for k in range(1, 6):
                T, C = pt_unc.concat_locally_uncertain_transforms(T1[k], T, sw[k], C)
            return T, C

        lat["pytransform3d concat_locally (first order)"] = _best_per_call(pt_local, many // 10, repeats)
        lat["pytransform3d concat_globally (fourth order)"] = _best_per_call(pt_global, many // 10, repeats)
        pt_pair = _best_per_call(lambda: pt_unc.concat_globally_uncertain_transforms(g[1][0], g[1][1], g[0][0], g[0][1]),
                                 many // 4, repeats)
        Tg, Cg = pt_global()
        ref4 = UncertainPose.from_pytransform3d(Tg, Cg).cov
        ours4 = compound.compiled_chain(T1, C1, "fourth_order")[1]
        _, Cl = pt_local()
        ref1 = Cl[np.ix_(_SWAP, _SWAP)]
        ours1 = compound.compiled_chain(T1, C1, "first_order")[1]
        out["pytransform3d"] = {
            "fourth_order_compound_s": pt_pair,
            "fourth_order_compound_ratio_numba": pt_pair / pair4,
            "max_rel_diff_fourth_order": float(np.abs(ours4 - ref4).max() / np.abs(ref4).max()),
            "max_rel_diff_first_order": float(np.abs(ours1 - ref1).max() / np.abs(ref1).max()),
        }
        for name in ("first_order", "fourth_order"):
            pt_name = ("pytransform3d concat_locally (first order)" if name == "first_order"
                       else "pytransform3d concat_globally (fourth order)")
            thr[pt_name] = 1.0 / lat[pt_name]
    out["fourth_order_compound_s"] = {"numba": pair4}
    out["latency_6_link_chain_s"] = lat
    out["throughput_chains_per_s"] = thr
    out["throughput_chains_per_cpu_s"] = thr_cpu
    out["targets"] = {
        "first_order_latency_le_20us": lat["first_order numba"] <= 20e-6,
        "first_order_throughput_ge_1e6": thr["first_order numba"] >= 1e6,
        "first_order_throughput_per_cpu_s_ge_1e6": thr_cpu["first_order numba"] >= 1e6,
        "fourth_order_compound_10x_pytransform3d": (out["pytransform3d"] or {}).get(
            "fourth_order_compound_ratio_numba", 0.0) >= 10.0,
    }
    return out


def format_report(r: dict[str, Any]) -> str:
    """A readable table of :func:`run`'s result."""
    lat, thr = r["latency_6_link_chain_s"], r["throughput_chains_per_s"]
    pt = r["pytransform3d"]
    ref = {"first_order": "pytransform3d concat_locally (first order)",
           "fourth_order": "pytransform3d concat_globally (fourth order)"}
    lines = [f"bench propagation: 6-link chains, load average {r['load_average_1min']:.2f} on {r['cpus']} cpus "
             f"(kernel warm-up {r['kernel_warm_up_s']:.1f} s)", "",
             f"{'method':<54}{'latency [us]':>14}{'chains/s':>14}{'x pytransform3d':>17}"]
    for name, t in lat.items():
        base = ref["fourth_order" if "fourth" in name else "first_order"]
        ratio = f"{lat[base] / t:>17.1f}" if pt and base in lat and name in lat else f"{'':>17}"
        tp = f"{thr[name]:>14,.0f}" if name in thr else f"{'':>14}"
        lines.append(f"{name:<54}{t * 1e6:>14.2f}{tp}{ratio}")
    lines += ["", f"batched throughput ({r['n_batch']} chains, one core):"]
    for name, v in thr.items():
        if name.startswith("pytransform3d"):
            continue
        base = ref["fourth_order" if name.startswith("fourth") else "first_order"]
        ratio = f"  ({v / thr[base]:.0f}x pytransform3d's loop)" if pt and base in thr else ""
        lines.append(f"  {name:<30}{v:>14,.0f} chains/s{ratio}")
        if name in r["throughput_chains_per_cpu_s"]:
            lines.append(f"  {name + ', per CPU-second':<30}{r['throughput_chains_per_cpu_s'][name]:>14,.0f} chains/s")
    c = r["fourth_order_compound_s"]
    per_batched = 1.0 / (thr["fourth_order numba"] * (r["links"] - 1))
    lines += ["", f"fourth order, one compound: numba {c['numba'] * 1e6:.2f} us per call, "
                  f"{per_batched * 1e6:.2f} us inside a batch"]
    if pt:
        lines += [f"  pytransform3d concat_globally_uncertain_transforms: {pt['fourth_order_compound_s'] * 1e6:.1f} us "
                  f"-> {pt['fourth_order_compound_ratio_numba']:.0f}x (numba call), "
                  f"{pt['fourth_order_compound_s'] / per_batched:.0f}x (numba batch)",
                  f"  equal accuracy: max relative covariance difference to pytransform3d "
                  f"{pt['max_rel_diff_fourth_order']:.1e} (fourth), {pt['max_rel_diff_first_order']:.1e} (first)"]
    mc = r["monte_carlo_100_links_s"]
    lines += [f"Monte-Carlo, {r['monte_carlo_runs']:,} runs x 100 links: numpy {mc['numpy']:.2f} s, numba {mc['numba']:.2f} s",
              "", "targets: " + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in r["targets"].items())]
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print JSON instead of the table")
    parser.add_argument("--batch", type=int, default=100000, help="chains in the batched runs (default: %(default)s)")
    parser.add_argument("--repeats", type=int, default=7, help="repeats; the best is kept (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the random chains (default: %(default)s)")


def main(args: argparse.Namespace) -> int:
    from shared_control.errors import InputError

    if args.batch < 1 or args.repeats < 1:
        raise InputError(f"--batch and --repeats: expected whole numbers >= 1, got {args.batch} and {args.repeats}")
    result = run(args.batch, args.repeats, args.seed)
    print(json.dumps(result, indent=2) if args.json else format_report(result))
    return 0
