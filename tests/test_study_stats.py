"""study.stats and study.inference: summaries and tests against scipy, Holm by hand, bootstrap coverage,
pairing, undefined values, bad input."""

from __future__ import annotations

import json
import random

import numpy as np
import pytest
import scipy.stats as ss
from hypothesis import given, settings
from hypothesis import strategies as st

from shared_control.errors import InputError
from shared_control.study.inference import holm, mcnemar_exact, signed_rank, signed_rank_exact_p, wilson_interval
from shared_control.study.stats import analyze


def rec(gains, seed, metrics, *, operator="op", sweep=None, status=None):
    status = status or ("success" if metrics.get("task_time_s") is not None else "timeout")
    return {"trial_id": f"{gains}-{operator}-{sweep}-{seed}", "study": "s", "scenario": "lab", "scenario_digest": "x",
            "gains": gains, "operator": operator, "sweep": dict(sweep or {}), "seed": seed, "status": status,
            "reason": "", "metrics": {"status": status, "success": status == "success", **metrics}, "wall_time_s": 1.0}


def paired_records(base, other, metric="hand_rms_N", **kw):
    return [rec("fixed", i, {metric: b}, **kw) for i, b in enumerate(base)] + \
        [rec("precision", i, {metric: o}, **kw) for i, o in enumerate(other)]


# ------------------------------------------------------------------------------------------ summaries
def test_summary_equals_numpy_and_scipy_and_skips_undefined_values():
    x = [3.1, 0.4, None, 2.2, 9.7, 5.0, float("nan"), 1.3, 4.4]
    recs = [rec("fixed", i, {"hand_rms_N": v, "task_time_s": 1.0}) for i, v in enumerate(x)]
    s = analyze(recs, n_boot=500).condition("fixed", "op").summary("hand_rms_N")
    ok = np.array([v for v in x if v is not None and v == v])
    assert (s.n, s.n_missing) == (7, 2)
    assert s.mean == pytest.approx(ss.tmean(ok), rel=1e-12)
    assert s.sd == pytest.approx(ss.tstd(ok), rel=1e-12)
    assert s.median == pytest.approx(np.median(ok), rel=1e-12)
    assert s.q25 == pytest.approx(ss.scoreatpercentile(ok, 25), rel=1e-12)
    assert s.q75 - s.q25 == pytest.approx(ss.iqr(ok), rel=1e-12)
    assert s.mean_lo < s.mean < s.mean_hi


@pytest.mark.parametrize("k,n", [(0, 10), (3, 10), (10, 10), (1, 1), (17, 40)])
def test_wilson_interval_equals_scipy(k, n):
    ci = ss.binomtest(k, n).proportion_ci(confidence_level=0.9, method="wilson")
    assert wilson_interval(k, n, 0.9) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_success_rate_and_task_time_over_successful_trials_only():
    recs = [rec("fixed", i, {"task_time_s": t}) for i, t in enumerate([10.0, None, 12.0, None, 14.0])]
    st_ = analyze(recs, n_boot=500)
    c = st_.condition("fixed", "op")
    assert (c.success.k, c.success.n, c.success.rate) == (3, 5, 0.6)
    t = c.summary("task_time_s")
    assert (t.n, t.n_missing, t.mean) == (3, 2, 12.0)
    assert any("successful trials" in n for n in st_.notes)


# ------------------------------------------------------------------------------------------ tests
def test_signed_rank_hand_example():
    # five positive differences: W- = 0, exact two-sided p = 2 / 2^5; every pair up: r_rb = +1
    assert signed_rank(np.array([0.5, 1.0, 2.0, 3.0, 4.0])) == (0.0, 0.0625, 1.0)
    # ranks 1, 2, 3, 4 with the 3 negative: W+ = 7, W- = 3, r_rb = 4/10
    w, p, r = signed_rank(np.array([1.0, 2.0, -3.0, 4.0]))
    assert (w, r) == (3.0, 0.4)
    assert p == pytest.approx(ss.wilcoxon([1.0, 2.0, -3.0, 4.0]).pvalue, abs=1e-15)


def test_signed_rank_p_equals_scipy_without_and_with_ties():
    rng = np.random.default_rng(3)
    for n in (6, 11, 19):
        d = rng.normal(0.4, 1.0, n)
        assert signed_rank_exact_p(d) == pytest.approx(ss.wilcoxon(d, method="exact").pvalue, rel=1e-12)
    for n in (7, 12):  # integer differences: tied ranks; scipy falls back to its exact permutation test
        d = rng.integers(-2, 4, n).astype(float)
        d = d[d != 0]
        assert len(np.unique(np.abs(d))) < len(d)
        assert signed_rank_exact_p(d) == pytest.approx(ss.wilcoxon(d).pvalue, rel=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.integers(-4, 4).filter(lambda v: v != 0), min_size=1, max_size=9))
def test_signed_rank_with_ties_equals_scipy_property(d):
    d = np.array(d, dtype=float) / 2
    w, p, r = signed_rank(np.concatenate([d, [0.0]]))  # a zero is dropped first
    ref = ss.wilcoxon(d)
    assert p == pytest.approx(ref.pvalue, rel=1e-9, abs=1e-12)
    assert w == pytest.approx(ref.statistic)
    assert -1.0 <= r <= 1.0


def test_paired_comparison_through_analyze_equals_scipy():
    rng = np.random.default_rng(7)
    base = rng.normal(5.0, 1.0, 14)
    other = base + rng.normal(0.6, 0.8, 14)
    other[3] = base[3]  # one zero difference: dropped before the test
    d_all = other - base
    d = analyze(paired_records(base, other), n_boot=500).comparison("precision", "op").diff("hand_rms_N")
    nz = d_all[d_all != 0]
    assert (d.n, d.n_zero, d.n_pos + d.n_neg) == (14, 1, 13)
    assert d.p == pytest.approx(ss.wilcoxon(nz).pvalue, rel=1e-12)
    assert d.statistic == pytest.approx(ss.wilcoxon(nz).statistic)
    assert d.mean == pytest.approx(d_all.mean(), rel=1e-12)
    assert d.median == pytest.approx(np.median(d_all), rel=1e-12)
    assert d.cohen_dz == pytest.approx(d_all.mean() / d_all.std(ddof=1), rel=1e-12)
    assert (d.base_mean, d.other_mean) == pytest.approx((base.mean(), other.mean()), rel=1e-12)


def test_all_zero_differences_and_too_few_pairs():
    x = [1.0, 2.0, 3.0, 4.0, 5.0]
    same = analyze(paired_records(x, x), n_boot=500).comparison("precision", "op")
    d = same.diff("hand_rms_N")
    assert (d.p, d.rank_biserial, d.cohen_dz, d.mean, d.mean_lo, d.mean_hi) == (1.0, 0.0, None, 0.0, 0.0, 0.0)
    four = analyze(paired_records(x[:4], [2.0, 2.5, 4.0, 4.5]), n_boot=500).comparison("precision", "op")
    d4 = four.diff("hand_rms_N")  # a test, but no bootstrap CI from 4 pairs
    assert (d4.n, d4.mean, d4.mean_lo, d4.median_hi, d4.p) == (4, 0.75, None, None, 0.125)
    one = analyze(paired_records([1.0], [2.0]), n_boot=500).comparison("precision", "op").diff("hand_rms_N")
    assert (one.n, one.mean, one.p, one.mean_lo, one.p_holm) == (1, 1.0, None, None, None)


def test_mcnemar_exact_on_discordant_pairs():
    # baseline-only successes 1, other-only 6: two-sided binomial p = 2 (C(7,6) + C(7,7)) / 2^7 = 0.125
    assert mcnemar_exact(1, 6) == pytest.approx(0.125, abs=1e-15)
    assert mcnemar_exact(0, 0) == 1.0
    base = [None, None, None, None, None, None, 5.0, 5.0, 5.0, None]   # None = timeout
    other = [5.0, 5.0, 5.0, 5.0, 5.0, 5.0, None, 5.0, 5.0, None]
    recs = [rec("fixed", i, {"task_time_s": b}) for i, b in enumerate(base)] + \
        [rec("precision", i, {"task_time_s": o}) for i, o in enumerate(other)]
    s = analyze(recs, n_boot=500).comparison("precision", "op").diff("success")
    assert (s.test, s.n_pos, s.n_neg, s.n_zero, s.p) == ("mcnemar", 6, 1, 3, pytest.approx(0.125))
    assert s.mean == pytest.approx(0.5)  # success rate 0.8 - 0.3
    t = analyze(recs, n_boot=500).comparison("precision", "op").diff("task_time_s")
    assert (t.n, t.n_missing) == (2, 8)  # pairs where both succeeded


# ------------------------------------------------------------------------------------------ Holm
def test_holm_hand_worked_example():
    # sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1 = 0.02, 0.03, 0.06, 0.04 -> running max 0.02, 0.03, 0.06, 0.06
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02], abs=1e-15)
    assert holm([0.5, None, 0.01]) == [0.5, None, 0.02]
    assert holm([0.4, 0.6]) == [0.8, 0.8]  # 0.4 * 2, then the running maximum
    assert holm([0.9, 0.7, 0.8]) == [1.0, 1.0, 1.0]  # capped at 1
    assert holm([]) == []


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=12), st.sampled_from([0.01, 0.05, 0.1]))
def test_holm_rejects_what_the_step_down_procedure_rejects(p, alpha):
    # Holm 1979: with p sorted, reject H_(1..k) where k is the first i with p_(i) > alpha / (m - i + 1)
    order = np.argsort(p, kind="stable")
    reject = np.zeros(len(p), bool)
    for i, j in enumerate(order):
        if p[j] > alpha / (len(p) - i):
            break
        reject[j] = True
    adj = holm(p)
    assert [a <= alpha for a in adj] == reject.tolist()
    assert all(a >= q for a, q in zip(adj, p)) and all(a <= 1 for a in adj)


def test_holm_applied_across_the_metrics_of_each_comparison_in_two_families():
    rng = np.random.default_rng(1)
    recs = []
    for i in range(12):
        b = rng.normal(size=4)
        recs += [rec("fixed", i, {"task_time_s": 10 + b[0], "hand_rms_N": 1 + b[1], "f_env_peak_N": 5 + b[2],
                                  "gain_scale_mean": 1.0, "nees_mean": 6 + b[3]}),
                 rec("precision", i, {"task_time_s": 9 + b[0] + 0.3 * rng.normal(), "hand_rms_N": 1 + b[1]
                                      + rng.normal(), "f_env_peak_N": 5 + b[2] + 0.1 * rng.normal(),
                                      "gain_scale_mean": 0.6 + 0.01 * i, "nees_mean": 6 + b[3] + rng.normal()})]
    cmp = analyze(recs, n_boot=500).comparison("precision", "op")
    assert [d.metric for d in cmp.diffs] == ["success", "task_time_s", "f_env_peak_N", "hand_rms_N",
                                             "gain_scale_mean", "nees_mean"]
    assert [d.family for d in cmp.diffs] == ["key"] * 4 + ["other"] * 2
    assert [d.p_holm for d in cmp.diffs[:4]] == pytest.approx(holm([d.p for d in cmp.diffs[:4]]))
    assert [d.p_holm for d in cmp.diffs[4:]] == pytest.approx(holm([d.p for d in cmp.diffs[4:]]))
    assert cmp.diffs[4].p == pytest.approx(2 / 2 ** 12)  # every pair lower: exact p = 2 / 2^12


# ------------------------------------------------------------------------------------------ bootstrap
def _simulated_pairs(rng, n, delta):
    base = rng.normal(5.0, 2.0, n)  # seed-to-seed spread, shared by the pair (common random numbers)
    return paired_records(base, base + delta + rng.normal(0.0, 1.0, n))


@pytest.mark.parametrize("n", [10, 30])
def test_bootstrap_ci_covers_the_true_paired_difference_at_its_nominal_rate(n):
    # 400 data sets with a known mean (and, symmetric noise, median) paired difference 0.7. At a true
    # coverage of 0.95 the hit rate over 400 has sd sqrt(0.95 * 0.05 / 400) = 1.1 %: accept 0.91-0.985
    # (-3.6 sd, +3.2 sd). Measured here: n = 10: mean 0.955, median 0.9725; n = 30: 0.945, 0.95.
    rng = np.random.default_rng(20261213 + n)
    hits_mean = hits_median = 0
    for i in range(400):
        d = analyze(_simulated_pairs(rng, n, 0.7), n_boot=1000, seed=i).comparison("precision", "op").diff("hand_rms_N")
        hits_mean += d.mean_lo <= 0.7 <= d.mean_hi
        hits_median += d.median_lo <= 0.7 <= d.median_hi
    assert 0.91 <= hits_mean / 400 <= 0.985
    assert 0.91 <= hits_median / 400 <= 0.985


def test_bootstrap_is_seeded_and_independent_of_the_other_metrics():
    rng = np.random.default_rng(0)
    recs = _simulated_pairs(rng, 12, 0.5)
    for r in recs:
        r["metrics"]["f_env_peak_N"] = float(rng.normal())
    a = analyze(recs, seed=4, n_boot=500).comparison("precision", "op").diff("hand_rms_N")
    b = analyze(recs, seed=4, n_boot=500, metrics=["hand_rms_N"]).comparison("precision", "op").diff("hand_rms_N")
    c = analyze(recs, seed=5, n_boot=500).comparison("precision", "op").diff("hand_rms_N")
    assert a == b
    assert (a.mean_lo, a.mean_hi) != (c.mean_lo, c.mean_hi) and a.mean == c.mean


# ------------------------------------------------------------------------------------------ pairing
def _study(rng):
    recs = []
    for op in ("careful", "novice"):
        for sw in (0.5, 2.0):
            for seed in range(6):
                v = rng.normal(10, 3)  # a per-(operator, sweep, seed) value; precision is exactly 1 higher
                for g, dv in (("none", 2.0), ("fixed", 0.0), ("precision", 1.0)):
                    recs.append(rec(g, seed, {"task_time_s": v + dv, "hand_rms_N": float(rng.normal())},
                                    operator=op, sweep={"perception.scales.hand_eye": sw}))
    return recs


def test_pairs_match_operator_sweep_and_seed_in_any_record_order():
    recs = _study(np.random.default_rng(2))
    st_ = analyze(recs, n_boot=500)
    shuffled = list(recs)
    random.Random(5).shuffle(shuffled)
    assert analyze(shuffled, n_boot=500).to_dict() == st_.to_dict()
    for op in ("careful", "novice", "all"):
        d = st_.comparison("precision", op, (("perception.scales.hand_eye", 2.0),)).diff("task_time_s")
        assert (d.mean, d.median, d.mean_lo, d.mean_hi, d.n_pos) == pytest.approx((1, 1, 1, 1, d.n))
    assert st_.comparison("precision", "all", (("perception.scales.hand_eye", 0.5),)).n_pairs == 12
    assert [c.sweep[0][1] for c in st_.conditions[::9]] == [0.5, 2.0]
    assert st_.gains == ("none", "fixed", "precision") and st_.operators == ("careful", "novice")


def test_sweep_values_of_any_toml_type():
    recs = []
    for sw in ([1.0, 2.0], [0.5, 3.0], True, "hold", 2, 0.5):
        recs += [rec(g, s, {"hand_rms_N": float(s) + (g == "precision")}, sweep={"camera.x": sw})
                 for g in ("fixed", "precision") for s in range(3)]
    st_ = analyze(recs, n_boot=500)
    assert [c.sweep[0][1] for c in st_.comparisons] == [0.5, 2, (0.5, 3.0), (1.0, 2.0), True, "hold"]  # numbers first
    assert [c.n_pairs for c in st_.comparisons] == [3] * 6
    assert st_.to_dict()["comparisons"][2]["sweep"] == {"camera.x": [0.5, 3.0]}


def test_pooled_bootstrap_resamples_within_each_operator():
    # operator a: every d = 1, operator b: every d = 3. Drawn within each operator, every resample's mean
    # is 2; drawn from the pooled pairs it would spread between 1 and 3.
    recs = []
    for op, dv in (("a", 1.0), ("b", 3.0)):
        for i in range(6):
            recs += [rec("fixed", i, {"hand_rms_N": float(i)}, operator=op),
                     rec("precision", i, {"hand_rms_N": float(i) + dv}, operator=op)]
    d = analyze(recs, n_boot=500).comparison("precision", "all").diff("hand_rms_N")
    assert (d.n, d.mean, d.mean_lo, d.mean_hi) == (12, 2.0, 2.0, 2.0)
    c = analyze(recs, n_boot=500).condition("precision", "all").summary("hand_rms_N")
    assert c.mean_lo < c.mean < c.mean_hi


def test_an_unpaired_record_is_reported_not_paired():
    recs = [r for r in _study(np.random.default_rng(2))
            if not (r["gains"] == "fixed" and r["operator"] == "novice" and r["seed"] == 3 and r["sweep"]
                    ["perception.scales.hand_eye"] == 0.5)]
    st_ = analyze(recs, n_boot=500)
    key = (("perception.scales.hand_eye", 0.5),)
    cmp = st_.comparison("precision", "novice", key)
    assert cmp.n_pairs == 5 and cmp.unpaired == ("precision-novice-{'perception.scales.hand_eye': 0.5}-3",)
    assert st_.comparison("precision", "all", key).unpaired == cmp.unpaired
    assert st_.comparison("precision", "careful", key).unpaired == ()
    assert "unpaired (precision vs fixed): 1 trial(s) precision-novice-" in st_.to_text()


def test_error_records_are_left_out_and_listed():
    recs = paired_records([1.0, 2.0, 3.0], [1.5, 2.5, 3.5])
    recs.append(rec("precision", 3, {}, status="error"))
    st_ = analyze(recs, n_boot=500)
    assert st_.excluded == ("precision-op-None-3",) and st_.n_records == 7
    assert st_.condition("precision", "op").n_trials == 3
    assert st_.comparison("precision", "op").unpaired == ()


# ------------------------------------------------------------------------------------------ output
def test_text_markdown_and_json_hold_the_figures():
    st_ = analyze(_study(np.random.default_rng(2)), n_boot=500)
    text, md = st_.to_text(), st_.to_markdown()
    assert "task time [s]" in text and "hand rms [N]" in text
    assert "\n== all operators (pooled), perception.scales.hand_eye = 0.5 ==\nmetric " in text
    assert "\nprecision - fixed (12 pairs)   n   fixed  precision  " in text
    # every pair 1 s slower: exact p = 2 / 2^12, Holm over success, task time, hand rms: 3 x 0.000488
    assert "\n  precision - fixed, hand_eye=0.5 (12 pairs): task time [s] 1 [1, 1] (p Holm 0.0015)\n" in text
    assert "\n- precision - fixed, hand_eye=0.5 (12 pairs): task time [s] 1 [1, 1] (p Holm 0.0015)\n" in md
    assert "### hand_rms_N [N]" in md and "### precision - fixed, operator all, 0.5 (12 pairs)" in md
    d = json.loads(json.dumps(st_.to_dict(), allow_nan=False))
    assert d["comparisons"][0]["sweep"] == {"perception.scales.hand_eye": 0.5}
    assert d["conditions"][0]["summaries"][0]["metric"] == "task_time_s"


# ------------------------------------------------------------------------------------------ bad input
def test_bad_input_messages():
    good = paired_records([1.0, 2.0], [1.0, 3.0])
    with pytest.raises(InputError, match=r"records\[0\] \(trial 'x'\): missing key\(s\) gains, operator"):
        analyze([{"trial_id": "x", "sweep": {}, "seed": 0, "status": "success", "metrics": {}}])
    with pytest.raises(InputError, match="share gains 'fixed', operator 'op', sweep {} and seed 0: pairing is "
                                         "ambiguous"):
        analyze(good + [dict(good[0], trial_id="dup")])
    with pytest.raises(InputError, match="metrics: 'nope' is not a numeric metric of these records; available: "
                                         "hand_rms_N"):
        analyze(good, metrics=["nope"])
    with pytest.raises(InputError, match="baseline: 'thesis' is not a gain mode of these records; choose one of fixed, "
                                         "precision"):
        analyze(good, baseline="thesis")
    with pytest.raises(InputError, match=r"n_boot: expected a whole number >= 100, got 10"):
        analyze(good, n_boot=10)
    with pytest.raises(InputError, match=r"confidence: expected a number in \(0, 1\), got 95"):
        analyze(good, confidence=95)
    with pytest.raises(InputError, match=r"records\[0\] \(trial 'x'\): operator name 'all' is reserved for the cells "
                                         "pooled over operators"):
        analyze([dict(good[0], operator="all", trial_id="x")])
    only = analyze(good[2:], n_boot=500)  # precision only: the baseline is absent
    assert only.comparisons == () and "no paired comparisons" in only.notes[-1]
