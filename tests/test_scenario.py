"""The scenario schema: shipped files load, defaults resolve, dump and hash, every malformed file is refused.

The corpus of malformed scenarios (tests/data/bad_scenarios/, each file's first line
``# expect: <regex>``) and the operators engineer's malformed profiles (tests/data/bad_operators/)
go through the command line (``shared-control run``): exit code 2, one paragraph naming the file,
no traceback, nothing written.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from shared_control import cli
from shared_control.errors import ScenarioError
from shared_control.scenario import SCENARIOS_DIR, load_scenario, load_teleop_scenario, parse_scenario

DATA = Path(__file__).parent / "data"
BAD = sorted((DATA / "bad_scenarios").glob("*.toml"))
BAD_OPERATORS = sorted((DATA / "bad_operators").glob("*.toml"))
SHIPPED = ("lab_6dof", "interact_joystick", "interact")


def _expect(path: Path) -> str:
    first = path.read_text().splitlines()[0]
    assert first.startswith("# expect: "), path
    return first.split("# expect: ", 1)[1]


def test_shipped_scenarios_load_with_their_figures():
    lab = load_scenario(SCENARIOS_DIR / "lab_6dof.toml")
    assert lab.master.kind == "6dof" and lab.master.preset == "sigma7"
    assert lab.coupling.forward.delay_s == 0.001 and lab.guidance.mode == "precision"
    joy = load_scenario("interact_joystick")  # a bare name is looked up in scenarios/
    assert joy.master.kind == "1dof"
    it = load_scenario(SCENARIOS_DIR / "interact.toml")
    assert it.scene.taskboard.clearance_m == pytest.approx(0.15e-3)
    assert it.insertion_depth_m == pytest.approx(0.04)
    assert it.coupling.forward.delay_s + it.coupling.backward.delay_s == pytest.approx(0.85)
    assert it.coupling.forward.loss_rate() == pytest.approx(0.01) == it.coupling.backward.loss_rate()
    assert it.master.kind == "1dof" and it.coupling.passivity == "tdpa"


def test_analysis_scenarios_still_load_for_analyze():
    for p in sorted(SCENARIOS_DIR.glob("analysis-*.toml")):
        load_teleop_scenario(p)
    with pytest.raises(ScenarioError, match=r"\[hand\] belongs to the linearised loop"):
        load_scenario(SCENARIOS_DIR / "analysis-pp-stiff.toml")


def test_defaults_resolve_and_camera_time_is_trial_time():
    sc = parse_scenario({"camera": {"motion": "approach", "start_s": 1.0}}, "x.toml")
    assert sc.time_limit_s == 30.0 and sc.seed == 0 and sc.insertion_depth_m == 0.03
    # the camera's path runs in world time: the pre-positioning move comes first
    assert sc.scene.camera_path.start_s == pytest.approx(1.0 + sc.preposition_s)
    assert sc.scene.camera_path.kind == "approach"
    assert sc.n_ticks == 30000


def test_dump_is_json_and_the_hash_follows_the_values():
    a = load_scenario(SCENARIOS_DIR / "lab_6dof.toml")
    d = a.to_dict()
    text = json.dumps(d)
    assert json.loads(text)["world" if "world" in d else "scene"]
    assert d["master"]["kind"] == "6dof"
    assert a.digest() == load_scenario(SCENARIOS_DIR / "lab_6dof.toml").digest()
    assert a.with_gains("fixed").digest() != a.digest()
    assert a.with_seed(2).digest() != a.digest()
    assert len(a.digest()) == 64
    assert len(d["operator_profile_sha256"]) == 64


def test_the_hash_does_not_depend_on_where_the_profile_lives(tmp_path):
    a = load_scenario(SCENARIOS_DIR / "lab_6dof.toml")
    copy = tmp_path / "careful_expert.toml"
    copy.write_bytes(Path(a.operator_profile).read_bytes())
    assert a.with_operator(copy).digest() == a.digest()
    copy.write_text(copy.read_text() + "\n# edited\n")
    assert a.with_operator(copy).digest() != a.digest()


def test_overrides_are_checked():
    a = load_scenario(SCENARIOS_DIR / "lab_6dof.toml")
    with pytest.raises(ScenarioError, match=r"--gains 'strong': unknown; allowed: none, fixed, precision, thesis"):
        a.with_gains("strong")
    with pytest.raises(ScenarioError, match=r"--seed -1: expected a whole number >= 0"):
        a.with_seed(-1)
    with pytest.raises(ScenarioError, match=r"--operator 'nope.toml': no such file"):
        a.with_operator("nope.toml")


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_bad_scenario_is_refused_by_the_loader(path):
    with pytest.raises(ScenarioError, match=_expect(path)) as err:
        load_scenario(path)
    assert str(path) in str(err.value)


def _run_cli(argv, capsys, tmp_path):
    out = tmp_path / "runs"
    code = cli.main(["run", *argv, "--out", str(out), "--quiet"])
    cap = capsys.readouterr()
    return code, cap.err, out


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_bad_scenario_through_the_cli(path, capsys, tmp_path):
    code, err, out = _run_cli([str(path)], capsys, tmp_path)
    assert code == 2
    assert err.startswith("shared-control: error: ") and err.count("\n") == 1, err  # one paragraph
    assert "Traceback" not in err
    assert re.search(_expect(path), err), err
    assert path.name in err
    assert not out.exists()


@pytest.mark.parametrize("path", BAD_OPERATORS, ids=[p.stem for p in BAD_OPERATORS])
def test_bad_operator_through_the_cli(path, capsys, tmp_path):
    code, err, out = _run_cli([str(SCENARIOS_DIR / "lab_6dof.toml"), "--operator", str(path)], capsys, tmp_path)
    assert code == 2
    assert err.startswith("shared-control: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    assert re.search(_expect(path), err), err
    assert not out.exists()


def test_missing_files_through_the_cli(capsys, tmp_path):
    code, err, out = _run_cli([str(tmp_path / "nothing.toml")], capsys, tmp_path)
    assert code == 2 and "nothing.toml: cannot read the scenario file (No such file or directory)" in err
    assert not out.exists()
    code, err, out = _run_cli([str(SCENARIOS_DIR / "lab_6dof.toml"), "--operator", str(tmp_path / "op.toml")],
                              capsys, tmp_path)
    assert code == 2 and "op.toml: operator file not found" in err
    assert not out.exists()
    code, err, out = _run_cli([str(SCENARIOS_DIR / "lab_6dof.toml"), "--seed", "-4"], capsys, tmp_path)
    assert code == 2 and "--seed -4: expected a whole number >= 0" in err
