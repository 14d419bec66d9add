"""Reproduce thesis section 3.5 (sensitivity): Fig. 3.6 and 3.7 as PNG and a table of slopes.

One component's covariance of ``Grip_T_Knob`` is scaled by alpha = 0.2, 0.21, ..., 5 (eq. 3.43) and
the Frobenius norm of the final covariance is fitted with a line (slope, intercept, R^2), for every
link and for both arms' kinematics together ("robots"). Cases:

- identity: every covariance ``I_6`` (eq. 3.45, Fig. 3.6); the thesis finds the robot kinematics
  dominate.
- modelled: the component models' covariances (:func:`shared_control.models.thesis_setup.sensitivity_covariances`),
  the final covariance measured in mm and deg (SI gives the same ranking; both are in the JSON);
  the thesis (Fig. 3.7) finds the camera dominates and the robots barely matter.
- modelled, thesis units: the same covariances' numbers in mm^2 / deg^2 compounded with
  translations in m, a reconstruction of the thesis's likely mixed-unit arithmetic (erratum 9.7).

The means are used as the digest prints them (R_y(135 deg) for the 225 deg the text names;
``Tool2_T_Base2`` the exact inverse of the printed matrix, whose y is -0.1; ``Base2_T_Base1`` z = 1 m).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from shared_control.checks import check_writable_folder, write_result
from shared_control.uncertainty import sensitivity as sens

COMMAND = "reproduce sensitivity"

#: The three components the thesis discusses (section 3.5), drawn solid; the others dashed.
THESIS_THREE = ("camera", "hand_eye", "robots")
CASES: dict[str, dict[str, Any]] = {
    "identity": dict(case="identity", units=("m", "rad")),
    "modelled": dict(case="modelled", units=("mm", "deg")),
    "modelled_si": dict(case="modelled", units=("m", "rad")),
    "modelled_thesis_units": dict(case="modelled", thesis_mixed_units=True),
    "modelled_fourth_order": dict(case="modelled", units=("mm", "deg"), method="fourth_order"),
}
TITLES = {
    "identity": "all covariances I (thesis Fig. 3.6)",
    "modelled": "modelled covariances, norm in mm and deg (thesis Fig. 3.7)",
    "modelled_si": "modelled covariances, norm in SI (m, rad)",
    "modelled_thesis_units": "modelled, mm/deg numbers with m translations (thesis's mixed units)",
    "modelled_fourth_order": "modelled covariances, fourth-order compounding (Barfoot & Furgale 2014), mm and deg",
}


def run() -> dict[str, Any]:
    out: dict[str, Any] = {"alphas": [float(sens.THESIS_ALPHAS[0]), float(sens.THESIS_ALPHAS[-1]), 0.01], "cases": {}}
    for key, kw in CASES.items():
        curves = sens.thesis_study(**kw)
        i1 = int(np.argmin(np.abs(sens.THESIS_ALPHAS - 1.0)))
        out["cases"][key] = {
            "title": TITLES[key],
            "units": list(next(iter(curves.values())).units) if not kw.get("thesis_mixed_units") else ["mm*", "deg*"],
            "dominant": sens.dominant(curves),
            "dominant_of_thesis_three": sens.dominant(curves, THESIS_THREE),
            "sigma_at_alpha_1": [float(x) for x in curves["camera"].sigma[i1]],
            "components": {
                name: {"slope": c.slope, "intercept": c.intercept, "r2": c.r2,
                       "frobenius_min": float(c.frobenius[0]), "frobenius_max": float(c.frobenius[-1])}
                for name, c in curves.items()
            },
            "_curves": curves,
        }
    chain = sens.thesis_chain("modelled")
    rot_rad = float(chain[4].std[3:].max())
    dist_m = float(np.linalg.norm(chain[5].p))
    out["hand_eye_lever"] = {
        "hand_eye_rotation_std_deg": float(np.degrees(rot_rad)),
        "camera_to_knob_m": dist_m,
        "lever_arm_std_mm": rot_rad * dist_m * 1e3,
        "camera_translation_std_mm": float(chain[5].std[:3].max() * 1e3),
    }
    out["thesis_claims"] = {
        "identity_robots_dominate": out["cases"]["identity"]["dominant_of_thesis_three"] == "robots",
        "modelled_camera_dominates": out["cases"]["modelled"]["dominant"] == "camera",
        "modelled_robots_barely_matter": out["cases"]["modelled"]["components"]["robots"]["slope"]
        < 0.01 * max(c["slope"] for c in out["cases"]["modelled"]["components"].values()),
        "modelled_first_vs_fourth_order_max_slope_rel_diff": max(
            abs(c["slope"] - r4["slope"]) / abs(r4["slope"])
            for c, r4 in zip(out["cases"]["modelled"]["components"].values(),
                             out["cases"]["modelled_fourth_order"]["components"].values())
        ),
        "min_r2_identity_and_modelled": min(
            c["r2"] for key in ("identity", "modelled", "modelled_si") for c in out["cases"][key]["components"].values()
        ),
    }
    return out


def render(r: dict[str, Any]) -> str:
    lines = ["Sensitivity of Grip_T_Knob (thesis 3.5): Frobenius norm of the final covariance vs alpha = 0.2 ... 5", ""]
    for key, case in r["cases"].items():
        u = case["units"]
        unit = "numbers without units" if key == "identity" else f"norm in {u[0]}^2, {u[0]} {u[1]}, {u[1]}^2"
        lines.append(f"{case['title']}  [{unit}]")
        lines.append(f"   {'component':10s} {'slope':>11s} {'intercept':>11s} {'R^2':>9s}")
        for name, c in sorted(case["components"].items(), key=lambda kv: -kv[1]["slope"]):
            lines.append(f"   {name:10s} {c['slope']:11.4g} {c['intercept']:11.4g} {c['r2']:9.6f}")
        s = case["sigma_at_alpha_1"]
        lines.append(f"   dominant: {case['dominant']} "
                     f"(of camera, hand-eye, robots: {case['dominant_of_thesis_three']}); "
                     f"final sigma at alpha = 1: [{', '.join(f'{x:.3g}' for x in s)}] [{u[0]} x3, {u[1]} x3]")
        lines.append("")
    t = r["thesis_claims"]
    lines += [
        "Thesis's claims:",
        f"   identity, robot kinematics dominate:  {'holds' if t['identity_robots_dominate'] else 'does NOT hold'}",
        f"   modelled, the camera dominates:       {'holds' if t['modelled_camera_dominates'] else 'does NOT hold'}"
        + ("" if t["modelled_camera_dominates"] else f" (dominant: {r['cases']['modelled']['dominant']})"),
        *(
            []
            if r["cases"]["modelled"]["dominant"] != "hand_eye"
            else [
                "      why: the hand-eye's rotation std of {hand_eye_rotation_std_deg:.2f} deg acts over the "
                "{camera_to_knob_m:.3f} m from camera to knob, about {lever_arm_std_mm:.1f} mm at the knob, "
                "against the camera's own {camera_translation_std_mm:.2f} mm".format(**r["hand_eye_lever"])
            ]
        ),
        f"   modelled, the robots barely matter:   "
        f"{'holds' if t['modelled_robots_barely_matter'] else 'does NOT hold'}",
        f"   linear in alpha: min R^2 = {t['min_r2_identity_and_modelled']:.6f} (identity, modelled mm/deg and SI)",
        "   modelled slopes, first vs fourth order: max relative difference "
        f"{t['modelled_first_vs_fourth_order_max_slope_rel_diff']:.2g}"
        + (" (first order is adequate at these sizes)" if t["modelled_first_vs_fourth_order_max_slope_rel_diff"] < 0.01
           else ""),
    ]
    return "\n".join(lines)


def plot(r: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    for key, name in (("identity", "sensitivity_fig3_6_identity.png"), ("modelled", "sensitivity_fig3_7_modelled.png"),
                      ("modelled_thesis_units", "sensitivity_modelled_thesis_units.png")):
        case = r["cases"][key]
        curves = case["_curves"]
        top = case["dominant"]
        i1 = int(np.argmin(np.abs(sens.THESIS_ALPHAS - 1.0)))
        fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4.5))
        for n, (comp, c) in enumerate(curves.items()):
            style = "-" if comp in THESIS_THREE else "--"
            kw = dict(lw=1.6 if style == "-" else 1.0, color=f"C{n}")
            ax.plot(c.alphas, c.frobenius, style, label=f"{comp} (slope {c.slope:.3g}, R² {c.r2:.4f})", **kw)
            if comp != top:
                bx.plot(c.alphas, c.frobenius - c.frobenius[i1], style, label=comp, **kw)
        unit = "identity: no units" if key == "identity" else f"{case['units'][0]}, {case['units'][1]}"
        ax.set_ylabel(f"||Sigma_final||_F  [{unit}]")
        ax.set_title(f"{case['title']}", fontsize=9)
        bx.set_ylabel("change from alpha = 1")
        bx.set_title(f"all but the dominant component ({top}), change from alpha = 1", fontsize=9)
        for a in (ax, bx):
            a.set_xlabel("alpha (gain on one component's covariance)")
            a.grid(True, alpha=0.3)
            a.legend(fontsize=7)
        fig.suptitle("Grip_T_Knob sensitivity (thesis 3.5)", fontsize=10)
        fig.tight_layout()
        path = out / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(path)
    return files


def _public(r: dict[str, Any]) -> dict[str, Any]:
    cases = {k: {kk: vv for kk, vv in v.items() if not kk.startswith("_")} for k, v in r["cases"].items()}
    return {**r, "cases": cases}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="logs/reproduce",
                        help="folder for the PNGs, sensitivity.txt and .json (default: %(default)s)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of the table")


def main(args: argparse.Namespace) -> int:
    check_writable_folder("--out", args.out)  # before any work: the results go there
    result = run()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)  # the plots go there first
    files = plot(result, out)
    text = render(result)
    public = _public(result)
    write_result(out, "sensitivity.txt", text + "\n")
    write_result(out, "sensitivity.json", json.dumps(public, indent=2) + "\n")
    print(json.dumps(public, indent=2) if args.json else text)
    if not args.json:
        print("\nwritten: " + ", ".join(str(p) for p in [*files, out / "sensitivity.txt", out / "sensitivity.json"]))
    return 0
