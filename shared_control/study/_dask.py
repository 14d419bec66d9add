"""The study runner's Dask worker plugin: numba's kernel cache configured on every worker.

A worker of a ``distributed`` cluster is a process of its own, possibly on another host, that
imports the kernel modules when it unpickles its first trial. :class:`NumbaCachePlugin`, registered
by :func:`shared_control.study.runner.run_dask` before any trial is sent, runs
:func:`shared_control._numba_cache.configure` on each worker as it starts (workers that join later
too) when the submitting process had configured its own cache, and leaves numba's default
otherwise, as that process has. Imported only with ``distributed`` installed.
"""

from __future__ import annotations

from distributed.diagnostics.plugin import WorkerPlugin

from shared_control import _numba_cache


class NumbaCachePlugin(WorkerPlugin):
    """Configure numba's cache on a worker (``configure``: whether the submitting process did)."""

    name = "shared-control-numba-cache"
    idempotent = True

    def __init__(self, configure: bool) -> None:
        self.configure = bool(configure)

    def setup(self, worker) -> None:
        if self.configure:
            _numba_cache.configure()
