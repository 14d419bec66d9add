"""Reproduce thesis Table 3.1 (the banana): Monte-Carlo, first order, fourth order and cubature side by side.

The chain (thesis sec. 3.3.1): 100 links, each a translation of 1 m along x followed by a yaw error
of 1 degree standard deviation, ``T_k = trans(1, 0, 0) exp(hat([0 0 0 0 0 dth_k]))``; 10,000 runs.

What the report shows and why:

- First order gives sigma_x = 0 and sigma_y = 10.001 m for this chain: the m-th translation is
  turned by the m errors before it (m = 0..99), var_y = sigma^2 sum m^2 = 100.02 m^2. The thesis's
  "theoretical" 10.1522 (var_y = 103.0673) is sigma^2 sum_{m=1..100} m^2: the error put *before*
  each translation, one more rotation per link than the chain its Monte-Carlo samples (an
  off-by-one between its two models). Both are computed here.
- Exactly, with Theta_m the sum of m independent N(0, s^2) angles, E[cos Theta_m] = exp(-m s^2 / 2)
  and E[cos Theta_m cos Theta_n] = (E cos(Theta_m + Theta_n) + E cos(Theta_m - Theta_n)) / 2 with
  var(Theta_m + Theta_n) = (4 min + |m - n|) s^2, var(Theta_m - Theta_n) = |m - n| s^2, so mu_x,
  sigma_x and sigma_y have closed forms (mu_y = 0 by symmetry).
- In exponential coordinates ``xi = log(T_nom^-1 T)`` first order misses var rho_x entirely (0);
  the fourth-order compounding of Barfoot & Furgale (2014) matches Monte-Carlo there.
- The whole-chain degree-5 cubature (:mod:`shared_control.uncertainty.cubature`, 100 stacked
  errors, 20,001 points) gives the Cartesian mean and spread. A Gaussian in exponential
  coordinates mapped through exp (Long et al., RSS 2013) is shown for the first- and fourth-order
  covariances: it overstates sigma_x, because this chain's xi is far from Gaussian (rho_x is
  skewed and tied to phi_z^2). A per-compound 2n+1 unscented transform is not shown: on every one of its sigma
  points one of the two factors is the identity, so log(exp(a) exp(b)) is linear there and it
  returns exactly the first-order result.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Literal

import numpy as np

from shared_control.checks import check_writable_folder, write_result
from shared_control.uncertainty import compound, cubature, montecarlo, se3

COMMAND = "reproduce banana"

N_LINKS = 100
STEP_M = 1.0
YAW_SIGMA_RAD = float(np.radians(1.0))
DEFAULT_SEED = 20140101
#: Thesis Table 3.1 as printed: mu_x, sigma_x, mu_y, sigma_y [m].
THESIS_MC = (99.25, 0.8642, 0.1128, 9.8614)
THESIS_THEORETICAL = (100.0, 0.0, 0.0, 10.1522)


def banana_chain(n_links: int = N_LINKS, sigma_rad: float = YAW_SIGMA_RAD, error_first: bool = False):
    """Links (L, 4, 4) and right-error covariances (L, 6, 6) of the banana chain.

    ``error_first=False``: ``trans(1,0,0) exp(yaw error)`` (the Monte-Carlo's chain).
    ``error_first=True``: ``exp(yaw error) trans(1,0,0)``, written as a right error
    ``trans exp(Ad(trans^-1) xi)``: the model behind the thesis's printed 10.1522.
    """
    T = se3.transform(p=[STEP_M, 0.0, 0.0])
    C = np.zeros((6, 6))
    C[5, 5] = sigma_rad**2
    if error_first:
        J = se3.adjoint_inv(T)
        C = J @ C @ J.T
    return np.tile(T, (n_links, 1, 1)), np.tile(C, (n_links, 1, 1))


def exact_moments(n_links: int = N_LINKS, sigma_rad: float = YAW_SIGMA_RAD, error_first: bool = False):
    """Closed-form (mu_x, sigma_x, mu_y, sigma_y) [m] of the planar banana (module docstring)."""
    m = np.arange(1, n_links + 1) if error_first else np.arange(n_links)
    s2 = sigma_rad**2
    lo = np.minimum.outer(m, m)
    d = np.abs(np.subtract.outer(m, m))
    e_sum = np.exp(-(4 * lo + d) * s2 / 2.0)  # E cos(Theta_m + Theta_n)
    e_dif = np.exp(-d * s2 / 2.0)  # E cos(Theta_m - Theta_n)
    mu_x = float(np.exp(-m * s2 / 2.0).sum())
    var_x = float((0.5 * (e_dif + e_sum)).sum()) - mu_x**2
    var_y = float((0.5 * (e_dif - e_sum)).sum())
    return mu_x, float(np.sqrt(var_x)), 0.0, float(np.sqrt(var_y))


def _cartesian(mean: np.ndarray, cov: np.ndarray) -> list[float]:
    return [float(mean[0]), float(np.sqrt(max(cov[0, 0], 0.0))), float(mean[1]), float(np.sqrt(max(cov[1, 1], 0.0)))]


def compute(runs: int = 10000, seed: int = DEFAULT_SEED,
            backend: Literal["numpy", "numba"] = "numpy") -> dict[str, Any]:
    """Every number of the report, as a JSON-ready dict (SI units, m and rad)."""
    Ts, Cs = banana_chain()
    Ts_first, Cs_first = banana_chain(error_first=True)
    mc = montecarlo.monte_carlo_chain(Ts, Cs, runs, np.random.default_rng(seed), "exp", backend)
    mc_lin = montecarlo.monte_carlo_chain(Ts, Cs, runs, np.random.default_rng(seed), "linear", backend)
    T1, S1 = compound.compound_chain_first_order(Ts, Cs)
    _, S1_first = compound.compound_chain_first_order(Ts_first, Cs_first)
    T4, S4 = compound.compound_chain_fourth_order(Ts, Cs)
    cub = cubature.chain_moments(Ts, Cs)
    long1 = cubature.pose_position_moments(T1, S1)
    long4 = cubature.pose_position_moments(T4, S4)

    se_mean = mc.position.std(axis=0, ddof=1) / np.sqrt(mc.n)
    se_sig = mc.sigma_standard_errors("position")
    mc_row = _cartesian(mc.position_mean, mc.position_cov)
    mc_se = [float(se_mean[0]), float(se_sig[0]), float(se_mean[1]), float(se_sig[1])]
    # the thesis's MC had the same run count: its sampling error is as large as ours
    z_thesis = [(a - b) / (np.sqrt(2.0) * s) for a, b, s in zip(mc_row, THESIS_MC, mc_se)]
    cart = {
        "thesis Monte-Carlo (printed)": list(THESIS_MC),
        "thesis theoretical (printed)": list(THESIS_THEORETICAL),
        "exact (closed form, this chain)": list(exact_moments()),
        f"Monte-Carlo exp sampling (n={mc.n})": mc_row,
        f"Monte-Carlo linearised T(I+hat xi) (n={mc.n})": _cartesian(mc_lin.position_mean, mc_lin.position_cov),
        "first order (this chain)": _cartesian(T1[:3, 3], T1[:3, :3] @ S1[:3, :3] @ T1[:3, :3].T),
        "first order, error before translation": _cartesian(T1[:3, 3], S1_first[:3, :3]),
        "first order, Gaussian xi mapped through exp": _cartesian(*long1),
        "fourth order, Gaussian xi mapped through exp": _cartesian(*long4),
        f"whole-chain degree-5 cubature ({cub.n_points} points)": _cartesian(cub.position_mean, cub.position_cov),
    }
    idx = [0, 1, 5]  # rho_x, rho_y, phi_z: the directions the planar chain spreads in
    d = mc.xi[:, 0] - mc.xi[:, 0].mean()
    skew_rho_x = float(np.mean(d**3) / np.mean(d**2) ** 1.5)
    corr_rho_x_phi2 = float(np.corrcoef(mc.xi[:, 0], mc.xi[:, 5] ** 2)[0, 1])
    mc_var = np.diag(mc.xi_cov)
    mc_var_se = mc.variance_standard_errors("xi")
    exp_rows = {
        f"Monte-Carlo (n={mc.n})": np.diag(mc.xi_cov),
        "first order": np.diag(S1),
        "fourth order": np.diag(S4),
        "whole-chain degree-5 cubature": np.diag(cub.xi_cov),
    }
    expc = {k: [float(v[i]) for i in idx] for k, v in exp_rows.items()}
    ratios = {k: [float(v[i] / mc_var[i]) for i in idx] for k, v in exp_rows.items()}
    scores = {
        name: montecarlo.score(mc, S) for name, S in (("first order", S1), ("fourth order", S4))
    }
    return {
        "chain": {"links": N_LINKS, "step_m": STEP_M, "yaw_sigma_deg": 1.0, "runs": mc.n, "seed": seed,
                  "sampling": "T_k = trans(1,0,0) exp(xi_k), xi_k = [0,0,0,0,0,dth], dth ~ N(0, (1 deg)^2)"},
        "cartesian_columns": ["mu_x_m", "sigma_x_m", "mu_y_m", "sigma_y_m"],
        "cartesian": cart,
        "monte_carlo_standard_errors": mc_se,
        "monte_carlo_vs_thesis_z": [float(z) for z in z_thesis],
        "exp_coords_columns": ["var_rho_x_m2", "var_rho_y_m2", "var_phi_z_rad2"],
        "exp_coords_variance": expc,
        "exp_coords_ratio_to_monte_carlo": ratios,
        "exp_coords_monte_carlo_variance_standard_errors": [float(mc_var_se[i]) for i in idx],
        "monte_carlo_xi_mean": [float(v) for v in mc.xi_mean],
        "nees_exp_coords": {
            k: {"mean": s.nees_mean, "bounds_95": list(s.nees_bounds), "dof": s.dof, "consistent": s.consistent}
            for k, s in scores.items()
        },
        "notes": [
            "First order for this chain (translation, then error): sigma_y = sqrt(s^2 sum_{m=0}^{99} m^2) = 10.001 m.",
            "The thesis's theoretical 10.1522 m is sqrt(s^2 sum_{m=1}^{100} m^2): the error before each translation, "
            "an off-by-one against the chain its Monte-Carlo samples.",
            "First order gives var rho_x = 0 and sigma_x = 0; the fourth order matches Monte-Carlo in exponential coordinates.",
            "Sampling the linearised T (I + hat xi) instead stretches the chain (its rotation parts are not orthonormal): "
            "mu_x comes out near 100 m, not the thesis's 99.25 m, so the thesis's Monte-Carlo sampled proper rotations.",
            "A per-compound 2n+1 unscented transform returns the first-order result here (each sigma point moves one factor only).",
            "A Gaussian in xi mapped through exp overstates sigma_x (both orders): the banana's xi is not Gaussian "
            f"(rho_x skewness {skew_rho_x:.2f}, correlation of rho_x with phi_z^2 {corr_rho_x_phi2:.2f} in the Monte-Carlo); "
            "the whole-chain cubature integrates the chain itself and gets the Cartesian moments.",
        ],
    }


def format_report(r: dict[str, Any]) -> str:
    """The readable table of :func:`compute`'s result."""
    lines = [
        "Thesis Table 3.1: 100 links of 1 m along x, 1 deg yaw sigma each "
        f"({r['chain']['runs']} runs, seed {r['chain']['seed']})",
        "",
        f"{'method':<52}{'mu_x [m]':>11}{'sigma_x':>10}{'mu_y':>10}{'sigma_y':>10}",
    ]
    for name, row in r["cartesian"].items():
        lines.append(f"{name:<52}{row[0]:>11.4f}{row[1]:>10.4f}{row[2]:>10.4f}{row[3]:>10.4f}")
    se = r["monte_carlo_standard_errors"]
    lines.append(f"{'  Monte-Carlo standard error':<52}{se[0]:>11.4f}{se[1]:>10.4f}{se[2]:>10.4f}{se[3]:>10.4f}")
    z = r["monte_carlo_vs_thesis_z"]
    lines.append(f"{'  (MC - thesis MC) / (sqrt(2) se)':<52}{z[0]:>11.2f}{z[1]:>10.2f}{z[2]:>10.2f}{z[3]:>10.2f}")
    lines += ["", "Covariance in exponential coordinates xi = log(T_nom^-1 T), final frame (diagonal; others 0):",
              f"{'method':<40}{'var rho_x':>12}{'var rho_y':>12}{'var phi_z':>12}{'ratios to Monte-Carlo':>30}"]
    for name, row in r["exp_coords_variance"].items():
        rat = r["exp_coords_ratio_to_monte_carlo"][name]
        lines.append(f"{name:<40}{row[0]:>12.5g}{row[1]:>12.5g}{row[2]:>12.5g}"
                     f"{'':>6}{rat[0]:>8.4f}{rat[1]:>8.4f}{rat[2]:>8.4f}")
    vs = r["exp_coords_monte_carlo_variance_standard_errors"]
    lines.append(f"{'  Monte-Carlo standard error':<40}{vs[0]:>12.3g}{vs[1]:>12.3g}{vs[2]:>12.3g}")
    lines += ["", "NEES of the Monte-Carlo samples in exponential coordinates (95 % chi-square bounds):"]
    for name, s in r["nees_exp_coords"].items():
        lo, hi = s["bounds_95"]
        lines.append(f"  {name:<14} mean NEES {s['mean']:.4f}  bounds [{lo:.4f}, {hi:.4f}]  dof {s['dof']}  "
                     f"{'consistent' if s['consistent'] else 'inconsistent'}")
    lines += [""] + [f"- {n}" for n in r["notes"]]
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="logs/reproduce", help="folder for banana.txt and banana.json (default: %(default)s)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of the table")
    parser.add_argument("--runs", type=int, default=10000, help="Monte-Carlo runs (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED, help="seed of the generator (default: %(default)s)")


def main(args: argparse.Namespace) -> int:
    check_writable_folder("--out", args.out)  # before any work: the results go there
    result = compute(args.runs, args.seed, backend="numba")
    text = format_report(result)
    out = Path(args.out)
    write_result(out, "banana.txt", text + "\n")
    write_result(out, "banana.json", json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2) if args.json else text)
    if not args.json:
        print(f"\nwritten: {out / 'banana.txt'}, {out / 'banana.json'}")
    return 0
