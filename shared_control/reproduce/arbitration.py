"""Measure the arbitration policy's confidence in trials: why it guides (or not) in a scenario.

The ``arbitration`` policy (Dragan & Srinivasa 2013; ``shared_control/guidance/policies.py``) scales
the nominal gains by ``alpha = clip((c - c_lo) / (c_hi - c_lo), 0, 1)`` with the confidence ``c =
prod_k P(|e_k| < t)`` over the guided principal directions. This command runs trials with
``--gains arbitration`` and, at every estimator output (100 Hz) where the estimate is valid, recomputes
``c`` and ``alpha`` from the covariance the fixture saw (signal ``cov``, hole frame) at the peg's
depth along the estimated axis (signals ``T_world_hole_est`` and ``p_peg``), with the one body of the
formula (:func:`~shared_control.guidance.policies.guided_eigenvalues`,
:func:`~shared_control.guidance.policies.arbitration_confidence`). It reports the distribution of
``c`` pooled over the trials (quantiles, the share of outputs above ``c_lo``), the guided directions'
standard deviations in tolerances, the largest gain the fixture actually applied (signal
``gain_scale``: a check that the fixture does what the formula says) and what a covariance deflated
by ``F`` (``arbitration~F``, ``F < 1``: a policy that trusts the estimate ``1/F`` times more) would give.

Output: the table on stdout and ``--out`` (default ``logs/reproduce/arbitration.json``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

COMMAND = "reproduce arbitration"
#: Covariance factors (on sigma) shown beside the policy's own (1).
DEFLATIONS = (1.0, 0.5, 0.25)
QUANTILES = (0.0, 0.05, 0.5, 0.95, 1.0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="lab_6dof", help="scenario (default: %(default)s)")
    parser.add_argument("--operators", default="careful_expert,fast_novice,relaxed,stiff",
                        help="comma-separated operator profiles (default: %(default)s)")
    parser.add_argument("--seeds", type=int, default=2, help="seeds per operator, from 1 (default: %(default)s)")
    parser.add_argument("--out", default="logs/reproduce/arbitration.json", help="JSON output (default: %(default)s)")


def confidences(signals: dict[str, np.ndarray], tolerance: np.ndarray, guided: np.ndarray,
                inflation: float = 1.0, every: int = 10) -> np.ndarray:
    """``c`` at every ``every``-th tick where the estimate is valid (module docstring); shape (m,)."""
    from shared_control.guidance.policies import arbitration_confidence, guided_eigenvalues

    w = 1.0 / np.asarray(tolerance, dtype=np.float64)
    idx = np.flatnonzero(guided).astype(np.int64)
    out = []
    for k in range(0, len(signals["est_valid"]), every):
        C, T = signals["cov"][k], signals["T_world_hole_est"][k]
        if signals["est_valid"][k] < 0.5 or not (np.all(np.isfinite(C)) and np.all(np.isfinite(T))):
            continue
        depth = float(T[:3, 2] @ (signals["p_peg"][k] - T[:3, 3]))
        out.append(arbitration_confidence(guided_eigenvalues(C, depth, w, idx, inflation)))
    return np.asarray(out)


def _sigmas(signals: dict[str, np.ndarray], tolerance: np.ndarray, guided: np.ndarray) -> np.ndarray:
    """Median over valid outputs of each guided principal standard deviation in tolerances (ascending)."""
    from shared_control.guidance.policies import guided_eigenvalues

    w, idx = 1.0 / tolerance, np.flatnonzero(guided).astype(np.int64)
    rows = []
    for k in range(0, len(signals["est_valid"]), 10):
        C, T = signals["cov"][k], signals["T_world_hole_est"][k]
        if signals["est_valid"][k] >= 0.5 and np.all(np.isfinite(C)) and np.all(np.isfinite(T)):
            depth = float(T[:3, 2] @ (signals["p_peg"][k] - T[:3, 3]))
            rows.append(np.sqrt(guided_eigenvalues(C, depth, w, idx)))
    return np.median(np.asarray(rows), axis=0) if rows else np.full(idx.size, np.nan)


def measure(scenario: str, operators: list[str], seeds: int, say: Any = None) -> dict[str, Any]:
    """Run the trials and return the report's numbers (module docstring)."""
    import shared_control as sc
    from shared_control.guidance.policies import ARBITRATION_THRESHOLDS

    base = sc.load_scenario(scenario)
    tol, guided = np.asarray(base.guidance.tolerance), np.asarray(base.guidance.guided)
    c_all: dict[float, list[np.ndarray]] = {f: [] for f in DEFLATIONS}
    trials, sig_rows = [], []
    t0, n = time.monotonic(), len(operators) * seeds
    for i, (op, seed) in enumerate((o, s) for o in operators for s in range(1, seeds + 1)):
        res = sc.run_trial(base, gains="arbitration", operator=op, seed=seed)
        sig = sc.trial_signals(res, ["cov", "est_valid", "T_world_hole_est", "p_peg", "gain_scale"])
        for f in DEFLATIONS:
            c_all[f].append(confidences(sig, tol, guided, f))
        sig_rows.append(_sigmas(sig, tol, guided))
        c = c_all[1.0][-1]
        trials.append({"operator": op, "seed": seed, "status": res.status, "outputs": int(c.size),
                       "c_median": float(np.median(c)) if c.size else None,
                       "c_max": float(c.max()) if c.size else None,
                       "gain_scale_max": float(np.max(sig["gain_scale"]))})
        if say is not None:
            el = time.monotonic() - t0
            say(f"reproduce arbitration: {i + 1}/{n} trials, {el:.0f} s elapsed, ~{el / (i + 1) * (n - i - 1):.0f} s left")
    lo, hi = ARBITRATION_THRESHOLDS
    rows = {}
    for f in DEFLATIONS:
        c = np.concatenate(c_all[f]) if c_all[f] else np.zeros(0)
        a = np.clip((c - lo) / (hi - lo), 0.0, 1.0)
        rows[f"{f:g}"] = {"outputs": int(c.size), "quantiles": {f"{q:g}": float(np.quantile(c, q)) for q in QUANTILES},
                          "share_above_c_lo": float(np.mean(c > lo)) if c.size else None,
                          "alpha_mean": float(a.mean()) if c.size else None}
    return {"scenario": base.name, "operators": operators, "seeds": list(range(1, seeds + 1)),
            "thresholds": [lo, hi], "guided_sigma_in_tolerances_median": np.nanmedian(np.asarray(sig_rows), axis=0).tolist(),
            "by_inflation": rows, "trials": trials}


def text(r: dict[str, Any]) -> str:
    lo, hi = r["thresholds"]
    sig = ", ".join(f"{v:.2f}" for v in r["guided_sigma_in_tolerances_median"])
    lines = [f"arbitration's confidence c = prod_k P(|e_k| < t) in {len(r['trials'])} trials of {r['scenario']} "
             f"(operators {', '.join(r['operators'])}; seeds {r['seeds'][0]}-{r['seeds'][-1]}), at every valid "
             f"estimator output; alpha ramps from c_lo {lo:g} to c_hi {hi:g}",
             f"guided principal sigmas, median over outputs [tolerances]: {sig}",
             f"{'F (sigma x F)':<14} {'outputs':>8} {'min':>8} {'5 %':>8} {'median':>8} {'95 %':>8} {'max':>8} "
             f"{'> c_lo':>7} {'mean alpha':>10}"]
    for f, row in r["by_inflation"].items():
        q = row["quantiles"]
        lines.append(f"{f:<14} {row['outputs']:>8} " + " ".join(f"{q[k]:>8.3g}" for k in ("0", "0.05", "0.5", "0.95", "1"))
                     + f" {100 * row['share_above_c_lo']:>6.1f}% {row['alpha_mean']:>10.3g}")
    gmax = max(t["gain_scale_max"] for t in r["trials"])
    lines.append(f"largest gain scale the fixture applied in these trials: {gmax:.3g} (0 when c never passes c_lo)")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    from shared_control.checks import check_writable_folder
    from shared_control.errors import InputError

    if args.seeds < 1:
        raise InputError(f"--seeds {args.seeds}: expected a whole number >= 1")
    ops = [o.strip() for o in args.operators.split(",") if o.strip()]
    if not ops:
        raise InputError(f"--operators {args.operators!r}: expected comma-separated operator profiles")
    out = Path(args.out)
    check_writable_folder("--out", out.parent)
    r = measure(args.scenario, ops, args.seeds, say=lambda m: print(m, file=sys.stderr, flush=True))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(r, indent=1) + "\n")
    print(text(r))
    print(f"\nresults: {out}")
    return 0
