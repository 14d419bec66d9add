"""The default scenario's trial succeeds for every shipped operator profile with at least one gain mode.

Measured (lab_6dof, seed 1; `shared-control run lab_6dof --gains G --operator operators/P.toml`,
hand-eye and base error scales 0.01): precision succeeds for all five 6-DoF profiles
(careful_expert 12.1 s, fast_novice 17.5 s, relaxed 9.2 s, stiff 9.4 s, replay_sample_6dof 12.1 s);
none for all five too (relaxed 11.0 s); fixed for all but relaxed, who yields to guidance pulled
towards an estimate about 1.5 mm off and gives up. The 1-DoF replay profile (replay_sample.toml)
cannot drive the default 6-DoF master and is not in this list.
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
def test_default_scenario_succeeds_with_precision_guidance(profile):
    sc = load_scenario(SCENARIOS_DIR / "lab_6dof.toml")
    res = run_trial(sc, "precision", OPERATORS_DIR / f"{profile}.toml")
    assert res.status == "success", res.reason
    assert res.metrics["task_time_s"] < sc.time_limit_s
