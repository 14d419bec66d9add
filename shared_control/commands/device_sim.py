"""The reference device adapter: a simulated haptic device that connects to `live --device udp:HOST:PORT`.

A 6-DoF master model (the preset the session names) held by a scripted operator profile, speaking
the bridge's wire format (shared_control/live/wire.py) over UDP: STATE out at 1 kHz, COMMAND (the
wrench to render, the screen) in. Start `shared-control live SCENARIO --device udp:127.0.0.1:47000`
first, then `shared-control device-sim --connect 127.0.0.1:47000`. What a real device's adapter does
instead: shared_control/live/adapter.py and the README's "Live sessions".
"""

from __future__ import annotations

import argparse

COMMAND = "device-sim"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from shared_control.live import adapter

    adapter.add_arguments(parser)


def main(args: argparse.Namespace) -> int:
    from shared_control.live import adapter

    return adapter.main(args)
