"""Metrics of one trial, all from ground truth (the per-tick signals of :mod:`shared_control.trial.signals`).

Time and success
    ``task_time_s``: from tick 0 to the first tick whose insertion depth reaches the scenario's
    ``insertion_depth_m`` (``None`` without success); ``success``: that depth reached within the time
    limit; ``duration_s``: simulated time of the trial.
Environment contact force (the taskboard sensor's true force on the peg, ``F_env``, world)
    ``contact_time_s`` (ticks with ``|F_env| > CONTACT_MIN_N``), ``f_env_peak_N``, ``f_env_rms_N``
    (RMS over the contact ticks), ``f_env_impulse_Ns`` (``sum |F_env| dt``).
Hidden contact force (after Smisek et al. 2015, "Haptic guidance can hide forces")
    With ``F_e = s_f F_env`` the environment force mapped to the master by the force scaling,
    ``F_felt`` the force the master's motor puts on the hand (feedback plus guidance), expressed in
    the task axes, and ``n = F_env / |F_env|``::

        h = clip((F_e - F_felt) . n, 0, |F_e|)       while in contact, 0 otherwise

    ``h = |F_e|`` when nothing of the environment's push along ``n`` reaches the hand (or guidance
    cancels it), ``h = 0`` when the hand feels at least all of it. Reported: ``hidden_peak_N``,
    ``hidden_mean_N`` (mean over the contact ticks), ``hidden_impulse_Ns`` (``sum h dt``),
    ``hidden_fraction`` (fraction of contact time with ``h > 0.5 |F_e|``) and
    ``hidden_impulse_ratio`` (``sum h / sum |F_e|``: 1 when all of it is hidden).

    1-DoF joystick: the motor pushes only along the joystick axis, which the mapping ties to the
    insertion axis ``a`` (z of the alignment reference, task frame); the felt force in task axes is
    ``F_felt = f_motor a`` and the same formula applies; since ``F_e . n = |F_e|`` it reads
    ``h = clip(|F_e| - f_motor (a . n), 0, |F_e|)``. The joystick hides the axial part of ``F_e`` as
    far as it does not render it, and the lateral part (which no 1-DoF device can show) always: a
    purely lateral push on the wall (``a . n = 0``) is hidden entirely, whatever the joystick does.
    That is what an operator of a 1-DoF device cannot feel.
    Smoothed variant (``hidden_smoothed_mean_N``, ``hidden_smoothed_impulse_ratio``,
    ``hidden_smoothed_fraction``): the same formula on ``F_env`` and ``F_felt`` averaged over a centred
    ``HIDDEN_WINDOW_S`` (20 ms) boxcar, contact where the averaged ``|F_env| > CONTACT_MIN_N``. The
    simulated peg sliding on a wall chatters (contacts of 1-2 ticks every ~8 ticks); per tick, the
    feedback's one-tick transport lag then counts nearly every pulse as hidden although the hand
    receives the same impulse a millisecond later. A hand does not resolve force within a few
    milliseconds, so the smoothed figures are the ones to compare between conditions; the per-tick ones
    are the metric's primary definition, reported unchanged beside them.
Effort
    ``hand_rms_N``: RMS of the hand's force on the handle; ``hand_work_J``: ``sum F_hand . v dt``
    (net work of the hand on the handle), ``hand_positive_work_J`` its positive part.
Guidance
    ``gain_scale_mean``: mean over time and the six directions of the gain's fraction of nominal;
    ``gain_translation_mean_N_per_m``: mean of the translational diagonal of the gain matrix;
    ``guidance_work_J``: work of the rendered guidance on the master, ``sum (F_g . v + tau_g . w) dt``.
Estimate
    The error ``xi = log(T_peg_hole_true^-1 T_peg_hole_est)`` (the right error in the hole frame, the
    frame of ``cov_hole``) and ``NEES = xi^T cov_hole^-1 xi`` sampled at each estimator output:
    ``est_err_translation_mean_m``, ``est_err_rotation_mean_rad``, their final values, ``nees_mean``
    (a consistent 6-DoF estimate has mean 6), ``nees_final``, ``est_valid_fraction``; the estimator's
    own position uncertainty ``sigma = sqrt(lambda_max(cov_hole[:3, :3]))`` averaged over the ticks with
    an estimate, ``est_sd_translation_mean_m``, and at the end, ``est_sd_translation_final_m``.
Jams and retries (documented rules)
    A *jam*: a run of consecutive 0.25 s windows, before insertion, each in contact for at least 90 % of
    its ticks with ``|F_env| >= JAM_FORCE_N`` on average, over which the depth advances less than
    ``JAM_PROGRESS_M``; ``jams`` counts the runs, ``jam_time_s`` their length. A *retry*: the peg leaves
    contact for at least ``RETRY_GAP_S`` and pulls back at least ``RETRY_BACKOFF_M`` from the deepest point
    of the contact episode before, then touches again.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from shared_control.clock import whole_ticks
from shared_control.scenario import Scenario
from shared_control.trial.signals import CONTACT_MIN_N, Signals

HIDDEN_WINDOW_S = 0.02
JAM_FORCE_N = 2.0
JAM_WINDOW_S = 0.25
JAM_PROGRESS_M = 0.5e-3
RETRY_GAP_S = 0.2
RETRY_BACKOFF_M = 1e-3


def hidden_force(f_env: np.ndarray, f_felt: np.ndarray, contact: np.ndarray, force_scale: float) -> np.ndarray:
    """Per-tick hidden force ``h`` (n,) [N, master units] (module docstring).

    Parameters
    ----------
    f_env : (n, 3) true environment force on the peg, task frame [N].
    f_felt : (n, 3) the master's force on the hand, task axes [N].
    contact : (n,) truthy where in contact.
    force_scale : master newtons per slave newton.
    """
    fe = force_scale * np.asarray(f_env, dtype=float)
    mag = np.linalg.norm(fe, axis=1)
    out = np.zeros(len(fe))
    c = (np.asarray(contact) > 0.5) & (mag > 0)
    nvec = fe[c] / mag[c, None]
    out[c] = np.clip(np.einsum("ij,ij->i", fe[c] - np.asarray(f_felt, dtype=float)[c], nvec), 0.0, mag[c])
    return out


def moving_average(x: np.ndarray, n: int) -> np.ndarray:
    """Centred boxcar mean over ``n`` rows (shorter at the ends), along axis 0."""
    x = np.asarray(x, dtype=float)
    if n <= 1 or len(x) == 0:
        return x.copy()
    c = np.concatenate([np.zeros((1, *x.shape[1:])), np.cumsum(x, axis=0)])
    i = np.arange(len(x))
    lo = np.clip(i - n // 2, 0, len(x))
    hi = np.clip(i - n // 2 + n, 0, len(x))
    w = (hi - lo).reshape(-1, *([1] * (x.ndim - 1)))
    return (c[hi] - c[lo]) / w


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` of the True runs of a boolean array."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.flatnonzero(np.diff(m.astype(np.int8)))
    return list(zip(d[::2].tolist(), d[1::2].tolist()))


def jams(depth: np.ndarray, fmag: np.ndarray, contact: np.ndarray, tick_s: float, stop: int) -> tuple[int, float]:
    """``(count, total time [s])`` of jams before tick ``stop`` (module docstring)."""
    w = whole_ticks("JAM_WINDOW_S", JAM_WINDOW_S, tick_s, allow_zero=False, exact=False)
    nwin = stop // w
    stuck = np.zeros(nwin, dtype=bool)
    for i in range(nwin):
        sl = slice(i * w, (i + 1) * w)
        c = contact[sl] > 0.5
        if c.mean() >= 0.9 and fmag[sl].mean() >= JAM_FORCE_N and np.ptp(depth[sl]) < JAM_PROGRESS_M:
            stuck[i] = True
    runs = _runs(stuck)
    return len(runs), sum(b - a for a, b in runs) * w * tick_s


def retries(depth: np.ndarray, contact: np.ndarray, tick_s: float) -> int:
    """Number of retries (module docstring)."""
    episodes = _runs(contact > 0.5)
    gap = whole_ticks("RETRY_GAP_S", RETRY_GAP_S, tick_s, exact=False)
    count, prev_max, last_stop = 0, None, 0  # last_stop is read once prev_max is set
    for a, b in episodes:
        if prev_max is not None and a - last_stop >= gap and depth[last_stop:a].min() <= prev_max - RETRY_BACKOFF_M:
            count += 1
            prev_max = depth[a:b].max()
        else:
            prev_max = depth[a:b].max() if prev_max is None else max(prev_max, depth[a:b].max())
        last_stop = b
    return count


def _f(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def compute_metrics(sig: Signals, scenario: Scenario, success_tick: int | None, status: str) -> dict[str, Any]:
    """All metrics of one trial as a flat dict of numbers (``None`` where undefined)."""
    dt = sig.tick_s
    n = sig.used
    sf = scenario.coupling.force_scale
    out: dict[str, Any] = {"status": status, "success": success_tick is not None,
                           "task_time_s": None if success_tick is None else (success_tick + 1) * dt,
                           "duration_s": n * dt}
    if n == 0:
        return out
    fe, cont = sig["f_env"], sig["contact"]
    fmag = np.linalg.norm(fe, axis=1)
    c = cont > 0.5
    nc = int(c.sum())
    out["contact_time_s"] = nc * dt
    out["f_env_peak_N"] = float(fmag.max())
    out["f_env_rms_N"] = float(np.sqrt(np.mean(fmag[c] ** 2))) if nc else 0.0
    out["f_env_impulse_Ns"] = float(fmag.sum() * dt)
    h = hidden_force(fe, sig["f_felt"], cont, sf)
    fem = sf * fmag
    out["hidden_peak_N"] = float(h.max())
    out["hidden_mean_N"] = float(h[c].mean()) if nc else 0.0
    out["hidden_impulse_Ns"] = float(h.sum() * dt)
    out["hidden_fraction"] = float((h[c] > 0.5 * fem[c]).mean()) if nc else 0.0
    tot = float(fem[c].sum())
    out["hidden_impulse_ratio"] = float(h[c].sum() / tot) if tot > 0 else 0.0
    w = max(1, int(round(HIDDEN_WINDOW_S / dt)))
    fe_s, felt_s = moving_average(fe, w), moving_average(sig["f_felt"], w)
    mag_s = sf * np.linalg.norm(fe_s, axis=1)
    c_s = mag_s > sf * CONTACT_MIN_N
    h_s = hidden_force(fe_s, felt_s, c_s, sf)
    tot_s = float(mag_s[c_s].sum())
    out["hidden_smoothed_mean_N"] = float(h_s[c_s].mean()) if c_s.any() else 0.0
    out["hidden_smoothed_impulse_ratio"] = float(h_s[c_s].sum() / tot_s) if tot_s > 0 else 0.0
    out["hidden_smoothed_fraction"] = float((h_s[c_s] > 0.5 * mag_s[c_s]).mean()) if c_s.any() else 0.0
    fh, vm = sig["f_hand"], sig["v_master"]
    p_hand = np.einsum("ij,ij->i", fh, vm)
    out["hand_rms_N"] = float(np.sqrt(np.mean(np.einsum("ij,ij->i", fh, fh))))
    out["hand_work_J"] = float(p_hand.sum() * dt)
    out["hand_positive_work_J"] = float(np.clip(p_hand, 0, None).sum() * dt)
    gs, gd = sig["gain_scale"], sig["gain_diag"]
    out["gain_scale_mean"] = float(gs.mean())
    out["gain_translation_mean_N_per_m"] = float(gd[:, :3].mean())
    if scenario.master.kind == "1dof":
        fg = np.einsum("ij,ij->i", sig["f_guid"], sig["axis"])
        p_g = fg * vm[:, 0]
    else:
        p_g = np.einsum("ij,ij->i", sig["f_guid"], vm) + np.einsum("ij,ij->i", sig["t_guid"], sig["w_master"])
    out["guidance_work_J"] = float(p_g.sum() * dt)
    err, nees, valid = sig["est_err"], sig["nees"], sig["est_valid"]
    ok = np.isfinite(nees)
    out["est_valid_fraction"] = float((valid > 0.5).mean())
    if ok.any():
        et = np.linalg.norm(err[ok, :3], axis=1)
        er = np.linalg.norm(err[ok, 3:], axis=1)
        out["est_err_translation_mean_m"] = float(et.mean())
        out["est_err_rotation_mean_rad"] = float(er.mean())
        out["est_err_translation_final_m"] = float(et[-1])
        out["est_err_rotation_final_rad"] = float(er[-1])
        # the estimator's own 1-sigma position uncertainty: sqrt of the largest eigenvalue of cov[:3, :3]
        sd = np.sqrt(np.clip(np.linalg.eigvalsh(sig["cov"][ok, :3, :3])[:, -1], 0.0, None))
        out["est_sd_translation_mean_m"] = float(sd.mean())
        out["est_sd_translation_final_m"] = float(sd[-1])
        out["nees_mean"] = float(nees[ok].mean())
        out["nees_final"] = float(nees[ok][-1])
    else:
        for k in ("est_err_translation_mean_m", "est_err_rotation_mean_rad", "est_err_translation_final_m",
                  "est_err_rotation_final_rad", "est_sd_translation_mean_m", "est_sd_translation_final_m", "nees_mean",
                  "nees_final"):
            out[k] = None
    depth = sig["depth_m"]
    stop = n if success_tick is None else success_tick
    out["jams"], out["jam_time_s"] = jams(depth, fmag, cont, dt, stop)
    out["retries"] = retries(depth, cont, dt)
    return {k: (_f(v) if isinstance(v, float) else v) for k, v in out.items()}
