"""The study runner: --jobs 1 and 2 identical, pairing in the results, failures recorded, resume, Dask equal to local.

One short design (tests/data/study/short.toml: 2 s trials, camera held) of 2 gain modes x 1
operator x 3 seeds = 6 trials; the reference is its --jobs 1 run.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest

from shared_control.study import runner
from shared_control.study.design import build_design
from shared_control.study.store import ResultsStore

SHORT = Path(__file__).parent / "data" / "study" / "short.toml"


def _design():
    return build_design(SHORT, gains=("fixed", "precision"), operators=["careful_expert"], trials=3)


def _key(records):
    """What must be equal between two runs: ids, statuses, reasons, metrics (as stored JSON text)."""
    return [(r["trial_id"], r["gains"], r["seed"], r["status"], r["reason"], json.dumps(r["metrics"])) for r in records]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    db = tmp_path_factory.mktemp("ref") / "results.sqlite"
    with ResultsStore(db) as st:
        s = runner.run_local(list(_design().trials), st, jobs=1)
        assert s.ran == 6 and not s.interrupted
        return st.rows()


def test_jobs_1_and_2_identical(reference, tmp_path):
    with ResultsStore(tmp_path / "results.sqlite") as st:
        s = runner.run_local(list(_design().trials), st, jobs=2)
        rows = st.rows()
    assert s.ran == 6 and s.failures == 0
    assert _key(rows) == _key(reference)
    assert all(r["status"] in ("success", "timeout", "gave_up") for r in rows)
    assert {r["study"] for r in rows} == {"study_short"} and all(r["ticks"] > 0 for r in rows)


def test_pairs_share_their_draws(reference):
    """Common random numbers: per seed, both gain modes drew the same calibration errors and operator."""
    by_seed: dict[int, list] = {}
    for r in reference:
        by_seed.setdefault(r["seed"], []).append(r)
    assert sorted(by_seed) == [5, 6, 7]
    cal = []
    for rs in by_seed.values():
        assert sorted(r["gains"] for r in rs) == ["fixed", "precision"]
        assert rs[0]["calibration"] == rs[1]["calibration"] and rs[0]["calibration"]
        assert rs[0]["operator_draw"]["parameters"] == rs[1]["operator_draw"]["parameters"]
        assert rs[0]["metrics"] != rs[1]["metrics"]  # ...and the guidance made a difference
        cal.append(json.dumps(rs[0]["calibration"]))
    assert len(set(cal)) == 3  # another seed, other draws


def test_failures_are_recorded_and_the_study_goes_on(reference, tmp_path, monkeypatch):
    real = runner._run_trial

    def flaky(scenario, recorder=None):
        if scenario.guidance.mode == "fixed":
            if scenario.seed == 5:
                raise RuntimeError("physics exploded on purpose")
            if scenario.seed == 6:
                os._exit(7)      # a crash in native code
            if scenario.seed == 7:
                time.sleep(60)   # hangs
        return real(scenario, recorder)

    monkeypatch.setattr(runner, "_run_trial", flaky)  # the forked workers inherit it
    with ResultsStore(tmp_path / "results.sqlite") as st:
        s = runner.run_local(list(_design().trials), st, jobs=2, timeout_s=4.0)
        rows = {r["trial_id"]: r for r in st.rows()}
    assert s.ran == 6 and s.failures == 3 and len(rows) == 6
    ref = {r["trial_id"]: r for r in reference}
    for tid, r in rows.items():
        if r["gains"] == "precision":
            assert _key([r]) == _key([ref[tid]])
            continue
        assert r["status"] == "error" and r["metrics"] == {}
        reason = {5: r"worker exception: RuntimeError: physics exploded on purpose at test_study_runner.py:\d+",
                  6: r"worker died \(exit code 7\) during the trial",
                  7: r"wall timeout: the trial ran longer than 4 s \(--timeout\); worker killed"}[r["seed"]]
        assert __import__("re").fullmatch(reason, r["reason"]), r["reason"]
        assert r["scenario_digest"] == ref[tid]["scenario_digest"]  # the trial is identified all the same
    # a rerun skips them; --retry-errors reruns them
    monkeypatch.setattr(runner, "_run_trial", real)
    with ResultsStore(tmp_path / "results.sqlite") as st:
        assert runner.run_local(list(_design().trials), st, jobs=2).ran == 0
        again = runner.run_local(list(_design().trials), st, jobs=2, retry_errors=True)
        assert again.ran == 3 and again.stored_before == 3
        assert _key(st.rows()) == _key(reference)


def test_resume_runs_only_missing_trials(reference, tmp_path):
    specs = list(_design().trials)
    seen = []
    with ResultsStore(tmp_path / "results.sqlite") as st:
        for r in reference[:4:2]:  # two trials stored by an earlier, interrupted run
            st.add(r)
        s = runner.run_local(specs, st, jobs=2, on_result=lambda spec, res: seen.append(spec.trial_id))
        assert s.stored_before == 2 and s.ran == 4
        assert sorted(seen) == sorted(r["trial_id"] for i, r in enumerate(reference) if i not in (0, 2))
        assert _key(st.rows()) == _key(reference)


def test_dask_local_cluster_equals_local(reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    with (distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                   dashboard_address=None) as cluster,
          ResultsStore(tmp_path / "results.sqlite") as st):
        s = runner.run_dask(list(_design().trials), st, address=cluster.scheduler_address)
        rows = st.rows()
    assert s.ran == 6 and not s.interrupted
    assert _key(rows) == _key(reference)


def test_progress_line(capsys):
    import io

    buf = io.StringIO()
    p = runner.Progress(10, 4, "compare x", stream=buf)
    p.update("success", force=True)
    p.update("error", force=True)
    lines = buf.getvalue().splitlines()
    assert lines[0].startswith("compare x: 5/10 trials (4 stored before), 0 failed, 0:00 elapsed, ~")
    assert lines[1].startswith("compare x: 6/10 trials (4 stored before), 1 failed,") and lines[1].endswith(" left")
