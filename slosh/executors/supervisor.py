"""Keeps N worker processes alive: a worker that dies is replaced; SIGTERM stops them all gracefully.

Which processes: SLOSH_WORKERS local workers (`python -m slosh.worker`), or with
SLOSH_EXECUTOR=dask the one Dask executor (`python -m slosh.executors.dask`), supervised
the same way (slosh.executors.command / processes). It lives with the executors, which say
what to start: a worker process knows nothing of them.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import threading
import time

from slosh import executors
from slosh.settings import Settings

log = logging.getLogger("slosh.supervisor")
# How long after its grace period a worker that has not exited is killed.
STRAGGLER_SECONDS = 3.0


def worker_env(settings: Settings) -> dict[str, str]:
    """The environment of a child worker: this process's settings, whatever their source."""
    env = dict(os.environ)
    for name, value in settings.model_dump().items():
        key = f"SLOSH_{name.upper()}"
        if value is None:
            env.pop(key, None)
        else:
            env[key] = str(value)
    return env


class Supervisor:
    """Starts `count` `python -m slosh.worker` processes (or the Dask executor) and restarts any that exit."""

    def __init__(self, settings: Settings, count: int | None = None) -> None:
        self.settings = settings
        self.count = executors.processes(settings) if count is None else count
        self.procs: list[subprocess.Popen] = []
        self.stopping = threading.Event()
        self.restarts = 0
        self._stop_requested = False
        self._started: dict[int, float] = {}

    def _spawn(self) -> subprocess.Popen:
        proc = subprocess.Popen(executors.command(self.settings, os.getpid()), env=worker_env(self.settings))
        log.info("supervisor: started %s pid %s", "the Dask executor" if self.settings.executor == "dask"
                 else "worker", proc.pid)  # fmt: skip
        self._started[proc.pid] = time.monotonic()
        return proc

    def start(self) -> None:
        self.procs = [self._spawn() for _ in range(self.count)]

    def check(self) -> None:
        """Replace every worker that has exited (unless we are stopping)."""
        for i, proc in enumerate(self.procs):
            code = proc.poll()
            if code is not None and not self.stopping.is_set() and not self._stop_requested:
                if time.monotonic() - self._started.get(proc.pid, 0.0) < 2.0:
                    continue  # it died right after starting: back off instead of respawning in a tight loop
                self._started.pop(proc.pid, None)
                log.warning("supervisor: worker pid %s exited with %s; replacing it", proc.pid, code)
                self.restarts += 1
                self.procs[i] = self._spawn()

    def request_stop(self) -> None:
        """Ask `run()` to return (within its interval): safe in a signal handler, it takes no lock."""
        self._stop_requested = True

    def run(self, interval: float = 0.5) -> None:
        """Start the workers and keep them alive until `stop()` or `request_stop()`."""
        self.start()
        while not self._stop_requested and not self.stopping.wait(interval):
            self.check()

    def stop(self, timeout: float | None = None) -> None:
        """SIGTERM every worker, wait for them to finish or release their runs, then SIGKILL stragglers.

        A worker stops its run when its grace period is over (the engine checks for it
        at every step), so it exits within about a second of that; STRAGGLER_SECONDS more
        and it is killed (its run then goes back to the queue when its lease expires).
        """
        self.stopping.set()
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + (
            self.settings.shutdown_grace_seconds + STRAGGLER_SECONDS if timeout is None else timeout
        )
        for proc in self.procs:
            remaining = max(0.0, deadline - time.monotonic())
            try:
                proc.wait(remaining)
            except subprocess.TimeoutExpired:
                log.warning("supervisor: worker pid %s did not stop; killing it", proc.pid)
                proc.kill()
                proc.wait()
