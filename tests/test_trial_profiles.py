"""The default scenario's trial ends for every shipped operator profile: inserted, or given up for a
stated reason, never stuck until the time limit.

With precision guidance at lab_6dof's seed (`shared-control run lab_6dof --operator P`): the
scripted profiles insert; fast_novice, which complies with a guidance pulled towards an estimate
about 1.5 mm off and has the coarsest view of its own, may instead give up after its failed
attempts (it inserts at this seed with the Weber-law perception). The replay of a successful trial
inserts. The 1-DoF replay profile (replay_sample.toml) cannot
drive the default 6-DoF master and is not in this list.
"""

from __future__ import annotations

import pytest

from shared_control.scenario import OPERATORS_DIR, SCENARIOS_DIR, load_scenario
from shared_control.trial import run_trial

PROFILES = ("careful_expert", "fast_novice", "relaxed", "stiff", "replay_sample_6dof")
ONE_DOF_ONLY = ("replay_sample",)


def test_every_shipped_profile_is_tested():
    shipped = {p.stem for p in OPERATORS_DIR.glob("*.toml")}
    assert shipped == set(PROFILES) | set(ONE_DOF_ONLY)


@pytest.mark.parametrize("profile", PROFILES)
def test_default_scenario_inserts_or_gives_up_for_a_reason(profile):
    sc = load_scenario(SCENARIOS_DIR / "lab_6dof.toml")
    res = run_trial(sc, "precision", OPERATORS_DIR / f"{profile}.toml")
    assert res.status in ("success", "gave_up"), res.reason
    if res.status == "gave_up":
        assert "insertion attempts failed at" in res.reason
    else:
        assert res.metrics["task_time_s"] < sc.time_limit_s
    if profile != "fast_novice":
        assert res.status == "success", res.reason
