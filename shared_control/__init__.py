"""shared-control: a simulator for uncertainty-aware haptic shared control in teleoperation.

Importing the package (or any of its modules) changes nothing in the environment or on the disk.
The ``shared-control`` command configures numba's kernel cache itself; from Python, call
:func:`configure_numba_cache` once, before importing the modules that run trials.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

try:
    __version__ = version("shared-control")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+source"


def configure_numba_cache() -> Path | None:
    """Keep numba's compiled kernels in a cache folder of their own sources' version.

    Call it first, before importing :mod:`shared_control.trial` or any other module that compiles
    kernels (a kernel module imported earlier keeps numba's default and a RuntimeWarning says so)::

        import shared_control
        shared_control.configure_numba_cache()
        from shared_control.trial import run_trial

    It exports ``NUMBA_CACHE_DIR`` = ``<base>/<digest of the kernels' sources>`` (``<base>``: the
    user's ``NUMBA_CACHE_DIR``, else ``$XDG_CACHE_HOME/shared-control/numba``), which child
    processes inherit, and removes the folders of other versions unused for 30 days
    (:mod:`shared_control._numba_cache`). Returns the folder; None if it cannot be created (numba's
    default then stays). Calling it again, or in a child of a configured process, changes nothing.

    Without it numba uses its default: a cache in ``__pycache__`` next to each source file, whose
    entries are checked against that file's own modification time and size only. A kernel that
    calls a kernel of another module then keeps the callee's old machine code after only the
    callee's file changed (a ``git pull``, an edit): trials run the old arithmetic without a word
    until those ``__pycache__`` folders are removed.
    """
    from shared_control._numba_cache import configure

    return configure(stacklevel=3)
