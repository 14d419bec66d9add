"""``shared-control live`` over loopback UDP against the reference adapter (``device-sim``, a process of
its own), lock-step; and the same scripted operator through the bridge against it in-process."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

import shared_control as sc
from shared_control.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _adapter(port: int, seed: int = 1) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.Popen([sys.executable, "-m", "shared_control.cli", "device-sim", "--connect", f"127.0.0.1:{port}",
                             "--seed", str(seed), "--wait", "120"], env=env, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
def test_live_lockstep_over_udp_records_and_exports(tmp_path, capsys):
    from shared_control.bench.recording import verify

    scen = tmp_path / "short.toml"
    base = (ROOT / "scenarios" / "lab_6dof.toml").read_text()
    scen.write_text(base.replace("time_limit_s = 30.0", "time_limit_s = 1.5").replace('name = "lab_6dof"', 'name = "short"')
                    .replace('profile = "careful_expert"', f'profile = "{ROOT / "operators" / "careful_expert.toml"}"'))
    port = _free_port()
    ad = _adapter(port)
    try:
        code = main(["live", str(scen), "--device", f"udp:127.0.0.1:{port}", "--lockstep", "--out", str(tmp_path),
                     "--no-images", "--export-replay", str(tmp_path / "session.csv"), "--connect-timeout", "120"])
        assert code == 0
    finally:
        ad.wait(60)
    err = ad.stderr.read()
    out = capsys.readouterr().out
    assert "session over (BYE)" in err, err
    assert "status: timeout" in out and "lock-step" in out, out
    rec = json.loads(next(tmp_path.glob("short-*-live-udp-*.json")).read_text())
    assert rec["ticks"] == 1500 and rec["live"]["counters"]["accepted"] == 1501
    assert rec["live"]["counters"]["malformed"] == 0 and rec["live"]["safe_stop_reason"] == ""
    assert rec["operator"]["profile"].startswith("live: UDP bridge")
    ok, text = verify(Path(rec["recording"]))
    assert ok, text
    assert (tmp_path / "session.csv").read_text().count("\n") > 100


def test_no_device_is_exit_2(tmp_path, capsys):
    port = _free_port()
    code = main(["live", "lab_6dof", "--device", f"udp:127.0.0.1:{port}", "--connect-timeout", "0.3", "--out",
                 str(tmp_path), "--no-images"])
    assert code == 2
    err = capsys.readouterr().err
    assert "no STATE datagram arrived within 0.3 s" in err and "device-sim --connect" in err
    assert list(tmp_path.iterdir()) == []  # no record, no recording of a session that never started


@pytest.mark.parametrize("device, match", [("spacemouse", "no spacenavd socket"), ("keyboard", "not a terminal"),
                                           ("joystick", "allowed: keyboard, spacemouse, udp:HOST:PORT")])
def test_unavailable_devices_are_exit_2(tmp_path, capsys, device, match, monkeypatch):
    import io

    monkeypatch.setattr(sys, "stdin", io.StringIO(""))
    if device == "spacemouse":
        from shared_control.live import local

        if os.path.exists(local.SPNAV_SOCKET) or local._evdev_nodes():
            pytest.skip("a SpaceMouse is connected to this machine")
    code = main(["live", "lab_6dof", "--device", device, "--out", str(tmp_path), "--record", "none"])
    assert code == 2
    assert match in capsys.readouterr().err


@pytest.mark.slow
def test_the_bridge_gives_the_in_process_outcome():
    """The careful_expert profile (seed 1, precision guidance) in-process and holding the reference
    adapter's simulated device through the bridge's bytes (lock-step): both succeed, task times within
    12 %. Measured (README, "Live sessions"): 7.097 s against 7.868 s, +10.9 %, with the shipped
    contact and operator models (before them, seeds 1-3 x precision/none: -6.3 % to +7.6 %). The
    bridge puts the simulated master behind a virtual coupling and renders the motor's wrench one tick
    later, about 2 ms added to the loop's 3.5 ms."""
    from shared_control.live.adapter import InProcessLink, SimulatedDevice
    from shared_control.live.session import LiveSettings
    from shared_control.live.trial import run_live

    s = sc.load_scenario("lab_6dof").with_seed(1)
    ref = sc.run_trial(s)
    live = run_live(s, InProcessLink(SimulatedDevice("careful_expert", 1)), LiveSettings(paced=False))
    assert ref.status == live.result.status == "success"
    a, b = ref.metrics["task_time_s"], live.result.metrics["task_time_s"]
    assert abs(b - a) / a < 0.12, (a, b)
