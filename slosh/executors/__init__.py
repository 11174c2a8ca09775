"""Executors: what computes the runs that the queue hands out.

An executor sits between the queue (slosh.store, the one source of truth, on the
service's machine) and the compute (slosh.execution.compute.compute, the same function
whatever the executor):

- `local` (the default): SLOSH_WORKERS worker processes on this machine
  (slosh.worker.process.Worker), each claiming, computing and storing runs.
- `dask`: one executor process beside the API (slosh.executors.dask.DaskExecutor) that
  claims runs with the same leases and fencing, sends them to a Dask cluster as tasks
  (slosh.executors.remote.run_task) and stores their results through the same fenced
  completion. SLOSH_EXECUTOR=dask and SLOSH_DASK_SCHEDULER=tcp://host:8786 pick it
  (`slosh serve --executor dask --scheduler tcp://host:8786`); docs/scale-out.md.

`slosh serve` and `slosh worker` start and supervise either (slosh.executors.supervisor):
`command` and `processes` say what to start. Nothing here imports `distributed`, an
optional dependency (`pip install 'slosh[dask]'`).
"""

from __future__ import annotations

import importlib.util
import sys

from slosh.settings import Settings

EXECUTORS = ("local", "dask")
# How to install the Dask executor's dependency (pyproject.toml's `dask` extra, whose
# comment says why its bounds).
DASK_EXTRA = "pip install 'slosh[dask]'"


def processes(settings: Settings) -> int:
    """How many processes the supervisor keeps alive: SLOSH_WORKERS local workers, or one
    Dask executor (none with SLOSH_WORKERS=0: the API alone, as with local workers)."""
    if settings.executor == "dask":
        return 1 if settings.workers > 0 else 0
    return settings.workers


def command(settings: Settings, parent_pid: int) -> list[str]:
    """The command line of one supervised process of this executor."""
    module = "slosh.executors.dask" if settings.executor == "dask" else "slosh.worker"
    return [sys.executable, "-m", module, "--parent-pid", str(parent_pid)]


def missing_dependency(settings: Settings) -> str | None:
    """Why this executor cannot start here (its package is not installed), or None."""
    if settings.executor == "dask" and importlib.util.find_spec("distributed") is None:
        return f"SLOSH_EXECUTOR=dask needs the `distributed` package, which is not installed: {DASK_EXTRA}"
    return None


__all__ = ["DASK_EXTRA", "EXECUTORS", "command", "missing_dependency", "processes"]
