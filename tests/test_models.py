"""Component error models: thesis numbers against the digest, Table 2.6 from its runs, the camera."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared_control.errors import DataFileError, InputError
from shared_control.models import datafiles
from shared_control.models.base import ErrorModel
from shared_control.models.base_calibration import BaseCalibrationModel
from shared_control.models.camera import CameraModel, LookUpTable, StereoParameters
from shared_control.models.hand_eye import HandEyeModel
from shared_control.models.matching import InverseScoreGain, MatchingModel
from shared_control.models.object_pose import ObjectPoseModel
from shared_control.models.robot import PoseAccuracyModel, kuka, vicon
from shared_control.models.thesis_setup import LINKS, sensitivity_covariances, sensitivity_transforms
from shared_control.models.tool_calibration import ToolCalibrationModel
from shared_control.uncertainty import se3
from shared_control.uncertainty.pose import UncertainPose

MM, DEG = 1e-3, math.pi / 180.0

# ------------------------------------------------------------- digest values (thesis-digest.md)
DIGEST_T_CAM_TOOL = [[-0.0469, 0.9989, 0, 0.0398], [-0.9989, -0.0469, 0, -0.0135], [0, 0, 1, -0.0647], [0, 0, 0, 1]]
DIGEST_HAND_EYE_COV = [
    [0.1930, -0.0000, 0.0000, 0.0016, -0.0009, -0.0029],
    [-0.0000, 0.3897, -0.0000, 0.0293, -0.0000, 0.0047],
    [0.0000, -0.0000, 0.0139, -0.0024, -0.0005, -0.0003],
    [0.0016, 0.0293, -0.0024, 2.2843, -0.0003, 0.2861],
    [-0.0009, -0.0000, -0.0005, -0.0003, 0.1856, -0.0248],
    [-0.0029, 0.0047, -0.0003, 0.2861, -0.0248, 0.2740],
]
DIGEST_TABLE_2_5 = [
    (1, 0.501, 1.195, 113.018, 1.039), (2, -0.004, 0.920, 112.964, 0.894), (3, 0.135, 1.030, 113.183, 0.314),
    (4, 0.267, 1.004, 113.200, 0.620), (5, -0.002, 0.930, 113.258, 0.9958), (6, 0.116, 0.715, 113.566, 0.356),
    (7, 0.043, 0.202, 113.339, 0.299), (8, 0.488, 0.387, 113.390, 0.692),
]
DIGEST_TABLE_2_6 = [
    (-54.5230, 167.2360, 972.0440, -90.8370, -0.4370, -81.4010),
    (-54.7910, 168.9060, 972.2320, -90.6960, -0.6420, -81.6140),
    (-54.8600, 168.2400, 972.2470, -90.6480, -0.9460, -81.5250),
    (-54.8930, 168.1190, 973.2040, -90.6130, -0.6350, -81.6060),
    (-54.4150, 168.9420, 972.2270, -90.7280, -0.7430, -81.6320),
    (-54.6090, 168.5720, 972.8510, -90.6280, -0.7350, -81.5560),
    (-54.6610, 168.1890, 972.5970, -90.7200, -0.5690, -81.4410),
    (-54.8410, 168.9600, 972.5310, -90.6610, -0.7070, -81.7610),
    (-54.7820, 168.7640, 972.3460, -90.6640, -0.7180, -81.6370),
    (-54.3560, 168.6970, 972.6640, -90.7400, -0.4060, -81.6920),
]
DIGEST_TABLE_2_6_SIGMA = (0.1918, 0.5353, 0.3492, 0.0662, 0.1754, 0.1094)
DIGEST_TABLE_4_1 = [
    (0.620, 0.4214, 0.9864, 0.689, 0.6261, 0.2754, 0.2539),
    (0.790, 0.5135, 0.7837, 0.4164, 1.0019, 0.5546, 0.6585),
    (0.940, 0.4761, 1.2911, 0.4820, 0.7343, 0.6189, 0.5940),
    (1.053, 0.5040, 1.7918, 0.5012, 1.8618, 0.6344, 1.0468),
]


def test_hand_eye_data_is_eq_2_13_and_2_14():
    m = HandEyeModel.from_file()
    np.testing.assert_allclose(m.T_cam_tool[:3, 3], np.array(DIGEST_T_CAM_TOOL)[:3, 3], atol=1e-12)
    np.testing.assert_allclose(m.T_cam_tool[:3, :3], np.array(DIGEST_T_CAM_TOOL)[:3, :3], atol=1e-6)
    D = np.diag([MM] * 3 + [DEG] * 3)
    np.testing.assert_allclose(m.cov_tool, D @ np.array(DIGEST_HAND_EYE_COV) @ D, rtol=0, atol=1e-18)
    inv = m.tool_T_cam()
    np.testing.assert_allclose(inv.T @ m.T_cam_tool, np.eye(4), atol=1e-12)


def test_robot_and_vicon_numbers():
    k, v = kuka(), vicon()
    assert k.sigma_distance == pytest.approx(0.2728 * MM)
    assert k.per_axis_variance == pytest.approx(0.0248 * MM**2, abs=5e-5 * MM**2)
    assert k.mean_distance_error == pytest.approx(0.0179 * MM)
    assert k.drift_final == pytest.approx(0.0045 * MM) and k.drift_rise_time == 1350.0
    assert v.sigma_distance == pytest.approx(0.2323 * MM) and v.mean_distance_error == pytest.approx(0.0863 * MM)
    assert v.drift_rise_time == 3200.0 and v.drift_final is None
    doc = datafiles.read_toml(datafiles.data_path("robot.toml"))
    p = datafiles.data_path("robot.toml")
    assert datafiles.quantity(p, doc, "kuka_lbr4.sigma_distance_alt", "length") == pytest.approx(0.2759 * MM)
    assert datafiles.quantity(p, doc, "vicon.sigma_distance_alt", "length") == pytest.approx(0.2334 * MM)
    assert k.rate == 60.0 and v.rate == 200.0
    # first order: 10 % and 90 % of the final drift are 1350 s apart
    tau = k.drift_time_constant
    t10, t90 = -tau * math.log(0.9), -tau * math.log(0.1)
    assert t90 - t10 == pytest.approx(1350.0)
    assert k.drift(t90) == pytest.approx(0.9 * k.drift_final)
    C = k.covariance(1e9)
    assert C[0, 0] == pytest.approx((0.2728**2 + 0.0045**2) / 3 * MM**2)
    assert np.all(C[3:, 3:] == 0.0)


def test_tool_calibration_is_table_2_5():
    m = ToolCalibrationModel.from_file()
    np.testing.assert_allclose(m.runs / MM, np.array(DIGEST_TABLE_2_5)[:, 1:4], atol=1e-12)
    np.testing.assert_allclose(m.errors / MM, np.array(DIGEST_TABLE_2_5)[:, 4], atol=1e-12)
    assert m.chosen_run == 7
    np.testing.assert_allclose(m.offset / MM, [0.043, 0.202, 113.339])
    np.testing.assert_allclose(m.translation_covariance(), np.cov(np.array(DIGEST_TABLE_2_5)[:, 1:4].T * MM))
    rep = ToolCalibrationModel.from_file(method="reported")
    assert rep.translation_covariance()[0, 0] == pytest.approx((0.299 * MM) ** 2 / 3)


def test_table_2_6_covariance_from_the_runs_and_the_roty_erratum():
    m = BaseCalibrationModel.from_file()
    np.testing.assert_allclose(m.params[:, :3] / MM, np.array(DIGEST_TABLE_2_6)[:, :3], atol=1e-12)
    np.testing.assert_allclose(m.params[:, 3:] / DEG, np.array(DIGEST_TABLE_2_6)[:, 3:], atol=1e-12)
    np.testing.assert_allclose(m.printed_sigma / np.array([MM] * 3 + [DEG] * 3), DIGEST_TABLE_2_6_SIGMA, atol=1e-12)
    s = m.parameter_sigma() / np.array([MM] * 3 + [DEG] * 3)
    ok = [0, 1, 2, 3, 5]
    np.testing.assert_allclose(s[ok], np.array(DIGEST_TABLE_2_6_SIGMA)[ok], atol=6e-5)  # printed to 4 decimals
    assert s[4] == pytest.approx(0.1574, abs=6e-5)  # erratum: printed 0.1754
    assert abs(s[4] - 0.1754) > 0.01
    assert m.distance_sigma() / MM == pytest.approx(0.3652, abs=6e-5)
    # the local covariance is the sample covariance of log(T_mean^-1 T_i), and the mean centres them
    xi = se3.log(se3.inv(m.T_mean)[None] @ m.T_runs)
    np.testing.assert_allclose(xi.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(m.cov_ext, np.cov(xi.T), rtol=1e-12)
    # small spread: the local translational variance equals the rotated parameter covariance (first order)
    R = m.T_mean[:3, :3]
    Cp = np.cov(m.params[:, :3].T)
    np.testing.assert_allclose(m.cov_ext[:3, :3], R.T @ Cp @ R, rtol=0.02, atol=1e-10)
    assert np.linalg.eigvalsh(m.cov_ext)[0] > 0.0


def test_table_4_1_file_matches_the_digest():
    t = datafiles.read_table(datafiles.data_path("validation_table_4_1.csv"))
    np.testing.assert_allclose(t["distance"], np.array(DIGEST_TABLE_4_1)[:, 0])
    cols = ["x_pred", "x_exp", "y_pred", "y_exp", "z_pred", "z_exp"]
    np.testing.assert_allclose(t.matrix(cols) / MM, np.array(DIGEST_TABLE_4_1)[:, 1:], atol=1e-12)


def test_matching_gain_eq_2_12_and_not_found():
    m = MatchingModel.default()
    assert m.mapping.gain(0.0) == pytest.approx(3.0)
    assert m.mapping.gain(0.5) == pytest.approx(1.0632, abs=1e-4)
    assert m.mapping.gain(1.0) == pytest.approx(1.002)
    assert not m.found(0.0) and m.found(0.01)
    p = UncertainPose(np.eye(4), np.eye(6) * 1e-6)
    np.testing.assert_allclose(m.apply(p, 0.5).cov, 1.0632455532 * p.cov)
    with pytest.raises(InputError, match="score: 0.0 means the object was not found"):
        m.apply(p, 0.0)
    with pytest.raises(InputError, match=r"score: expected a number in \[0, 1\], got 1.5"):
        m.found(1.5)
    inv = MatchingModel(InverseScoreGain())
    assert inv.mapping.gain(0.5) == 2.0 and inv.mapping.gain(0.1) == 3.0


def test_camera_stereo_formulas_by_hand():
    p = StereoParameters.from_file()
    f_px = 6e-3 / 5.3e-6
    airy = 2.44 * 0.85e-6 * 4 / 5.3e-6  # 8.30 um = 1.565 px
    # blur: focused at 1 m only diffraction is left
    assert p.blur_px(1.0) == pytest.approx(airy)
    defocus_065 = (6e-3 / 4) * 0.35 / 0.65 * 6e-3 / (1.0 - 6e-3) / 5.3e-6
    B = math.hypot(defocus_065, airy)
    assert p.blur_px(0.65) == pytest.approx(B)
    assert p.sigma_depth(0.65) == pytest.approx(0.65**2 * 0.1 * math.sqrt(1 + (B / 2) ** 2) / (f_px * 0.1))
    assert p.sigma_lateral(0.65) == pytest.approx(0.65 * 5.3e-6 / 6e-3 * math.sqrt(0.1**2 + B**2 / 12))
    # the 58 deg datasheet field of view agrees with the 6 mm lens to 3 %
    fov = 2 * math.degrees(math.atan(p.width * p.pixel_pitch / 2 / p.focal_length))
    assert fov == pytest.approx(58.0, rel=0.03)


def test_camera_against_the_reference_figures():
    """The N35-like camera's reference figures (f = 6 mm, b = 100 mm, 5.3 um, 0.1 px, f/4 focused at 1 m).

    Depth 0.50 / 1.12 / 2.59 mm at 0.65 / 1.0 / 1.5 m: reproduced to 1 % (rounding of the quoted
    figures) with the blur-degraded disparity accuracy; the plain z^2 sigma_d / (f_px b) gives
    0.373 / 0.883 / 1.99 mm. Lateral 0.29 / 0.39 / 0.61 mm: reproduced within 7 % (the model is 4-7 %
    higher).
    """
    p = StereoParameters.from_file()
    z = np.array([0.65, 1.0, 1.5])
    np.testing.assert_allclose(p.sigma_depth(z) / MM, [0.50, 1.12, 2.59], rtol=0.01)
    np.testing.assert_allclose(p.sigma_lateral(z) / MM, [0.29, 0.39, 0.61], rtol=0.07)
    plain = z * z * p.disparity_sigma / (p.f_px * p.baseline)
    np.testing.assert_allclose(plain / MM, [0.3732, 0.8833, 1.9875], rtol=1e-3)
    # "about 0.4 to 0.7 mm lateral and 0.5 to 1.1 mm depth at 0.65 to 1.0 m": depth yes, lateral lower
    assert 0.49e-3 < p.sigma_depth(0.65) < p.sigma_depth(1.0) < 1.13e-3
    assert 0.3e-3 < p.sigma_lateral(0.65) < p.sigma_lateral(1.0) < 0.42e-3
    # the thesis's measured 1.79 mm (Table 4.1, x at 1.053 m) is about 2 pixel footprints
    assert 0.0017918 / p.pixel_footprint(1.053) == pytest.approx(1.93, abs=0.02)
    # the smallest feature (7 px) at the range limit is ~9 mm
    assert 7 * p.pixel_footprint(1.51) / MM == pytest.approx(9.3, abs=0.2)


def test_camera_models_shape_and_range_limit():
    for method in ("stereo", "thesis", "experimental"):
        cam = CameraModel.default(method)
        s = np.array([cam.sigmas(z) for z in (0.65, 0.9, 1.2, 1.5)])
        assert np.all(s > 0)
        assert np.all(np.diff(s[:, 2]) > 0)  # depth error grows with distance
        assert cam.detectable(1.51) and not cam.detectable(1.52)
        with pytest.raises(InputError, match="beyond the camera's range limit 1.51 m"):
            cam.sigmas(1.6)
    # theory: x/y error of eq. 2.6 falls towards the focus distance (1 m) then rises (thesis 2.3.3)
    th = CameraModel.default("thesis")
    assert th.sigmas(0.5)[0] < th.sigmas(1.5)[0]
    stereo = StereoParameters.from_file()
    # depth grows quadratically
    assert stereo.sigma_depth(1.4) / stereo.sigma_depth(0.7) == pytest.approx(4.0, rel=0.1)
    # eq. 2.9: e_z = sqrt(3) sigma_z round-trips through the shipped look-up table
    lut = LookUpTable.from_csv()
    e_z, ob, px = lut.at(1.0)
    assert e_z / math.sqrt(3) == pytest.approx(stereo.sigma_depth(1.0), rel=1e-4)
    assert px == pytest.approx(stereo.pixel_footprint(1.0), rel=1e-4)
    assert th.sigmas(1.0)[0] ** 2 / MM**2 == pytest.approx(ob * px / MM * 0.2, rel=1e-4)  # eq. 2.6
    # experimental: linear fit to Table 4.1's exp columns
    ex = CameraModel.default("experimental")
    d = np.array(DIGEST_TABLE_4_1)[:, 0]
    A = np.stack([np.ones(4), d], 1)
    for k, col in enumerate((2, 4, 6)):
        a, b = np.linalg.lstsq(A, np.array(DIGEST_TABLE_4_1)[:, col] * MM, rcond=None)[0]
        assert ex.sigmas(0.9)[k] == pytest.approx(a + b * 0.9)


def test_shipped_lut_is_the_generated_one():
    p = StereoParameters.from_file()
    lut = LookUpTable.from_csv()
    gen = LookUpTable.from_parameters(p, lut.distance)
    np.testing.assert_allclose(lut.z_accuracy, gen.z_accuracy, rtol=1e-4)
    np.testing.assert_allclose(lut.optics_blur, gen.optics_blur, rtol=1e-4)
    np.testing.assert_allclose(lut.pixel_size, gen.pixel_size, rtol=1e-4)


def test_camera_pose_rotates_the_covariance_into_the_object_frame():
    cam = CameraModel.default()
    R = se3.rot_x(0.7) @ se3.rot_z(0.3)
    P = cam.pose(se3.transform(R, [0.0, 0.0, 1.0]))
    np.testing.assert_allclose(R @ P.cov[:3, :3] @ R.T, cam.covariance_camera(1.0), atol=1e-15)


def test_every_model_meets_the_interface():
    models = [CameraModel.default(), ObjectPoseModel.default(), MatchingModel.default(), HandEyeModel.from_file(),
              kuka(), vicon(), ToolCalibrationModel.from_file(), BaseCalibrationModel.from_file()]
    for m in models:
        assert isinstance(m, ErrorModel), m
        assert m.parameters() and m.source
        # the knob's top and side face the camera (its z axis tilted 135 deg towards it)
        out = m.pose(se3.transform(se3.rot_x(0.75 * math.pi), [0.0, 0.0, 0.9]), score=0.8)
        assert isinstance(out, UncertainPose)


def test_sensitivity_covariances_contract():
    C = sensitivity_covariances()
    assert list(C) == [k for k, _, _ in LINKS]
    for k, v in C.items():
        assert v.shape == (6, 6) and np.allclose(v, v.T)
        assert np.linalg.eigvalsh(v)[0] > -1e-18, k
    np.testing.assert_allclose(np.diag(C["robot1"])[:3], 0.2728**2 / 3 * MM**2)
    assert np.all(np.diag(C["camera"])[3:] == 0.0)
    he = HandEyeModel.from_file()
    A = se3.adjoint(he.T_cam_tool)
    np.testing.assert_allclose(C["hand_eye"], A @ he.cov_tool @ A.T)
    T = sensitivity_transforms()
    Ry = se3.rot_y(math.radians(135.0))
    # digest section 6, as printed (0.7071 = cos 45 deg to 4 digits)
    np.testing.assert_allclose(T["camera"], se3.transform(p=[0, -0.3, 1]), atol=1e-15)
    np.testing.assert_allclose(T["hand_eye"], se3.transform(p=[0, 0, 0.05]), atol=1e-15)
    np.testing.assert_allclose(T["robot1"], se3.transform(Ry, [-0.7, 0.1, 0.6]), atol=1e-12)
    np.testing.assert_allclose(T["base"], se3.transform(p=[0, 0.5, 1]), atol=1e-15)
    np.testing.assert_allclose(T["robot2"], se3.inv(se3.transform(Ry, [-0.7, -0.1, 0.6])), atol=1e-12)
    np.testing.assert_allclose(T["gripper"], se3.transform(p=[0, 0, -0.05]), atol=1e-15)
    # the camera model is evaluated at |(0, -0.3, 1)| = 1.044 m
    cam = CameraModel.default("thesis")
    np.testing.assert_allclose(np.diag(C["camera"])[:3], cam.sigmas(math.hypot(0.3, 1.0)) ** 2)


# ---------------------------------------------------------------- malformed data files
def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_malformed_csv_names_file_row_and_column(tmp_path):
    p = _write(tmp_path, "t.csv", "# source: x\ndistance [mm],z_accuracy [mm],optics_blur [px],pixel_size [mm]\n"
               "500,0.2,2.0,0.44\n600,abc,2.0,0.53\n")
    with pytest.raises(DataFileError, match=r"t\.csv: row 4, column 'z_accuracy': 'abc' is not a number"):
        LookUpTable.from_csv(p)
    p = _write(tmp_path, "u.csv", "distance [furlong],z [mm]\n1,2\n")
    with pytest.raises(DataFileError, match=r"u\.csv: row 1, column 'distance': unknown unit 'furlong'"):
        datafiles.read_table(p)
    p = _write(tmp_path, "v.csv", "a [mm],b [mm]\n1,2\n3\n")
    with pytest.raises(DataFileError, match=r"v\.csv: row 3: expected 2 columns \(a, b\), got 1"):
        datafiles.read_table(p)
    p = _write(tmp_path, "w.csv", "a [mm],b [mm]\n1,nan\n")
    with pytest.raises(DataFileError, match=r"w\.csv: row 2, column 'b': 'nan' is not finite"):
        datafiles.read_table(p)
    p = _write(tmp_path, "x.csv", "distance [mm],z_accuracy [mm],optics_blur [px],pixel_size [deg]\n1,2,3,4\n")
    with pytest.raises(DataFileError, match=r"x\.csv: column 'pixel_size' has unit 'deg'; expected a length unit"):
        LookUpTable.from_csv(p)
    p = _write(tmp_path, "y.csv", "run [-],x [mm],y [mm],z [mm],rot_z [deg],rot_y [deg]\n1,2,3,4,5,6\n")
    with pytest.raises(DataFileError, match=r"y\.csv: missing column 'rot_x'"):
        BaseCalibrationModel.from_file(p)


def test_malformed_toml_names_file_key_row_and_column(tmp_path):
    good = (datafiles.data_path("hand_eye.toml")).read_text()
    p = _write(tmp_path, "he.toml", good.replace("2.2843", '"x"'))
    with pytest.raises(DataFileError, match=r"he\.toml: key 'cov', row 4, column 4: 'x' is not a finite number"):
        HandEyeModel.from_file(p)
    p = _write(tmp_path, "he2.toml", good.replace("0.2740]", "0.2740, 1.0]"))
    with pytest.raises(DataFileError, match=r"he2\.toml: key 'cov', row 6: expected 6 columns"):
        HandEyeModel.from_file(p)
    p = _write(tmp_path, "r.toml", "[kuka_lbr4]\nsigma_distance = { value = 0.27, unit = \"deg\" }\n")
    with pytest.raises(DataFileError, match=r"r\.toml: key 'kuka_lbr4.sigma_distance': unit 'deg' is not a length unit"):
        PoseAccuracyModel.from_file("kuka_lbr4", p)
    p = _write(tmp_path, "bad.toml", "radius = {value = 1\n")
    with pytest.raises(DataFileError, match=r"bad\.toml: not valid TOML"):
        StereoParameters.from_file(p)
    p = _write(tmp_path, "cam.toml", datafiles.data_path("ensenso_n35.toml").read_text().replace(
        'baseline = { value = 100.0, unit = "mm"', 'baseline = { value = -100.0, unit = "mm"'))
    with pytest.raises(DataFileError, match=r"cam\.toml: key 'baseline': expected a value > 0"):
        StereoParameters.from_file(p)


def test_models_command(capsys):
    from shared_control.cli import main

    assert main(["models"]) == 0
    out = capsys.readouterr().out
    for name in ("camera (stereo)", "camera (thesis)", "camera (experimental)", "object_pose", "vision", "matching",
                 "hand_eye", "robot", "vicon", "tool_calibration", "base_calibration"):
        assert f"== {name}" in out, name
    assert "0.1574" in out and "0.3652" in out and "1.0632" in out
    assert main(["models", "--distances", "0"]) == 2
    assert "--distances: expected distances > 0 m, got 0.0" in capsys.readouterr().err
