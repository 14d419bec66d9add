"""shared-control: a simulator for uncertainty-aware haptic shared control in teleoperation."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("shared-control")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+source"

from shared_control import _numba_cache

_numba_cache.configure()  # before any kernel module is imported (see the module's docstring)
