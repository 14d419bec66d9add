"""The study design: the cross product, pairing by seed, sweeps (good and bad keys), operators, trial ids."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from shared_control.errors import ScenarioError
from shared_control.paths import OPERATORS_DIR
from shared_control.scenario import parse_scenario
from shared_control.study.design import (
    build_design,
    check_key,
    default_operators,
    parse_gains,
    parse_sweep,
    scenario_schema,
)

SHORT = Path(__file__).parent / "data" / "study" / "short.toml"


def test_cross_product_and_order():
    d = build_design(SHORT, gains=("none", "precision"), operators=["careful_expert", "stiff"], trials=3,
                     sweeps=[parse_sweep("world.clearance_m=0.0004,0.0006")])
    assert d.seeds == (5, 6, 7)  # the scenario's seed 5 is the base
    assert d.n_conditions == 2 * 2 * 2 and len(d.trials) == 8 * 3
    combos = {(t.gains, t.operator, t.sweep, t.seed) for t in d.trials}
    assert len(combos) == 24
    assert [t.ordinal for t in d.trials] == list(range(24))
    # seed outermost, then sweep point, operator, gain mode
    first = d.trials[:4]
    assert [(t.seed, t.sweep_dict["world.clearance_m"], t.operator, t.gains) for t in first] == [
        (5, 0.0004, "careful_expert", "none"), (5, 0.0004, "careful_expert", "precision"),
        (5, 0.0004, "stiff", "none"), (5, 0.0004, "stiff", "precision")]
    for t in d.trials:
        assert t.scenario.seed == t.seed and t.scenario.guidance.mode == t.gains
        assert Path(t.scenario.operator_profile).stem == t.operator
        assert t.scenario.scene.taskboard.clearance_m == t.sweep_dict["world.clearance_m"]


def test_pairs_differ_only_in_the_gain_mode():
    d = build_design(SHORT, gains=("none", "fixed", "precision"), operators=["relaxed"], trials=2, seed=11)
    assert d.seeds == (11, 12)
    by_seed: dict[int, list] = {}
    for t in d.trials:
        by_seed.setdefault(t.seed, []).append(t)
    for ts in by_seed.values():
        assert sorted(t.gains for t in ts) == ["fixed", "none", "precision"]
        dicts = [t.scenario.to_dict() for t in ts]
        for x in dicts:
            x["guidance"].pop("mode")
        assert dicts[0] == dicts[1] == dicts[2]


def test_trial_ids_stable_and_distinct():
    a = build_design(SHORT, gains=("fixed", "precision"), operators=["careful_expert"], trials=2)
    b = build_design(SHORT, gains=("fixed", "precision"), operators=["careful_expert"], trials=2, study="other")
    assert [t.trial_id for t in a.trials] == [t.trial_id for t in b.trials]
    assert len({t.trial_id for t in a.trials}) == 4
    c = build_design(SHORT, gains=("fixed", "precision"), operators=["careful_expert"], trials=2,
                     sweeps=[parse_sweep("channel.delay_s=0.001")])
    assert not {t.trial_id for t in a.trials} & {t.trial_id for t in c.trials}  # a sweep value is part of the id


def test_schema_matches_the_parser():
    """Every table's keys as the parser itself lists them when it refuses an unknown key."""
    schema = scenario_schema()
    for table, keys in schema.items():
        for path, sub in [((table,), keys)] + [((table, k), v) for k, v in keys.items() if isinstance(v, dict)]:
            data: dict = {}
            node = data
            for p in path:
                node = node.setdefault(p, {})
            node["zz_not_a_key"] = 0
            with pytest.raises(ScenarioError, match="unknown key") as exc:
                parse_scenario(data, "probe.toml")
            allowed = set(str(exc.value).rsplit("allowed: ", 1)[1].split(", "))
            assert allowed <= set(sub) and set(sub) - allowed <= {"forward", "backward"}, path


def test_sweep_of_keys_absent_from_the_file():
    # short.toml has no [perception.scales] table and no channel.jitter_s: valid keys all the same
    d = build_design(SHORT, gains=("fixed",), operators=["careful_expert"], trials=1,
                     sweeps=[parse_sweep("perception.scales.hand_eye=0.001,0.01"),
                             parse_sweep("channel.forward.jitter_s=0,0.001")])
    assert len(d.trials) == 4
    got = {(t.scenario.perception.scales.hand_eye, t.scenario.coupling.forward.jitter_s) for t in d.trials}
    assert got == {(0.001, 0.0), (0.001, 0.001), (0.01, 0.0), (0.01, 0.001)}


def test_sweep_vector_and_string_values():
    s = parse_sweep("guidance.stiffness=[500, 500, 0, 2, 2, 2],[1000,1000,0,2,2,2]")
    assert s.values == ((500, 500, 0, 2, 2, 2), (1000, 1000, 0, 2, 2, 2))
    d = build_design(SHORT, gains=("fixed",), operators=["careful_expert"], trials=1, sweeps=[s])
    assert [list(t.scenario.guidance.stiffness) for t in d.trials] == [[500, 500, 0, 2, 2, 2], [1000, 1000, 0, 2, 2, 2]]
    assert d.trials[0].sweep_dict == {"guidance.stiffness": [500, 500, 0, 2, 2, 2]}
    m = parse_sweep("camera.motion=hold,approach")
    assert m.values == ("hold", "approach")


@pytest.mark.parametrize("text, message", [
    ("perception.scales.hand_eyes=1", r"--sweep perception.scales.hand_eyes: no key 'hand_eyes' in \[perception.scales\]; "
                                      r"allowed in \[perception.scales\]: camera, matching, hand_eye, robot, base, tool"),
    ("world.clearance=0.001", r"no key 'clearance' in \[world\]; allowed in \[world\]: peg_side_m, clearance_m"),
    ("wrld.clearance_m=0.001", r"no table \[wrld\] in a scenario; allowed tables: scenario, world"),
    ("perception.scales=1", r"\[perception.scales\] is a table; sweep one of its keys: perception.scales.camera"),
    ("world.clearance_m.x=1", r"world.clearance_m is a value, not a table"),
    ("clearance_m=1", r"expected a dotted scenario key"),
    ("guidance.mode=fixed", r"not sweepable \(the gain modes come from --gains\)"),
    ("scenario.seed=1,2", r"not sweepable \(the seeds come from --trials and --seed\)"),
    ("operator.profile=stiff", r"not sweepable \(the operators come from --operators\)"),
    ("world.clearance_m", r"expected KEY=V1,V2,..."),
    ("world.clearance_m=", r"expected one or more comma-separated values"),
    ("world.clearance_m=0.001,,0.002", r"expected one or more comma-separated values"),
    ("world.clearance_m=0.001,0.001", r"value 0.001 appears twice"),
    ("world.clearance_m=1mm", r"value '1mm' is not a TOML value"),
])
def test_bad_sweeps(text, message):
    with pytest.raises(ScenarioError, match=message):
        parse_sweep(text)


@pytest.mark.parametrize("text, message", [
    ("world.clearance_m=0.0005,-0.001", r"--sweep world.clearance_m = -0.001: .*short.toml: world.clearance_m = -0.001: "
                                        r"expected a number > 0"),
    ("camera.motion=hold,orbit", r"camera.motion = 'orbit': unknown; allowed: hold, approach"),
    ("channel.delay_s=0.0005", r"channel.forward.delay_s: 0.0005 s is not a whole number of ticks"),
    ("guidance.stiffness=[1,2,3]", r"guidance.stiffness = \[1, 2, 3\]: expected a list of 6 numbers"),
])
def test_sweep_values_get_every_scenario_check(text, message):
    with pytest.raises(ScenarioError, match=message):
        build_design(SHORT, operators=["careful_expert"], trials=1, sweeps=[parse_sweep(text)])


def test_a_key_swept_twice():
    with pytest.raises(ScenarioError, match="key world.clearance_m is swept twice"):
        build_design(SHORT, operators=["careful_expert"], trials=1,
                     sweeps=[parse_sweep("world.clearance_m=0.001"), parse_sweep("world.clearance_m=0.002")])


def test_check_key_returns_the_path():
    assert check_key("perception.scales.hand_eye") == ("perception", "scales", "hand_eye")


def test_operators_default_and_empty():
    six = [p.stem for p in default_operators("6dof")]
    one = [p.stem for p in default_operators("1dof")]
    strategies = {"careful_expert", "fast_novice", "relaxed", "stiff"}
    assert strategies <= set(six) and strategies <= set(one)
    # a replay profile fits only the master its CSV's columns describe
    kinds = {p.stem: (p.stem in six, p.stem in one) for p in OPERATORS_DIR.glob("replay*.toml")}
    assert all(a != b for a, b in kinds.values()) and kinds
    d = build_design(SHORT, gains=("fixed",), trials=1)
    assert [Path(o).stem for o in d.operators] == six
    with pytest.raises(ScenarioError, match=r"--operators: an empty list; give one or more operator profile files "
                                            r"\(or leave --operators out for the shipped profiles that fit the 6dof master: "
                                            r"careful_expert, "):
        build_design(SHORT, operators=[], trials=1)


def test_bad_operators(tmp_path):
    with pytest.raises(ScenarioError, match=r"--operators 'nobody': no nobody.toml in .*operators .*names there: careful_expert, "):
        build_design(SHORT, operators=["nobody"], trials=1)
    one = next(p for p in default_operators("1dof") if p not in default_operators("6dof"))
    with pytest.raises(ScenarioError, match=re.escape(f"--operators {one}: a 1dof replay trajectory cannot drive the "
                                                      "6dof master of")):
        build_design(SHORT, operators=[one], trials=1)
    with pytest.raises(ScenarioError, match="is given twice"):
        build_design(SHORT, operators=["stiff", "stiff"], trials=1)
    bad = tmp_path / "bad.toml"
    bad.write_text("[operator]\nstrategy = 'peg_in_hole'\n")
    with pytest.raises(ScenarioError, match=r"bad.toml: missing section \[arm\]"):
        build_design(SHORT, operators=[bad], trials=1)


@pytest.mark.parametrize("kw, message", [
    ({"trials": 0}, r"--trials 0: expected a whole number >= 1"),
    ({"seed": -1}, r"--seed -1: expected a whole number >= 0"),
])
def test_bad_counts(kw, message):
    with pytest.raises(ScenarioError, match=message):
        build_design(SHORT, operators=["stiff"], **{"trials": 1, **kw})


def test_gains():
    assert parse_gains("none,fixed,precision") == ("none", "fixed", "precision")
    with pytest.raises(ScenarioError, match=r"--gains 'best': unknown; allowed: none, fixed, precision, thesis"):
        parse_gains("fixed,best")
    with pytest.raises(ScenarioError, match="a mode appears twice"):
        parse_gains("fixed,fixed")
    with pytest.raises(ScenarioError, match="expected a comma-separated list"):
        parse_gains("")
    # every policy of the literature, by its canonical spec (fixed@1 is the nominal fixed gain)
    assert parse_gains("none,fixed@0.1,fixed@0.3,fixed@1,precision,thesis,p_within,arbitration,poe~1,precision~2.0") \
        == ("none", "fixed@0.1", "fixed@0.3", "fixed", "precision", "thesis", "p_within", "arbitration", "poe",
            "precision~2")
    with pytest.raises(ScenarioError, match=r"a mode appears twice \('fixed' and 'fixed@1' are both 'fixed'\)"):
        parse_gains("fixed,fixed@1")


def test_compare_help_lists_every_policy(capsys):
    from shared_control.cli import main
    from shared_control.guidance.policies import POLICIES

    with pytest.raises(SystemExit):
        main(["compare", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    start = text.index("--gains GAINS comma")
    gains = text[start:text.index("--operators NAMES", start)]
    assert all(name in gains for name in POLICIES) and "NAME[@G][~F]" in gains


def test_a_sweep_that_changes_the_master_is_checked_against_the_operators():
    with pytest.raises(ScenarioError, match=r"replay_sample_6dof.toml: a 6dof replay trajectory cannot drive the 1dof master "
                                            r"of .*short.toml with master.preset = 'interact'"):
        build_design(SHORT, operators=["careful_expert", "replay_sample_6dof"], trials=1,
                     sweeps=[parse_sweep("master.preset=sigma7,interact")])
    d = build_design(SHORT, operators=["careful_expert"], trials=1, sweeps=[parse_sweep("master.preset=sigma7,interact")])
    assert [t.scenario.master.kind for t in d.trials] == ["6dof"] * 3 + ["1dof"] * 3
