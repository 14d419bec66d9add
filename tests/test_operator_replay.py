"""The replay operator: the file's trajectory onto the 1 kHz ticks, reproduced through the arm."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shared_control.errors import InputError, ScenarioError
from shared_control.operator import OPERATORS_DIR, OperatorContext, load_operator
from shared_control.operator.harness import run_1dof, run_6dof
from shared_control.operator.replay import read_trajectory, write_trajectory
from shared_control.uncertainty import se3

ARM = """[arm]
mass_kg = 1.0
damping_Ns_per_m = 15.0
stiffness_N_per_m = 600.0
inertia_kgm2 = 8.0e-4
rot_damping_Nms_per_rad = 0.05
rot_stiffness_Nm_per_rad = 3.0
max_force_N = 30.0
"""


SYNTHETIC_6DOF = Path(__file__).parent / "data" / "replay" / "synthetic_6dof.csv"  # 20 mm along -z, 6 deg about z


def _synthetic_profile(tmp_path: Path) -> Path:
    (tmp_path / "p.toml").write_text('[operator]\nstrategy = "replay"\n' + ARM +
                                     f'[replay]\nfile = "{SYNTHETIC_6DOF.as_posix()}"\n')
    return tmp_path / "p.toml"


def test_sample_file_reads_in_si() -> None:
    kind, cols = read_trajectory(SYNTHETIC_6DOF)
    assert kind == "6dof" and sorted(cols) == ["rx", "ry", "rz", "t", "x", "y", "z"]
    assert cols["z"][-1] == pytest.approx(-0.020)  # mm -> m
    assert cols["rz"][-1] == pytest.approx(np.radians(6.0))  # deg -> rad


def test_written_trajectory_reads_back(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    t = np.arange(50) * 0.01
    pose = np.column_stack([rng.uniform(-0.05, 0.05, (50, 3)), rng.uniform(-0.5, 0.5, (50, 3))])
    write_trajectory(tmp_path / "w.csv", t, pose, "a comment\nover two lines")
    kind, cols = read_trajectory(tmp_path / "w.csv")
    assert kind == "6dof"
    got = np.column_stack([cols[k] for k in ("x", "y", "z", "rx", "ry", "rz")])
    np.testing.assert_allclose(got[:, :3], pose[:, :3], atol=0.5e-7)  # 1e-4 mm
    np.testing.assert_allclose(got[:, 3:], pose[:, 3:], atol=np.radians(0.5e-4) + 1e-12)  # 1e-4 deg
    np.testing.assert_allclose(cols["t"], t, atol=0.5e-4)
    assert (tmp_path / "w.csv").read_text().startswith("# a comment\n# over two lines\nt_s,x_mm,")
    with pytest.raises(InputError, match=r"pose: expected shape \(50, 1\) or \(50, 6\), got \(50, 3\)"):
        write_trajectory(tmp_path / "x.csv", t, pose[:, :3])
    with pytest.raises(InputError, match="strictly increase"):
        write_trajectory(tmp_path / "x.csv", t[::-1], pose)


def test_interpolated_onto_ticks() -> None:
    op = load_operator(OPERATORS_DIR / "replay_sample.toml", np.random.default_rng(0))
    op.reset(OperatorContext("1dof", time_limit_s=10.0))
    _, cols = read_trajectory(OPERATORS_DIR / "sample_replay_1dof.csv")
    assert op.n_ticks == 3001
    at_samples = op._pos[::10, 0]  # samples every 10 ms land on ticks
    np.testing.assert_allclose(at_samples, cols["x"], rtol=0, atol=1e-15)
    mid = 0.5 * (cols["x"][:-1] + cols["x"][1:])
    np.testing.assert_allclose(op._pos[5::10, 0], mid, atol=1e-12)  # linear between samples


def test_replay_reproduces_the_1dof_trajectory() -> None:
    """Through a 600 N/m arm the handle follows the file within 0.3 mm, ends within 0.05 mm."""
    op = load_operator(OPERATORS_DIR / "replay_sample.toml", np.random.default_rng(0))
    rec = run_1dof(op, 3.05, start_height_m=0.03, goal_depth_m=1.0)
    _, cols = read_trajectory(OPERATORS_DIR / "sample_replay_1dof.csv")
    t = np.arange(rec.ticks) * 1e-3
    want = np.interp(t, cols["t"], cols["x"])
    err = (rec.x - want)[:2000]  # the motion, before the recorded push
    assert np.abs(err).max() < 3e-4
    assert abs(rec.x[2000] - 0.025) < 0.05 / 600.0 + 1e-5  # the joystick's 0.05 N Coulomb friction over k
    # the recorded 1 N push from t = 2 s moves the held handle by 1 N / k
    assert rec.x[2999] - 0.025 == pytest.approx(1.0 / 600.0, rel=0.05)
    assert op.done and op.status == "replay_end"


def test_replay_reproduces_the_6dof_trajectory(tmp_path: Path) -> None:
    op = load_operator(_synthetic_profile(tmp_path), np.random.default_rng(0))
    T_wh = np.eye(4)
    rec = run_6dof(op, 2.5, T_wh, se3.transform(p=np.array([0.0, 0.0, -0.05])), goal_depth_m=1.0)
    assert rec.p[-1] == pytest.approx([0.0, 0.0, -0.020], abs=2e-4)
    R_end = rec.T_hole_peg[-1, :3, :3]
    assert np.linalg.norm(se3.so3_log(R_end) - [0.0, 0.0, np.radians(6.0)]) < 0.005
    assert op.status == "replay_end"


def test_kind_mismatch_names_the_file() -> None:
    op = load_operator(OPERATORS_DIR / "replay_sample.toml", np.random.default_rng(0))
    with pytest.raises(ScenarioError, match=r"sample_replay_1dof\.csv: a 1dof trajectory cannot drive a 6dof master"):
        op.reset(OperatorContext("6dof", workspace_shape="sphere", workspace_m=(0.1,)))


@pytest.mark.parametrize("csv, message", [
    ("", r"no header line"),
    ("t_s,x_m\n0.0,0.0\n", r"1 samples; a trajectory needs at least 2"),
    ("t_s,x_m,y_m\n0,0,0\n1,0,0\n", r"columns t,x,y make no layout"),
    ("t_s,x_m\n0,0\n1,0,3\n", r"line 3: 3 values, expected 2"),
    ("t_s,x_m\n-1,0\n1,0\n", r"line 2, column 't': -1.0 s; times start at >= 0"),
    ("t_s,x_m\n0,0\n1,inf\n", r"line 3, column 'x': 'inf' is not finite"),
    ("t_s,t_ms,x_m\n0,0,0\n1,1,0\n", r"column 't_ms' appears twice"),
])
def test_bad_replay_files(tmp_path: Path, csv: str, message: str) -> None:
    (tmp_path / "r.csv").write_text(csv)
    (tmp_path / "p.toml").write_text('[operator]\nstrategy = "replay"\n' + ARM + '[replay]\nfile = "r.csv"\n')
    with pytest.raises(ScenarioError, match=r"p\.toml: replay\.file = 'r\.csv': .*r\.csv: .*" + message):
        load_operator(tmp_path / "p.toml", np.random.default_rng(0))
