"""Print the model card: every component error model, its parameters, units, sources and covariances.

For the distance-dependent models (camera, object-pose fit, vision) the standard deviations are
given at a few distances (camera models in camera axes; the fit and vision models in the object
frame, the object facing the camera with its axis tilted 135 deg towards it); for the
static ones (hand-eye, robot, Vicon, tool and base calibration) once. Standard deviations are in mm
and deg; ``--json`` gives the full covariances in SI (m^2, m rad, rad^2).
"""

from __future__ import annotations

import argparse
import json
import math

COMMAND = "models"
DISTANCES = (0.5, 0.65, 0.8, 1.0, 1.2, 1.5)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the card as JSON (covariances in SI)")
    parser.add_argument("--distances", type=float, nargs="+", default=list(DISTANCES),
                        help="object distances [m] for the camera models (default: %(default)s)")


def build(distances) -> list[dict]:
    import numpy as np

    from shared_control.models.base_calibration import BaseCalibrationModel
    from shared_control.models.camera import METHODS, CameraModel
    from shared_control.models.hand_eye import HandEyeModel
    from shared_control.models.matching import InverseScoreGain, MatchingModel
    from shared_control.models.object_pose import ObjectPoseModel
    from shared_control.models.robot import kuka, vicon
    from shared_control.models.tool_calibration import ToolCalibrationModel
    from shared_control.models.vision import VisionModel
    from shared_control.uncertainty import se3

    def facing(z):
        return se3.transform(se3.rot_x(0.75 * math.pi), [0.0, 0.0, z])

    def entry(model, covs):
        return {"name": model.name, "source": model.source,
                "parameters": [{"name": p.name, "value": p.value, "unit": p.unit, "source": p.source}
                               for p in model.parameters()],
                "covariances": covs}

    def cov_rec(label, cov):
        cov = np.asarray(cov)
        s = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        return {"at": label, "sigma_mm": (s[:3] * 1e3).tolist(), "sigma_deg": np.degrees(s[3:]).tolist(),
                "cov_si": cov.tolist()}

    card = []
    for method in METHODS:
        cam = CameraModel.default(method)
        recs = [cov_rec(f"{z:g} m (camera axes)", cam.pose(se3.transform(p=[0.0, 0.0, z])).cov)
                for z in distances if cam.detectable(z)]
        e = entry(cam, recs)
        e["name"] = f"camera ({method})"
        card.append(e)
    op = ObjectPoseModel.default()
    recs = []
    for z in distances:
        if op.camera.detectable(z):
            rec = cov_rec(f"{z:g} m", op.fit_covariance(facing(z)))
            rec["points"] = int(len(op.visible_points(facing(z))))
            recs.append(rec)
    e = entry(op, recs)
    e["name"] = "object_pose (least-squares fit term only)"
    card.append(e)
    vis = VisionModel.default()
    card.append(entry(vis, [cov_rec(f"{z:g} m, score 0.8", vis.pose(facing(z), score=0.8).cov)
                            for z in distances if vis.object_pose.camera.detectable(z)]))
    m = MatchingModel.default()
    e = entry(m, [])
    e["gain"] = {f"{s:g}": {"thesis": m.mapping.gain(s), "1/S": InverseScoreGain().gain(s)}
                 for s in (0.0, 0.1, 0.25, 0.5, 0.75, 1.0)}
    card.append(e)
    he = HandEyeModel.from_file()
    card.append(entry(he, [cov_rec("Cam_T_Tool (eq. 2.14, tool frame)", he.cov_tool),
                           cov_rec("Tool1_T_Cam (inverse, camera frame)", he.tool_T_cam().cov)]))
    k = kuka()
    card.append(entry(k, [cov_rec("still", k.covariance(0.0)), cov_rec("after 3600 s", k.covariance(3600.0))]))
    card.append(entry(vicon(), [cov_rec("any", vicon().covariance())]))
    tc = ToolCalibrationModel.from_file()
    card.append(entry(tc, [cov_rec("Grip_T_Tool2", tc.pose().cov)]))
    bc = BaseCalibrationModel.from_file()
    from shared_control.models.thesis_setup import sensitivity_transforms

    card.append(entry(bc, [cov_rec("Base_T_Ext (one arm, runs)", bc.cov_ext),
                           cov_rec("Base2_T_Base1 (eq. 2.20, sensitivity setup)",
                                   bc.pose(sensitivity_transforms()["base"]).cov)]))
    return card


def render(card: list[dict]) -> str:
    lines = []
    for e in card:
        lines.append(f"== {e['name']}  [{e['source']}]")
        for p in e["parameters"]:
            v = p["value"]
            v = f"{v:.6g}" if isinstance(v, float) else str(v)
            lines.append(f"   {p['name']:24s} {v:>28s} {p['unit']:12s} {p['source']}")
        if "gain" in e:
            lines.append("   score      G thesis   G 1/S")
            for s, g in e["gain"].items():
                lines.append(f"   {s:>5s}     {g['thesis']:8.4f}  {g['1/S']:7.4f}")
        for c in e["covariances"]:
            extra = f"  ({c['points']} points)" if "points" in c else ""
            lines.append(f"   sigma at {c['at']:40s} " + " ".join(f"{v:7.4f}" for v in c["sigma_mm"]) + " mm | "
                         + " ".join(f"{v:7.4f}" for v in c["sigma_deg"]) + " deg" + extra)
        lines.append("")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    from shared_control.errors import InputError

    for z in args.distances:
        if not z > 0.0:
            raise InputError(f"--distances: expected distances > 0 m, got {z}")
    card = build(args.distances)
    print(json.dumps(card, indent=1) if args.json else render(card))
    return 0
