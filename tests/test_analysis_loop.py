"""The loop analysis and the analyze command: the reference figures, verdicts, the scenario
sections' validation (messages pinned), position-force against simulation, transparency."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from shared_control.analysis.loop import LinearLoop
from shared_control.analysis.report import analyze
from shared_control.cli import main as cli_main
from shared_control.errors import ScenarioError
from shared_control.scenario import load_teleop_scenario, parse_teleop_sections
from shared_control.teleop.bilateral1d import LoopConfig, Slave1Dof, Slave1DofParams, growth_ratio, simulate
from shared_control.teleop.channel import ChannelConfig
from shared_control.teleop.masters import Joystick1Dof, JoystickParams, hold

ROOT = Path(__file__).resolve().parents[1]
SC = ROOT / "scenarios"


def test_analyze_verdicts_on_the_shipped_scenarios():
    rep = analyze(load_teleop_scenario(SC / "analysis-pp-stiff.toml"))
    assert rep["verdict"] == "stable" and "channel.delay_s" in rep["limiting_parameter"]
    assert rep["critical_one_way_delay_s"] == pytest.approx(7.348e-3, abs=2e-6)
    assert rep["sampled_critical_one_way_ticks"] == 7
    assert rep["phase_margin_deg"] > 0 and rep["gain_margin"] > 1
    assert rep["llewellyn_limit_one_way_s"] == pytest.approx(5.40e-3, abs=1e-5)
    assert analyze(load_teleop_scenario(SC / "analysis-pp-stiff-8ms.toml"))["verdict"] == "unstable"
    wall = analyze(load_teleop_scenario(SC / "analysis-wall.toml"))
    assert wall["verdict"] == "stable" and wall["sampled_limit_N_per_m"] == pytest.approx(4006.7, abs=0.5)
    assert wall["colgate_bound_N_per_m"] == pytest.approx(4000.0)
    geo = analyze(load_teleop_scenario(SC / "analysis-geo-wave.toml"))
    assert geo["verdict"] == "stable" and "wave variables" in geo["limiting_parameter"]


@pytest.mark.parametrize("K, d, verdict", [(3000.0, 0, "stable"), (4006.0, 0, "marginal"), (5000.0, 0, "unstable"),
                                           (1200.0, 1, "stable"), (1500.0, 1, "unstable")])
def test_wall_verdicts(K, d, verdict):
    sc = parse_teleop_sections({"coupling": {"architecture": "virtual_wall", "kp_N_per_m": K, "kd_Ns_per_m": 0.0,
                                             "computation_delay_ticks": d}})
    assert analyze(sc)["verdict"] == verdict


def test_transmitted_impedance_of_pp_is_the_series_spring():
    L = LinearLoop.from_scenario(load_teleop_scenario(SC / "analysis-pp-stiff.toml"))
    Zt, Ze = L.transmitted_impedance(np.array([1e-3]))
    assert abs(Zt[0] / Ze[0]) == pytest.approx(2000.0 / (2000.0 + 1e4), rel=1e-4)  # kp ke/(kp+ke) over ke


def test_position_force_delay_limit_agrees_with_simulation():
    sc = parse_teleop_sections({
        "hand": {"stiffness_N_per_m": 200.0, "damping_Ns_per_m": 5.0},
        "coupling": {"architecture": "position_force", "kp_N_per_m": 2000.0, "kd_Ns_per_m": 5.0, "force_gain": 0.1},
        "environment": {"stiffness_N_per_m": 1e4},
    })
    L = LinearLoop.from_scenario(sc)
    n_crit = L.discrete_critical_ticks(max_ticks=40)
    crit = L.critical_round_trip_s() / 2
    assert n_crit == 21 and abs(n_crit * 1e-3 - crit) / crit < 0.2  # 21 ticks vs 21.9 ms

    def sim(n: int) -> float:
        m = Joystick1Dof(JoystickParams(0.2, 2.0), v0_m_s=0.01)
        s = Slave1Dof(Slave1DofParams(unilateral=False), 1e-3)
        ch = ChannelConfig(delay_s=n * 1e-3)
        cfg = LoopConfig("position_force", 2000.0, 5.0, 0.1, forward=ch, backward=ch)
        return growth_ratio(simulate(m, s, cfg, hold(0.0, 200.0, 5.0), 6000, np.random.default_rng(0))["x_s"], 1500)

    assert sim(n_crit - 1) < 1.0 < sim(n_crit)


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def test_scenario_sections_are_validated(tmp_path):
    with pytest.raises(ScenarioError, match=r"s.toml: unknown key coupling.kp = 10; allowed: architecture, kp_N_per_m"):
        load_teleop_scenario(_write(tmp_path, "[coupling]\nkp = 10\n"))
    with pytest.raises(ScenarioError, match=r"unknown section \[guidance\]; allowed: master, hand, coupling, channel"):
        load_teleop_scenario(_write(tmp_path, "[guidance]\ngain = 1\n"))
    with pytest.raises(ScenarioError, match=r"coupling.architecture = 'model_mediated': unknown; allowed: position_position"):
        load_teleop_scenario(_write(tmp_path, "[coupling]\narchitecture = 'model_mediated'\n"))
    with pytest.raises(ScenarioError, match=r"master.mass_kg = 'heavy': expected a finite number"):
        load_teleop_scenario(_write(tmp_path, "[master]\nmass_kg = 'heavy'\n"))
    with pytest.raises(ScenarioError, match=r"channel.forward.delay_s: 0.0025 s is not a whole number of ticks of 0.001 s"):
        load_teleop_scenario(_write(tmp_path, "[channel]\ndelay_s = 0.0025\n"))
    with pytest.raises(ScenarioError, match=r"unknown key channel.backward.lag = 1; allowed: delay_s, period_s"):
        load_teleop_scenario(_write(tmp_path, "[channel.backward]\nlag = 1\n"))
    with pytest.raises(ScenarioError, match=r"master.preset = 'phantom': unknown; allowed: interact, omega6, sigma7"):
        load_teleop_scenario(_write(tmp_path, "[master]\npreset = 'phantom'\n"))
    with pytest.raises(ScenarioError, match=r"cannot read the scenario file"):
        load_teleop_scenario(tmp_path / "missing.toml")
    sc = load_teleop_scenario(_write(tmp_path, "[channel]\ndelay_s = 0.004\n[channel.backward]\ndelay_s = 0.002\n"))
    assert (sc.forward.delay_s, sc.backward.delay_s) == (0.004, 0.002)


@pytest.mark.parametrize("text, msg", [
    ("[slave]\nmass_kg = 0\n", r"s.toml: slave.mass_kg = 0: expected a number > 0"),
    ("[hand]\ndamping_Ns_per_m = -1\n", r"s.toml: hand.damping_Ns_per_m = -1: expected a number >= 0"),
    ("[channel]\nloss_bad = -0.5\n", r"s.toml: channel.loss_bad = -0.5: expected a number >= 0"),
    ("[coupling]\ncomputation_delay_ticks = 1.5\n", r"s.toml: coupling.computation_delay_ticks = 1.5: expected a whole "
                                                    r"number >= 0"),
    ("[coupling]\npassivity = 3\n", r"s.toml: coupling.passivity = 3: expected a string"),
    ("master = 3\n", r"s.toml: \[master\] must be a table, got 3"),
    ("[channel]\nloss_good = 2.0\n", r"s.toml: \[channel\]: loss_good: expected a probability in \[0, 1\], got 2.0"),
    ("[channel]\nperiod_s = 0.0\n", r"s.toml: channel.period_s = 0.0: expected a number > 0"),
])
def test_teleop_values_are_refused_with_file_key_value_and_what_is_allowed(tmp_path, text, msg):
    with pytest.raises(ScenarioError, match=msg):
        load_teleop_scenario(_write(tmp_path, text))


def test_analyze_command_prints_a_verdict_writes_a_plot_and_json(tmp_path, capsys):
    code = cli_main(["analyze", str(SC / "analysis-pp-stiff-8ms.toml"), "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0 and "verdict: unstable; limiting parameter: channel.delay_s" in out
    assert (tmp_path / "analysis-pp-stiff-8ms-bode.png").stat().st_size > 10_000
    assert cli_main(["analyze", str(SC / "analysis-wall.toml"), "--no-plot", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["verdict"] == "stable" and rep["kind"] == "virtual_wall"
    assert cli_main(["analyze", str(tmp_path / "nope.toml")]) == 2


@pytest.mark.parametrize("name, analysed, simulated", [
    ("analysis-pp-stiff", "stable", "stable"), ("analysis-pp-stiff-8ms", "unstable", "unstable"),
    ("analysis-wall", "stable", "stable"), ("analysis-geo-tdpa", "stable", "stable"),
])
def test_analyze_and_simulation_agree_on_the_shipped_scenarios(name, analysed, simulated, capsys):
    assert cli_main(["analyze", str(SC / f"{name}.toml"), "--no-plot", "--simulate", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["verdict"] == analysed and rep["sim_simulated"] == simulated
    if name == "analysis-geo-tdpa":
        assert abs(rep["sim_drift_m"]) < 0.005  # reported; a few tenths of a millimetre here
