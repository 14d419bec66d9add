"""Validate the estimator in simulation (thesis Table 4.1 analogue): predicted sigma and NEES vs truth.

One arm carries the camera; the object's pose in the robot base frame is estimated through

    Base1_T_Knob = Base1_T_Tool1 . Tool1_T_Cam . Cam_T_Knob           (the thesis's validation chain)

at camera-object distances 0.62, 0.79, 0.94 and 1.053 m (Table 4.1), the arm in a different random
pose in every trial (camera at x 0.3-0.7 m, y -0.2-0.2 m, z 0.5-0.9 m in the base frame, optical
axis within 35 deg of a direction 60 deg below the horizontal, random roll; the object within 4 cm
of the optical axis, its axis tilted 120-150 deg so that its top and side face the camera).

Simulated truth and sensors (the estimator never sees the truth):

- hand-eye: the calibrated ``Tool1_T_Cam`` (eq. 2.13/2.14 inverted) is the estimate; the true one is
  ``T_est exp(xi)``, ``xi ~ N(0, Sigma_handeye)``, drawn once per trial (a calibration bias);
- robot: the reported ``Base1_T_Tool1`` is ``T_true exp(-xi)``, ``xi ~ N(0, 0.0248 mm^2 I3)``, once per
  trial (a kinematic error is systematic for a configuration);
- camera, every frame: the visible model points of the knob, moved by the true ``Cam_T_Knob``, get a
  common translation ``~ N(0, C_cam(z))`` and independent stereo noise per point; a least-squares
  rigid fit (Kabsch) of the model to them is the measured pose; score 0.9 (G = 1.004).

The estimator (:class:`ChainEstimator`, 100 Hz) gets the measured poses with the models'
covariances (vision: camera + least-squares fit + score gain; hand-eye eq. 2.14; robot eq. 2.17).
Errors are ``xi = log(T_est^-1 T_true)``, reported with their axes turned into the base frame
(``blockdiag(R, R) xi``: position and rotation error of the object in base axes).

(a) the thesis's way: one trial per distance, 1000 frames, hand-eye covariance set to 0 in the
    prediction, prediction from the first frame against the spread of all frames about their mean
    (no truth, so the fixed calibration and kinematic biases are invisible).
(b) 1000 independent trials per distance, every calibration error drawn per trial and one frame
    each: predicted sigma (root mean predicted variance) against the observed spread about the
    truth, and the mean NEES against its two-sided 95 % chi-square bounds (6 dof), for first-order
    and fourth-order propagation, and for a thesis-style vision model without rotational variance.
(c) as (b) with the hand-eye calibration exact (in truth and prediction): its 1.5 deg rotational
    error would otherwise dominate every axis of (b), hiding the vision and robot models.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from shared_control.checks import check_writable_folder, write_result

COMMAND = "reproduce validation"
DISTANCES = (0.62, 0.79, 0.94, 1.053)
DEFAULT_SEED = 20180131
SCORE = 0.9
AXES = ("x", "y", "z", "rx", "ry", "rz")


def _setup():
    from shared_control.estimation import ChainEstimator, LinkSpec
    from shared_control.models.hand_eye import HandEyeModel
    from shared_control.models.robot import kuka
    from shared_control.models.vision import VisionModel

    vision = VisionModel.default("stereo")
    vision_thesis = VisionModel(vision.object_pose, vision.matching, include_fit=False)
    links = [LinkSpec("robot1", "base1", "tool1", 20), LinkSpec("hand_eye", "tool1", "cam1"),
             LinkSpec("camera", "cam1", "knob", 250)]
    return vision, vision_thesis, HandEyeModel.from_file(), kuka(), links, ChainEstimator


def _random_rotation_about(rng: np.random.Generator, axis_cone_rad: float):
    """A camera orientation: optical axis (z) within ``axis_cone_rad`` of forward-down, random roll."""
    from shared_control.uncertainty import se3

    base = se3.rot_y(math.radians(150.0))  # z axis pointing forward and down
    tilt = rng.uniform(0.0, axis_cone_rad)
    az = rng.uniform(0.0, 2 * math.pi)
    axis = np.array([math.cos(az), math.sin(az), 0.0])
    return base @ se3.so3_exp(axis * tilt) @ se3.rot_z(rng.uniform(-math.pi, math.pi))


def _trial_poses(rng: np.random.Generator, d: float, T_tool_cam_true):
    """True ``Base1_T_Tool1`` and ``Cam_T_Knob`` of one trial."""
    from shared_control.uncertainty import se3

    T_base_cam = se3.transform(_random_rotation_about(rng, math.radians(35.0)),
                               [rng.uniform(0.3, 0.7), rng.uniform(-0.2, 0.2), rng.uniform(0.5, 0.9)])
    T_base_tool = T_base_cam @ se3.inv(T_tool_cam_true)
    R_obj = se3.rot_x(math.radians(rng.uniform(120.0, 150.0))) @ se3.rot_z(rng.uniform(-math.pi, math.pi))
    R_obj = se3.rot_z(rng.uniform(-math.pi, math.pi)) @ R_obj
    T_cam_obj = se3.transform(R_obj, [rng.uniform(-0.04, 0.04), rng.uniform(-0.04, 0.04), d])
    return T_base_tool, T_cam_obj


def _measure(rng: np.random.Generator, vision, T_cam_obj_true, n_frames: int):
    """Simulated matcher: ``n_frames`` fitted ``Cam_T_Knob`` (F, 4, 4) from noisy visible points."""
    from shared_control.models.object_pose import fit_rigid

    op = vision.object_pose
    q = op.visible_points(T_cam_obj_true)
    S = op.point_covariances(T_cam_obj_true, q)
    L = np.linalg.cholesky(S)
    C = op.camera.covariance_camera(float(T_cam_obj_true[2, 3]))
    m_true = q @ T_cam_obj_true[:3, :3].T + T_cam_obj_true[:3, 3]
    common = rng.standard_normal((n_frames, 3)) * np.sqrt(np.diag(C))
    pts = m_true[None] + common[:, None, :] + np.einsum("nij,fnj->fni", L, rng.standard_normal((n_frames, len(q), 3)))
    return fit_rigid(q, pts)


def _base_axes(T_est, xi, cov):
    """Rotate local errors (N, 6) and covariances (N, 6, 6) into base axes: blockdiag(R, R)."""
    B = np.zeros(T_est.shape[:-2] + (6, 6))
    B[..., :3, :3] = T_est[..., :3, :3]
    B[..., 3:, 3:] = T_est[..., :3, :3]
    return np.einsum("nij,nj->ni", B, xi), B @ cov @ np.swapaxes(B, -1, -2)


def _estimate(est, k, robot_pose, hand_eye_pose, vision_pose):
    """Publish trial ``k``'s three inputs (stamped at its tick) and run one estimator tick."""
    from shared_control.estimation import Sample

    now = k * est.period
    est.publish("robot1", Sample(robot_pose, now, k), now)
    est.publish("hand_eye", Sample(hand_eye_pose, now, k), now)
    est.publish("camera", Sample(vision_pose, now, k), now)
    return est.tick(now)


def run_thesis_way(seed: int, n_frames: int = 1000, distances=DISTANCES, method: str = "fourth_order") -> list[dict]:
    """(a): one trial per distance, ``n_frames`` frames, hand-eye covariance 0 in the prediction."""
    from shared_control.uncertainty import se3
    from shared_control.uncertainty.consistency import nees, nees_bounds
    from shared_control.uncertainty.pose import UncertainPose

    vision, _, hand_eye, robot, links, est_cls = _setup()
    rows = []
    for i, d in enumerate(distances):
        rng = np.random.default_rng([seed, 0, i])
        he_est = hand_eye.pose()
        T_tool_cam_true = he_est.T @ se3.exp(he_est.sample_errors(rng, 1)[0])
        T_base_tool_true, T_cam_obj_true = _trial_poses(rng, d, T_tool_cam_true)
        rp = robot.pose(T_base_tool_true)
        T_base_tool_meas = T_base_tool_true @ se3.exp(-rp.sample_errors(rng, 1)[0])
        T_cam_obj_meas = _measure(rng, vision, T_cam_obj_true, n_frames)
        T_true = T_base_tool_true @ T_tool_cam_true @ T_cam_obj_true
        robot_pose = robot.pose(T_base_tool_meas)
        he_zero = UncertainPose(he_est.T, np.zeros((6, 6)), "tool1", "cam1")
        first = vision.observe(T_cam_obj_meas[0], SCORE)
        out = _estimate(est_cls(links, method=method), 0, robot_pose, he_zero, first.pose)
        T_est = T_base_tool_meas[None] @ he_est.T[None] @ T_cam_obj_meas
        xi = se3.log(se3.inv(T_est) @ T_true[None])
        e, _ = _base_axes(T_est, xi, np.broadcast_to(np.eye(6), (n_frames, 6, 6)))
        _, cov_b = _base_axes(out.T_peg_hole_est[None], np.zeros((1, 6)), out.cov_hole[None])
        spread = e - e.mean(axis=0)
        pred = np.sqrt(np.diag(cov_b[0]))
        obs = spread.std(axis=0, ddof=1)
        n = float(np.mean(nees(spread, cov_b[0])))
        lo, hi = nees_bounds(6, n_frames)
        rows.append({"distance_m": d, "pred_sigma": pred.tolist(), "obs_sigma": obs.tolist(),
                     "bias": e.mean(axis=0).tolist(), "nees": n, "nees_bounds": [lo, hi], "frames": n_frames})
    return rows


def run_trials(seed: int, n_trials: int = 1000, distances=DISTANCES, hand_eye_error: bool = True) -> list[dict]:
    """(b): ``n_trials`` independent trials per distance, one frame each; three predictions.

    ``hand_eye_error=False`` is (c): the hand-eye calibration exact in truth and in the prediction
    (covariance 0), so robot and vision alone are checked, without the hand-eye's ~1.5 deg
    rotational error dominating the spread.
    """
    from shared_control.errors import InputError
    from shared_control.uncertainty import se3
    from shared_control.uncertainty.consistency import nees, nees_bounds
    from shared_control.uncertainty.pose import UncertainPose

    vision, vision_thesis, hand_eye, robot, links, est_cls = _setup()
    he_est = hand_eye.pose()
    if not hand_eye_error:
        he_est = UncertainPose(he_est.T, np.zeros((6, 6)), "tool1", "cam1")
    variants = {"first_order": (True, est_cls(links, method="first_order")),
                "fourth_order": (True, est_cls(links, method="fourth_order")),
                "no_rotation_first_order": (False, est_cls(links, method="first_order"))}
    rows = []
    for i, d in enumerate(distances):
        rng = np.random.default_rng([seed, 1 if hand_eye_error else 2, i])
        T_est = np.empty((n_trials, 4, 4))
        T_true = np.empty((n_trials, 4, 4))
        covs = {k: np.empty((n_trials, 6, 6)) for k in variants}
        for t in range(n_trials):
            T_tool_cam_true = he_est.T @ se3.exp(he_est.sample_errors(rng, 1)[0]) if hand_eye_error else he_est.T
            T_base_tool_true, T_cam_obj_true = _trial_poses(rng, d, T_tool_cam_true)
            T_base_tool_meas = T_base_tool_true @ se3.exp(-robot.pose(T_base_tool_true).sample_errors(rng, 1)[0])
            T_cam_obj_meas = _measure(rng, vision, T_cam_obj_true, 1)[0]
            robot_pose = robot.pose(T_base_tool_meas)
            dets = {True: vision.observe(T_cam_obj_meas, SCORE), False: vision_thesis.observe(T_cam_obj_meas, SCORE)}
            for k, (full, est) in variants.items():
                out = _estimate(est, i * n_trials + t, robot_pose, he_est, dets[full].pose)
                covs[k][t] = out.cov_hole
            T_est[t] = out.T_peg_hole_est
            T_true[t] = T_base_tool_true @ T_tool_cam_true @ T_cam_obj_true
        xi = se3.log(se3.inv(T_est) @ T_true)
        lo, hi = nees_bounds(6, n_trials)
        row: dict[str, Any] = {"distance_m": d, "trials": n_trials, "nees_bounds": [lo, hi],
                               "nees_translation_bounds": list(nees_bounds(3, n_trials))}
        e_b = None
        for k in variants:
            e_b, cov_b = _base_axes(T_est, xi, covs[k])
            pred = np.sqrt(np.mean(np.diagonal(cov_b, axis1=1, axis2=2), axis=0))
            try:
                n = float(np.mean(nees(xi, covs[k])))
            except InputError:  # a singular prediction (no rotational variance anywhere)
                n = float("inf")
            nt = float(np.mean(nees(xi[:, :3], covs[k][:, :3, :3])))
            row[k] = {"pred_sigma": pred.tolist(), "nees": n, "nees_translation": nt}
        assert e_b is not None
        row["obs_sigma"] = e_b.std(axis=0, ddof=1).tolist()
        row["obs_mean"] = e_b.mean(axis=0).tolist()
        rows.append(row)
    return rows


def thesis_table() -> list[dict]:
    from shared_control.models import datafiles

    t = datafiles.read_table(datafiles.data_path("validation_table_4_1.csv"))
    return [{"distance_m": float(t["distance"][i]),
             "pred_mm": [float(t[f"{a}_pred"][i] * 1e3) for a in "xyz"],
             "exp_mm": [float(t[f"{a}_exp"][i] * 1e3) for a in "xyz"]} for i in range(t.n_rows)]


def run(seed: int = DEFAULT_SEED, n_frames: int = 1000, n_trials: int = 1000, distances=DISTANCES) -> dict:
    """Both validations and the thesis's Table 4.1; a JSON-ready dict."""
    return {"seed": seed, "score": SCORE, "thesis_table_4_1": thesis_table(),
            "thesis_way": {m: run_thesis_way(seed, n_frames, distances, m) for m in ("first_order", "fourth_order")},
            "trials": run_trials(seed, n_trials, distances),
            "trials_exact_hand_eye": run_trials(seed, n_trials, distances, hand_eye_error=False)}


def _fmt(v: list[float]) -> str:
    return " ".join(f"{x * 1e3:6.3f}" for x in v[:3]) + " | " + " ".join(f"{math.degrees(x):6.3f}" for x in v[3:])


def report(res: dict) -> str:
    lines = ["Validation of the estimator in simulation (thesis Table 4.1 analogue)",
             "sigma: x y z [mm] | rx ry rz [deg], object error in robot-base axes", ""]
    lines.append("Thesis Table 4.1 (mm):  d    x pred  x exp   y pred  y exp   z pred  z exp")
    for r in res["thesis_table_4_1"]:
        p, e = r["pred_mm"], r["exp_mm"]
        lines.append(f"                      {r['distance_m']:.3f} " + "  ".join(f"{p[k]:6.4f} {e[k]:6.4f}" for k in range(3)))
    lines += ["", "(a) thesis's way: 1 trial, 1000 frames, hand-eye covariance 0, spread about the mean"]
    for m, rows in res["thesis_way"].items():
        for r in rows:
            lines.append(f"  {m:12s} d={r['distance_m']:.3f}  pred {_fmt(r['pred_sigma'])}")
            lines.append(f"  {'':12s}          obs  {_fmt(r['obs_sigma'])}   NEES {r['nees']:.2f} "
                         f"[{r['nees_bounds'][0]:.2f}, {r['nees_bounds'][1]:.2f}]")
    for key, title in (("trials", "(b) {n} independent trials per distance, errors about the truth"),
                       ("trials_exact_hand_eye", "(c) as (b) with the hand-eye calibration exact (robot and vision only)")):
        lines += ["", title.format(n=res[key][0]["trials"])]
        lines += _trial_lines(res[key])
    return "\n".join(lines)


def _trial_lines(rows: list[dict]) -> list[str]:
    lines = []
    for r in rows:
        lo, hi = r["nees_bounds"]
        lines.append(f"  d={r['distance_m']:.3f}  observed           {_fmt(r['obs_sigma'])}")
        for k in ("first_order", "fourth_order", "no_rotation_first_order"):
            v = r[k]
            ratio = np.array(v["pred_sigma"]) / np.array(r["obs_sigma"])
            inside = "inside" if lo <= v["nees"] <= hi else "OUTSIDE"
            tlo, thi = r["nees_translation_bounds"]
            lines.append(f"          {k:24s} {_fmt(v['pred_sigma'])}   pred/obs {ratio.min():.2f}-{ratio.max():.2f}"
                         f"   NEES {v['nees']:.3g} [{lo:.2f}, {hi:.2f}] {inside}"
                         f"   NEES(xyz) {v['nees_translation']:.3g} [{tlo:.2f}, {thi:.2f}]")
    return lines


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="logs/reproduce", help="folder for the report (default: %(default)s)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED, help="random seed (default: %(default)s)")
    parser.add_argument("--frames", type=int, default=1000, help="frames in the thesis-way trial (default: %(default)s)")
    parser.add_argument("--trials", type=int, default=1000, help="independent trials per distance (default: %(default)s)")


def main(args: argparse.Namespace) -> int:
    check_writable_folder("--out", args.out)  # before any work: the results go there
    from shared_control.errors import InputError

    for name in ("frames", "trials"):
        if getattr(args, name) < 2:
            raise InputError(f"--{name}: expected a whole number >= 2, got {getattr(args, name)}")
    res = run(args.seed, args.frames, args.trials)
    out = Path(args.out)
    write_result(out, "validation.json", json.dumps(res, indent=1))
    text = report(res)
    write_result(out, "validation.txt", text + "\n")
    print(json.dumps(res, indent=1) if args.json else text)
    return 0
