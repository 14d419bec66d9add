"""The arbitration confidence measurement and the mismatch sweep's summary (no trials run)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import erf

from shared_control.errors import InputError
from shared_control.reproduce import arbitration, mismatch

TOL = np.array([2.5e-4, 2.5e-4, 1e-3, 0.01, 0.01, 0.02])
GUIDED = np.array([True, True, False, True, True, True])


def _signals(sigmas_in_tol, n=30, valid_from=10):
    """n ticks: a diagonal hole covariance with the given sigma per direction (in tolerances), the
    estimated hole at the origin with its axis along z, the peg on the axis at the entry (depth 0)."""
    C = np.diag((np.asarray(sigmas_in_tol) * TOL) ** 2)
    return {"cov": np.repeat(C[None], n, 0), "T_world_hole_est": np.repeat(np.eye(4)[None], n, 0),
            "p_peg": np.zeros((n, 3)), "est_valid": (np.arange(n) >= valid_from).astype(float)}


def test_confidence_is_the_product_of_the_guided_directions_probabilities():
    sig = _signals([1.0, 2.0, 5.0, 0.5, 0.5, 1.0])  # the axial direction (5) is not guided
    c = arbitration.confidences(sig, TOL, GUIDED, every=10)
    want = erf(1 / math.sqrt(2)) * erf(1 / (2 * math.sqrt(2))) * erf(2 / math.sqrt(2)) ** 2 * erf(1 / math.sqrt(2))
    assert c.shape == (2,)  # ticks 10 and 20: the invalid ones are left out
    np.testing.assert_allclose(c, want, rtol=1e-12)
    # a covariance deflated by F = 0.5 is a covariance of half the sigmas
    half = arbitration.confidences(_signals([0.5, 1.0, 2.5, 0.25, 0.25, 0.5]), TOL, GUIDED, every=10)
    np.testing.assert_allclose(arbitration.confidences(sig, TOL, GUIDED, 0.5, every=10), half, rtol=1e-12)


def test_nan_covariances_before_the_first_estimate_are_skipped():
    sig = _signals([1.0] * 6)
    sig["cov"][10:15] = np.nan
    assert arbitration.confidences(sig, TOL, GUIDED, every=1).shape == (15,)


def _rec(g, seed, ok, hidden, nees=6.0):
    return {"trial_id": f"{g}-{seed}", "gains": g, "operator": "careful", "sweep": {mismatch.KEY: 2.0}, "seed": seed,
            "status": "success" if ok else "gave_up",
            "metrics": {"hidden_mean_N": hidden, "task_time_s": 10.0 if ok else None, "nees_mean": nees,
                        "est_err_translation_mean_m": 1e-3}}


def test_summary_rows_and_table():
    recs = [_rec(g, s, ok, h, 24.0) for s in range(1, 9)
            for g, ok, h in (("none", True, 0.1), ("fixed", s <= 2, 0.5), ("precision~2", True, 0.1 + 0.01 * s))]
    rows = mismatch.summarise(2.0, recs, "precision~2", ("none", "fixed"))
    by = {r["gains"]: r for r in rows}
    assert [r["gains"] for r in rows] == ["none", "fixed", "precision~2"]
    assert (by["fixed"]["successes"], by["fixed"]["n"]) == (2, 8) and by["precision~2"]["tuned"]
    assert by["fixed"]["success_vs_none"]["mean"] == pytest.approx(-0.75)
    assert by["fixed"]["success_vs_none"]["p"] == pytest.approx(2 / 2 ** 6)  # 6 discordant pairs, all one way
    assert by["precision~2"]["hidden_mean_N_vs_none"]["mean"] == pytest.approx(0.045)
    assert by["none"]["spread_measured"] == pytest.approx(2.0) and by["none"]["est_err_mm"] == pytest.approx(1.0)
    t = mismatch.table(rows)
    assert "| 2 | precision~2 (tuned) | 8/8 |" in t and "| 2 | fixed | 2/8 | -0.75 (0.031) |" in t


def test_plot_writes_a_png(tmp_path):
    rows = [dict(ratio=r, gains=g, tuned=t, n=4, successes=k, hidden_mean_N=h)
            for r in (1.0, 2.0) for g, t, k, h in (("none", False, 3, 0.1), ("precision~2", True, 4, None))]
    p = mismatch.plot(rows, tmp_path / "plots" / "mismatch.png")
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("bad", ["", "1,1", "0,2", "a", "1,inf"])
def test_bad_ratios_are_refused(bad):
    with pytest.raises(InputError, match="--ratios"):
        mismatch.parse_ratios(bad)


@pytest.mark.parametrize("argv, match", [
    (["reproduce", "arbitration", "--seeds", "0"], "--seeds 0: expected a whole number >= 1"),
    (["reproduce", "arbitration", "--operators", " , "], "--operators ' , ': expected comma-separated"),
    (["reproduce", "mismatch", "--ratios", "1,-2"], "--ratios '1,-2': expected distinct numbers > 0"),
])
def test_bad_arguments_are_one_paragraph_and_exit_code_2(argv, match, capsys, tmp_path):
    from shared_control.cli import main

    assert main(argv + ["--out", str(tmp_path / "x")]) == 2
    assert match in capsys.readouterr().err
