"""The live view: MuJoCo's passive viewer on the trial's world, where a display exists.

:func:`open_view` returns ``(view, note)``: a :class:`MujocoView` when ``DISPLAY`` or
``WAYLAND_DISPLAY`` is set and the viewer opens, else ``None`` with a sentence saying why (the
session goes on, and its recording is written at the end: ``rerun FILE`` shows the scene, the
estimate's ellipsoids and the forces). The viewer copies the world's state every
:data:`VIEW_PERIOD_TICKS` ticks (``viewer.sync()``, under its lock; the window renders in its own
thread).
"""

from __future__ import annotations

import os
from typing import Any

#: Ticks between two copies of the state into the viewer (30 Hz at 1 kHz).
VIEW_PERIOD_TICKS = 33


class MujocoView:
    """``mujoco.viewer.launch_passive`` on the world's model and data, synced from the operator's tick."""

    def __init__(self) -> None:
        self.viewer: Any = None
        self.world: Any = None

    def attach(self, world: Any) -> None:
        import mujoco.viewer

        self.world = world
        try:
            self.viewer = mujoco.viewer.launch_passive(world.model, world.data, show_left_ui=False, show_right_ui=False)
        except Exception as exc:  # GLFW could not open a window on this display
            import sys

            print(f"view: MuJoCo's viewer did not open ({exc}); the session goes on with the recording", file=sys.stderr)
            self.viewer = None

    def tick(self, k: int) -> None:
        v = self.viewer
        if v is not None and not k % VIEW_PERIOD_TICKS and v.is_running():
            v.sync()

    def close(self) -> None:
        if self.viewer is not None:
            self.viewer.close()
            self.viewer = None


def open_view() -> tuple[MujocoView | None, str]:
    """The MuJoCo viewer if a display exists (module docstring), with a note for the user."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return None, ("view: no display (DISPLAY is not set); the session runs without a live view and its recording "
                      "is written at the end (open it with `rerun FILE`); on a desktop, run with --view mujoco there")
    try:
        import mujoco.viewer  # noqa: F401
    except Exception as exc:  # a GLFW without a usable display
        return None, f"view: MuJoCo's viewer cannot start ({exc}); the session goes on with the recording"
    return MujocoView(), "view: MuJoCo viewer (passive), synced at 30 Hz"
