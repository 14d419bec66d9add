"""The twelve golden trials (``tests/golden_trials.py``) against their stored records.

Each case runs to its end and must give the stored status and number of ticks exactly, and every
metric and kept signal value within the tolerances the file states. After an intended change of
the trials' results: ``PYTHONPATH=. python tests/golden_trials.py --update``, then review the diff.
(Two runs of one trial in one process are compared bit for bit in ``tests/test_trial.py``.)
"""

from __future__ import annotations

import pytest
from golden_trials import CASES, GOLDEN, TOLERANCES, compare, load, run_case

STORED = load()


def test_the_file_states_its_tolerances_and_origin_and_holds_every_case():
    assert all(isinstance(STORED[k], float) and STORED[k] >= 0.0 for k in TOLERANCES)
    assert len(STORED["commit"]) == 40 and STORED["how_to_update"]
    assert sorted(STORED["trials"]) == sorted(c.name for c in CASES)


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_golden_trial(case):
    old = STORED["trials"][case.name]
    new = run_case(case)
    for key in ("status", "ticks"):
        if new[key] != old[key]:
            pytest.fail(f"{case.name}: {key} {new[key]!r}, stored {old[key]!r} (tolerance: exact)")
    bad = [d for d in compare(new, old, STORED) if not d.ok]
    if bad:
        pytest.fail(f"{case.name}: {len(bad)} values beyond tolerance ({GOLDEN.name}), first ones:\n" + "\n".join(
            f"  {d.path}: {d.new!r}, stored {d.old!r} (relative {d.rel:.3g}; tolerance {d.tol})" for d in bad[:20]))
