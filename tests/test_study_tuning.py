"""Tuning a policy's parameter on training seeds, evaluated on held-out seeds (`compare --tune`)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from shared_control.cli import main as cli_main
from shared_control.errors import InputError
from shared_control.study import tuning
from shared_control.study.store import ResultsStore

SHORT = Path(__file__).parent / "data" / "study" / "short.toml"


def test_tune_specs_and_grids():
    t = tuning.parse_tune("fixed", "0.1,0.3,1")
    assert (t.name, t.param, t.specs) == ("fixed", "gain", ("fixed@0.1", "fixed@0.3", "fixed"))
    t = tuning.parse_tune("precision:inflation")
    assert t.specs == ("precision", "precision~1.5", "precision~2", "precision~3.5")
    assert tuning.parse_tune("p_within:gain", "0.5,2").specs == ("p_within@0.5", "p_within@2")


@pytest.mark.parametrize("tune, grid, match", [
    ("none", None, r"--tune 'none': expected NAME\[:PARAM\]"),
    ("fixed:inflation", None, "fixed ignores the covariance"),
    ("precision:stiffness", None, "parameter 'stiffness' unknown; allowed: gain, inflation"),
    ("fixed", "0.1,-1", "--tune-grid '0.1,-1': expected distinct numbers > 0"),
    ("fixed", "0.1,0.1", "expected distinct numbers > 0"),
])
def test_bad_tune_is_refused(tune, grid, match):
    with pytest.raises(InputError, match=match):
        tuning.parse_tune(tune, grid)


def test_train_seeds():
    assert tuning.parse_train_seeds("101-103,110") == (101, 102, 103, 110)
    for bad in ("3-1", "a", "1,1", ""):
        with pytest.raises(InputError, match="--train-seeds"):
            tuning.parse_train_seeds(bad)


def _rec(gains, status, hidden, time=None):
    return {"gains": gains, "status": status, "metrics": {"hidden_smoothed_mean_N": hidden, "task_time_s": time}}


def test_selection_is_success_then_hidden_force_then_time():
    specs = ("fixed@0.1", "fixed@0.3", "fixed")
    recs = [_rec("fixed@0.1", "success", 0.05, 12.0), _rec("fixed@0.1", "timeout", 0.04),
            _rec("fixed@0.3", "success", 0.10, 10.0), _rec("fixed@0.3", "success", 0.12, 11.0),
            _rec("fixed", "success", 0.30, 9.0), _rec("fixed", "success", 0.30, 9.0),
            _rec("fixed", "error", None)]
    c = tuning.candidates_from_records(recs, specs)
    assert [(x.n, x.successes) for x in c] == [(2, 1), (2, 2), (2, 2)]
    assert tuning.select_best(c).spec == "fixed@0.3"  # ties with fixed on success, less hidden force
    c2 = tuning.candidates_from_records([_rec("fixed@0.1", "success", 0.1, 12.0), _rec("fixed", "success", 0.1, 9.0)],
                                        ("fixed@0.1", "fixed"))
    assert tuning.select_best(c2).spec == "fixed"  # then the shorter task time
    with pytest.raises(InputError, match="no training trial finished"):
        tuning.select_best(tuning.candidates_from_records([], specs))


def test_overlapping_seeds_are_refused_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "study"
    assert cli_main(["compare", str(SHORT), "--gains", "none", "--operators", "careful_expert", "--trials", "2",
                     "--seed", "5", "--tune", "fixed", "--train-seeds", "6-7", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--train-seeds '6-7': seeds 6 are also evaluation seeds" in err
    assert not out.exists()
    assert cli_main(["compare", str(SHORT), "--train-seeds", "6", "--out", str(out)]) == 2
    assert "--train-seeds: only with --tune" in capsys.readouterr().err


@pytest.mark.slow
def test_tuned_study_holds_out_its_training_seeds(tmp_path, capsys):
    out = tmp_path / "study"
    assert cli_main(["compare", str(SHORT), "--gains", "none,precision", "--operators", "careful_expert",
                     "--trials", "2", "--seed", "5", "--tune", "fixed", "--tune-grid", "0.3,1",
                     "--train-seeds", "20-21", "--jobs", "1", "--out", str(out), "--quiet", "--no-report"]) == 0
    text = capsys.readouterr().out
    choice = json.loads((out / "tuning" / "tuning.json").read_text())
    assert choice["best"] in ("fixed@0.3", "fixed") and choice["train_seeds"] == [20, 21]
    assert f"best {choice['best']}" in text and "held out" in text
    with ResultsStore.open(out / "tuning" / "results.sqlite") as st:
        train = st.records()
    with ResultsStore.open(out / "results.sqlite") as st:
        evaluation = st.records()
    assert sorted({r["seed"] for r in train}) == [20, 21] and {r["gains"] for r in train} == {"fixed@0.3", "fixed"}
    assert sorted({r["seed"] for r in evaluation}) == [5, 6]
    assert {r["gains"] for r in evaluation} == {"none", "precision", choice["best"]}
    head = (out / "headline.md").read_text()  # the fair comparison's paragraph, from the store
    assert head.startswith("Fair comparison on 2 held-out pairs") and f"{choice['best']} " in head
    assert "Verdict for precision" in head and "Verdict for precision" in " ".join(text.split())
