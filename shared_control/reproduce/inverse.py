"""Reproduce thesis section 3.4 (inverse propagation): its J^T formula against the corrected J^-1.

The chain is the thesis's ``Grip_T_Knob`` (digest section 6, :mod:`..uncertainty.sensitivity`); the
unknown component is robot 1 (``Base1_T_Tool1``), with prefix ``Grip_T_Base1`` and suffix
``Tool1_T_Knob``, whose translation (0, -0.3, 1.05) m makes ``J_Tn`` non-orthogonal, so the thesis's
``J_Tn^T`` is not ``J_Tn^-1`` (erratum 9.1). The report shows:

1. Round trip: the requirement is what the chain achieves (``Sf`` = the final covariance with
   robot 1's own covariance); the largest admissible covariance should be robot 1's, and
   ``forward(inverse(Sf))`` should give ``Sf`` back. Both cases (all identity; modelled), both
   formulas, and the same on seeded random chains with translations.
2. An infeasible requirement (the knob to 1 mm and 0.5 deg, 1 sigma per axis): the verdict and
   the directions no robot can fix, with their negative eigenvalues; no specification is given.
3. The workspace version: robot 1 at 200 poses (a 20 cm cube, +-10 deg about the nominal, seeded),
   the knob fixed in ``base1`` so the camera's view and its modelled covariance change with the
   pose; one maximum-volume specification for an isotropic 50 mm / 3 deg requirement, checked by
   forward propagation at every pose.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from shared_control.checks import check_writable_folder, write_result
from shared_control.uncertainty import inverse as inv
from shared_control.uncertainty import se3
from shared_control.uncertainty.compound import compose_chain
from shared_control.uncertainty.pose import UncertainPose
from shared_control.uncertainty.sensitivity import thesis_chain

COMMAND = "reproduce inverse"

ROBOT1 = 3  # index of Base1_T_Tool1 in the thesis chain
DEFAULT_SEED = 20180101
N_RANDOM_CHAINS = 200
N_WORKSPACE = 200
#: The infeasible example's requirement: 1 mm, 0.5 deg (1 sigma per axis) of the knob in the gripper.
TIGHT_REQUIREMENT = (1.0e-3, float(np.radians(0.5)))
#: The workspace example's requirement: 50 mm, 3 deg.
LOOSE_REQUIREMENT = (50.0e-3, float(np.radians(3.0)))
MM_DEG = np.r_[[1e3] * 3, [180.0 / np.pi] * 3]


def _iso(sig_m: float, sig_rad: float) -> np.ndarray:
    return np.diag([sig_m**2] * 3 + [sig_rad**2] * 3)


def round_trip(chain: list[UncertainPose], k: int) -> dict[str, Any]:
    """Both formulas on ``Sf`` = the chain's own final covariance, unknown link ``k``."""
    S_true = np.array(chain[k].cov)
    Sf = compose_chain(chain).cov
    pre, suf = compose_chain(chain[:k]), compose_chain(chain[k + 1 :])
    out: dict[str, Any] = {"suffix_translation_m": suf.T[:3, 3].tolist()}
    for formula in ("corrected", "thesis"):
        res = inv.inverse_propagate(chain[:k], chain[k].T, chain[k + 1 :], Sf, formula=formula)
        fwd = inv.forward_covariance(pre.T, pre.cov, chain[k].T, res.upper_bound, suf.T, suf.cov)
        out[formula] = {
            "feasible": res.feasible,
            "min_eigenvalue": float(res.eigenvalues[0]),
            "spec_error": inv.relative_error(res.upper_bound, S_true),
            "round_trip_error": inv.relative_error(fwd, Sf),
        }
    return out


def random_chains(seed: int, n: int = N_RANDOM_CHAINS) -> dict[str, float]:
    """Round-trip errors on ``n`` random chains (1-3 links each side, translations up to 0.8 m)."""
    rng = np.random.default_rng(seed)

    def cov():
        A = rng.normal(size=(6, 6)) * np.r_[[5e-3] * 3, [2e-2] * 3][:, None]
        return A @ A.T / 6.0

    def link():
        return UncertainPose(se3.exp(np.r_[rng.uniform(-0.8, 0.8, 3), rng.normal(size=3)]), cov())

    errs: dict[str, list[float]] = {"corrected": [], "thesis": []}
    for _ in range(n):
        chain = [link() for _ in range(rng.integers(1, 4))]
        k = len(chain)
        chain += [link()] + [link() for _ in range(rng.integers(1, 4))]
        r = round_trip(chain, k)
        for f in errs:
            errs[f].append(r[f]["round_trip_error"])
    return {
        "n_chains": n,
        "corrected_max": float(np.max(errs["corrected"])),
        "thesis_min": float(np.min(errs["thesis"])),
        "thesis_median": float(np.median(errs["thesis"])),
    }


def infeasible_example(chain: list[UncertainPose], k: int) -> dict[str, Any]:
    res = inv.inverse_propagate(chain[:k], chain[k].T, chain[k + 1 :], _iso(*TIGHT_REQUIREMENT))
    return {
        "requirement_sigma_mm_deg": [TIGHT_REQUIREMENT[0] * 1e3, float(np.degrees(TIGHT_REQUIREMENT[1]))],
        "feasible": res.feasible,
        "verdict": res.verdict,
        "directions": [{"description": d.description, "eigenvalue": d.eigenvalue} for d in res.infeasible_directions],
        "achieved_sigma_mm_deg": (np.sqrt(np.diag(compose_chain(chain).cov)) * MM_DEG).tolist(),
    }


def workspace_example(chain: list[UncertainPose], k: int, seed: int, n: int = N_WORKSPACE) -> dict[str, Any]:
    """Robot 1 over ``n`` poses; the knob fixed in base1, the camera model re-evaluated at each pose."""
    from shared_control.models.camera import CameraModel

    camera = CameraModel.default("thesis")
    pre = compose_chain(chain[:k])
    robot, hand_eye, cam = chain[k], chain[k + 1], chain[k + 2]
    T_base1_knob = robot.T @ hand_eye.T @ cam.T
    rng = np.random.default_rng(seed)
    d = np.c_[rng.uniform(-0.1, 0.1, (n, 3)), np.radians(rng.uniform(-10.0, 10.0, (n, 3)))]
    Ts = robot.T @ se3.exp(d)
    T_suf, S_suf = [], []
    for T in Ts:
        T_cam_knob = se3.inv(T @ hand_eye.T) @ T_base1_knob
        c = camera.pose(T_cam_knob, distance=float(np.linalg.norm(T_cam_knob[:3, 3])), parent="cam1", child="knob")
        s = compose_chain([hand_eye, c])
        T_suf.append(s.T)
        S_suf.append(s.cov)
    Sf = _iso(*LOOSE_REQUIREMENT)
    w = inv.workspace_spec(pre.T, pre.cov, Ts, np.stack(T_suf), np.stack(S_suf), Sf, frame="tool1")
    nominal = inv.inverse_propagate(chain[:k], robot.T, chain[k + 1 :], Sf)
    out: dict[str, Any] = {
        "n_poses": n,
        "requirement_sigma_mm_deg": [LOOSE_REQUIREMENT[0] * 1e3, float(np.degrees(LOOSE_REQUIREMENT[1]))],
        "feasible": w.feasible,
        "verdict": w.verdict,
        "nominal_pose_feasible": nominal.feasible,
        "nominal_bound_sigma_mm_deg": (np.sqrt(np.clip(np.diag(nominal.upper_bound), 0, None)) * MM_DEG).tolist(),
        "robot_model_sigma_mm_deg": (np.sqrt(np.diag(robot.cov)) * MM_DEG).tolist(),
    }
    if w.feasible and w.spec is not None:
        out |= {
            "spec_sigma_mm_deg": (np.sqrt(np.diag(w.spec)) * MM_DEG).tolist(),
            "active_poses": w.active.tolist(),
            "worst_forward_margin": float(w.forward_margin.min()),
            "duality_gap": w.duality_gap,
            "volume_ratio_to_nominal": float(np.exp(0.5 * (w.log_det - np.linalg.slogdet(nominal.spec)[1]))),
        }
    return out


def run(seed: int = DEFAULT_SEED) -> dict[str, Any]:
    chains = {case: thesis_chain(case) for case in ("identity", "modelled")}
    return {
        "component": "robot1 (Base1_T_Tool1)",
        "round_trip": {case: round_trip(ch, ROBOT1) for case, ch in chains.items()},
        "random_chains": random_chains(seed),
        "infeasible": infeasible_example(chains["modelled"], ROBOT1),
        "workspace": workspace_example(chains["modelled"], ROBOT1, seed),
        "seed": seed,
    }


def _fmt(v: list[float]) -> str:
    return "[" + ", ".join(f"{x:.3g}" for x in v) + "]"


def render(r: dict[str, Any]) -> str:
    rt = r["round_trip"]
    lines = [
        "Inverse propagation (thesis 3.4), thesis chain Grip_T_Knob, unknown component " + r["component"],
        f"suffix Tool1_T_Knob translation {_fmt(rt['identity']['suffix_translation_m'])} m: J_Tn^T != J_Tn^-1",
        "",
        "1. Round trip, Sf = the chain's own final covariance (the answer should be robot 1's covariance)",
        f"   {'case':9s} {'formula':10s} {'verdict':10s} {'min eig S':>11s} {'|S-S1|/|S1|':>12s} "
        f"{'|fwd(S)-Sf|/|Sf|':>17s}",
    ]
    for case, v in rt.items():
        for f in ("corrected", "thesis"):
            x = v[f]
            verdict = "feasible" if x["feasible"] else "infeasible"
            lines.append(
                f"   {case:9s} {f:10s} {verdict:10s} {x['min_eigenvalue']:11.3g} {x['spec_error']:12.3g} "
                f"{x['round_trip_error']:17.3g}"
            )
    rc = r["random_chains"]
    lines += [
        f"   {rc['n_chains']} random chains with translations: corrected max {rc['corrected_max']:.2g}; "
        f"thesis min {rc['thesis_min']:.2g}, median {rc['thesis_median']:.2g} (relative error of fwd(S) vs Sf)",
        "   (the thesis's formula also calls the modelled system's own performance infeasible)"
        if not rt["modelled"]["thesis"]["feasible"]
        else "",
        "",
        "2. Infeasible requirement, modelled case: knob to {:g} mm / {:g} deg (1 sigma per axis)".format(
            *r["infeasible"]["requirement_sigma_mm_deg"]
        ),
        f"   the chain now achieves sigma [mm x3, deg x3] {_fmt(r['infeasible']['achieved_sigma_mm_deg'])}",
        f"   verdict: {r['infeasible']['verdict']}",
        "",
    ]
    w = r["workspace"]
    lines += [
        f"3. Workspace: robot 1 at {w['n_poses']} poses (20 cm cube, +-10 deg), requirement "
        f"{w['requirement_sigma_mm_deg'][0]:g} mm / {w['requirement_sigma_mm_deg'][1]:g} deg",
        f"   {w['verdict']}",
        f"   nominal pose alone: bound sigma {_fmt(w['nominal_bound_sigma_mm_deg'])} [mm, deg]",
    ]
    if w["feasible"]:
        lines += [
            f"   workspace spec:     sigma {_fmt(w['spec_sigma_mm_deg'])} [mm, deg] "
            f"(volume {w['volume_ratio_to_nominal']:.3g} x the nominal bound's; duality gap {w['duality_gap']:.1g})",
            f"   robot 1's model:    sigma {_fmt(w['robot_model_sigma_mm_deg'])} [mm, deg]",
        ]
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="logs/reproduce",
                        help="folder for inverse.txt and inverse.json (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED,
                        help="seed of the random chains and poses (default: %(default)s)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of the table")


def main(args: argparse.Namespace) -> int:
    check_writable_folder("--out", args.out)  # before any work: the results go there
    result = run(args.seed)
    text = render(result)
    out = Path(args.out)
    write_result(out, "inverse.txt", text + "\n")
    write_result(out, "inverse.json", json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2) if args.json else text)
    if not args.json:
        print(f"\nwritten: {out / 'inverse.txt'}, {out / 'inverse.json'}")
    return 0
