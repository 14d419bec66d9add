"""Metrics on synthetic signals: the hidden-force definition, jams, retries, the summary numbers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from shared_control.metrics import compute_metrics, hidden_force, jams, retries
from shared_control.scenario import SCENARIOS_DIR, load_scenario
from shared_control.trial.signals import Signals

F = np.array([[0.0, -3.0, 4.0]])  # |F| = 5 N
ONE = np.ones(1)


@pytest.mark.parametrize("felt, h", [
    (np.zeros((1, 3)), 5.0),              # nothing felt: all hidden
    (F, 0.0),                             # all felt
    (2 * F, 0.0),                         # more than all felt: nothing hidden (clipped at 0)
    (-F, 5.0),                            # felt the other way: all hidden (clipped at |F|)
    (0.4 * F, 3.0),                       # 40 % felt
    (np.array([[5.0, 0.0, 0.0]]), 5.0),   # felt only across n: all hidden
])
def test_hidden_force_golden_values(felt, h):
    assert hidden_force(F, felt, ONE, 1.0)[0] == pytest.approx(h)


def test_hidden_force_uses_the_force_scale_and_contact():
    assert hidden_force(F, 0.5 * F, ONE, 0.5)[0] == pytest.approx(0.0)  # master shows s_f F exactly
    assert hidden_force(F, np.zeros((1, 3)), ONE, 0.5)[0] == pytest.approx(2.5)
    assert hidden_force(F, np.zeros((1, 3)), np.zeros(1), 1.0)[0] == 0.0  # out of contact


def test_hidden_force_of_a_one_dof_joystick():
    # the joystick renders f along its axis a; a purely lateral push on the wall is hidden whatever it does
    a = np.array([0.0, 0.0, 1.0])
    lateral = np.array([[2.0, 0.0, 0.0]])
    assert hidden_force(lateral, 7.0 * a[None], ONE, 1.0)[0] == pytest.approx(2.0)
    # an axial push rendered in full is felt; a 45-degree push rendered axially hides |F| - f cos 45
    assert hidden_force(np.array([[0.0, 0.0, 3.0]]), 3.0 * a[None], ONE, 1.0)[0] == pytest.approx(0.0)
    f45 = np.array([[2.0, 0.0, 2.0]])
    assert hidden_force(f45, 2.0 * a[None], ONE, 1.0)[0] == pytest.approx(np.sqrt(8) - 2.0 / np.sqrt(2))


def test_jams_and_retries_on_a_scripted_history():
    dt = 1e-3
    n = 6000
    depth = np.zeros(n)
    contact = np.zeros(n)
    fmag = np.zeros(n)
    # 0-1 s: in contact pushing 5 N without progress (a 1 s jam); 1-1.5 s: pulled back 3 mm, free;
    # 1.5-3 s: contact again and progress 10 mm; 3-3.3 s: brief 0.1 s lift-off without backing off
    contact[:1000], fmag[:1000] = 1.0, 5.0
    depth[1000:1500] = -0.003
    contact[1500:3000], fmag[1500:3000] = 1.0, 3.0
    depth[1500:3000] = np.linspace(0.0, 0.01, 1500)
    depth[3000:] = 0.01
    contact[3100:], fmag[3100:] = 1.0, 0.5
    count, t = jams(depth, fmag, contact, dt, n)
    assert (count, t) == (1, pytest.approx(1.0))
    assert retries(depth, contact, dt) == 1


def test_summary_metrics_of_synthetic_signals():
    sc = load_scenario(SCENARIOS_DIR / "lab_6dof.toml")
    sc = dataclasses.replace(sc, coupling=dataclasses.replace(sc.coupling, force_scale=1.0))
    sig = Signals(2000, 1e-3)
    sig.used = 1000
    A = sig.arrays
    A["f_env"][500:1000] = [0.0, 0.0, 4.0]
    A["contact"][500:1000] = 1.0
    A["f_felt"][500:1000] = [0.0, 0.0, 1.0]  # a quarter felt
    A["f_hand"][:1000] = [3.0, 0.0, 4.0]
    A["v_master"][:1000] = [0.01, 0.0, 0.0]
    A["f_guid"][:1000] = [1.0, 0.0, 0.0]
    A["gain_scale"][:1000] = 0.5
    A["gain_diag"][:1000] = [500.0, 500.0, 0.0, 1.0, 1.0, 1.0]
    A["depth_m"][:1000] = np.linspace(-0.02, 0.03, 1000)
    m = compute_metrics(sig, sc, 999, "success")
    assert m["success"] and m["task_time_s"] == pytest.approx(1.0)
    assert m["contact_time_s"] == pytest.approx(0.5)
    assert m["f_env_peak_N"] == 4.0 and m["f_env_rms_N"] == pytest.approx(4.0)
    assert m["f_env_impulse_Ns"] == pytest.approx(2.0)
    assert m["hidden_peak_N"] == pytest.approx(3.0) and m["hidden_mean_N"] == pytest.approx(3.0)
    assert m["hidden_impulse_Ns"] == pytest.approx(1.5)
    assert m["hidden_fraction"] == 1.0 and m["hidden_impulse_ratio"] == pytest.approx(0.75)
    assert m["hand_rms_N"] == pytest.approx(5.0)
    assert m["hand_work_J"] == pytest.approx(3.0 * 0.01 * 1.0)
    assert m["guidance_work_J"] == pytest.approx(0.01)
    assert m["gain_scale_mean"] == pytest.approx(0.5)
    assert m["gain_translation_mean_N_per_m"] == pytest.approx(1000.0 / 3)
    assert m["nees_mean"] is None and m["jams"] == 0 and m["retries"] == 0


def test_smoothed_hidden_force_forgives_a_one_tick_lag_on_a_chattering_contact():
    sc = load_scenario(SCENARIOS_DIR / "lab_6dof.toml")
    sc = dataclasses.replace(sc, coupling=dataclasses.replace(sc.coupling, force_scale=1.0))
    sig = Signals(1000, 1e-3)
    sig.used = 1000
    A = sig.arrays
    pulses = np.arange(100, 900, 8)  # a 1-tick contact every 8 ticks, felt one tick later
    A["f_env"][pulses] = [-2.0, 0.0, 0.5]
    A["contact"][pulses] = 1.0
    A["f_felt"][pulses + 1] = [-2.0, 0.0, 0.5]
    m = compute_metrics(sig, sc, None, "timeout")
    assert m["hidden_impulse_ratio"] == pytest.approx(1.0)  # per tick: every pulse hidden
    assert m["hidden_smoothed_impulse_ratio"] < 0.05  # over 20 ms: felt
    sig.arrays["f_felt"][:] = 0.0
    m = compute_metrics(sig, sc, None, "timeout")
    assert m["hidden_smoothed_impulse_ratio"] == pytest.approx(1.0)
