"""study.plots: the expected figures are written, as valid, non-blank PNG files with titles that say n."""

from __future__ import annotations

import numpy as np

from shared_control.study.plots import make_plots
from shared_control.study.stats import analyze

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def study_records(*, sweep=True, uncertainty=True, seeds=5, values=(0.5, 2.0)):
    rng = np.random.default_rng(11)
    recs = []
    for op in ("careful", "novice"):
        for sw in (values if sweep else (None,)):
            for seed in range(seeds):
                base = rng.normal(10.0, 2.0)
                for g, dv in (("fixed", 0.0), ("precision", -1.0)):
                    ok = rng.random() < 0.8
                    m = {"task_time_s": base + dv + rng.normal(0, 0.3) if ok else None,
                         "hidden_mean_N": abs(rng.normal(1.0, 0.3)), "hand_rms_N": abs(rng.normal(2.0, 0.5)),
                         "est_err_translation_final_m": abs(rng.normal(2e-3, 5e-4))}
                    if uncertainty:
                        m["est_sd_translation_final_m"] = abs(rng.normal(1e-3, 3e-4))
                    status = "success" if ok else "timeout"
                    recs.append({"trial_id": f"{g}-{op}-{sw}-{seed}", "study": "s", "scenario": "lab",
                                 "scenario_digest": "x", "gains": g, "operator": op,
                                 "sweep": {} if sw is None else {"perception.scales.hand_eye": sw}, "seed": seed,
                                 "status": status, "reason": "", "metrics": {"status": status, "success": ok, **m},
                                 "wall_time_s": 1.0})
    return recs


def png_title(path):
    from PIL import Image

    with Image.open(path) as im:
        im.load()
        assert im.format == "PNG" and im.size[0] > 300 and im.size[1] > 200
        px = np.asarray(im.convert("L"), dtype=float)
        assert px.std() > 10  # not a blank canvas
        return im.text["Title"]


def test_figures_of_a_study_with_a_sweep(tmp_path):
    recs = study_records()
    st = analyze(recs, metrics=["task_time_s", "hand_rms_N"], n_boot=200)
    paths = make_plots(recs, st, tmp_path / "plots")
    assert [p.name for p in paths] == ["success.png", "differences.png", "dist_task_time_s.png", "dist_hand_rms_N.png",
                                       "uncertainty.png", "sweep_success.png", "sweep_task_time_s.png",
                                       "sweep_hand_rms_N.png"]
    for p in paths:
        assert p.read_bytes()[:8] == PNG_SIGNATURE
    n_ok = sum(r["status"] == "success" for r in recs)
    assert png_title(paths[0]) == "Success rate by gain mode (Wilson 95 % CI); n = 40 trials"
    assert png_title(paths[1]) == ("Paired differences d = gains - fixed: mean and 95 % CI (filled: Holm p < 0.05); "
                                   "pairs: 20 precision-fixed")
    assert png_title(paths[2]) == (f"task_time_s (successful trials) by gain mode; n = {n_ok} trials; lines join one "
                                   "seed")
    assert png_title(paths[4]) == ("Against the estimate at the trial's end: est_sd_translation_final_m and "
                                   "est_err_translation_final_m")
    assert png_title(paths[7]) == "hand_rms_N against the sweep (mean, bootstrap 95 % band); n = 40 trials"


def test_without_a_sweep_and_without_the_uncertainty_metric(tmp_path):
    recs = study_records(sweep=False, uncertainty=False)
    st = analyze(recs, metrics=["hidden_mean_N"], n_boot=200)
    paths = make_plots(recs, st, tmp_path)
    assert [p.name for p in paths] == ["success.png", "differences.png", "dist_hidden_mean_N.png", "uncertainty.png"]
    assert png_title(paths[3]) == "Against the estimate at the trial's end: est_err_translation_final_m"


def test_error_trials_are_left_out_and_no_records_give_no_figures(tmp_path):
    recs = study_records(sweep=False, seeds=3)
    recs.append(dict(recs[0], trial_id="broken", seed=99, status="error", metrics={}))
    st = analyze(recs, metrics=["hand_rms_N"], n_boot=200)
    paths = make_plots(recs, st, tmp_path)
    assert png_title(paths[2]) == "hand_rms_N by gain mode; n = 12 trials; lines join one seed"
    assert make_plots([], st, tmp_path / "none") == []


def test_a_sweep_of_words_and_lists_is_plotted_on_a_categorical_axis(tmp_path):
    recs = study_records(values=("hold", [1.0, 2.0]), seeds=3)
    st = analyze(recs, metrics=["hand_rms_N"], n_boot=200)
    paths = make_plots(recs, st, tmp_path)
    assert [p.name for p in paths][-2:] == ["sweep_success.png", "sweep_hand_rms_N.png"]
    assert png_title(paths[-1]) == "hand_rms_N against the sweep (mean, bootstrap 95 % band); n = 24 trials"
