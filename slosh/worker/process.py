"""One worker process: claim a run, simulate it, store the result, repeat.

Why it is built this way:
- The lease of every held run is renewed by a heartbeat thread (its own SQLite
  connection), so a long run keeps its claim while a killed worker's claim expires and
  goes back to the queue.
- Results are written with `Store.complete`, fenced on (run, attempt, worker): if this
  worker lost its lease, its late result is dropped, never stored twice.
- An engine exception fails that run with a readable error; the worker goes on.
- SIGTERM (or SIGINT) stops taking work; the current run may finish within
  `shutdown_grace_seconds`, after which it is released back to the queue. A second
  signal releases at once.
"""

from __future__ import annotations

import ctypes
import logging
import math
import os
import signal
import socket
import threading
import traceback
import uuid
from typing import Any

from slosh.settings import Settings
from slosh.store import Claim, Store
from slosh.store.blobs import encode

log = logging.getLogger("slosh.worker")


class Shutdown(BaseException):
    """Raised inside a simulation when the shutdown grace period is over."""


def _finite(value: Any) -> Any:
    """JSON-safe summary: NaN and infinities become null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if hasattr(value, "item") and callable(value.item):
        return _finite(value.item())
    return value


def _die_with_parent(parent_pid: int) -> None:
    """Linux: get SIGTERM when the supervising process dies (even by SIGKILL)."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass
    if os.getppid() != parent_pid:
        os.kill(os.getpid(), signal.SIGTERM)


class Worker:
    """The claim/simulate/store loop of one process."""

    def __init__(
        self, settings: Settings, worker_id: str | None = None, parent_pid: int | None = None
    ) -> None:
        self.settings = settings
        self.id = worker_id or f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self.parent_pid = parent_pid
        self.store = Store(settings.db)
        self.stopping = threading.Event()
        self._held: dict[int, int] = {}
        self._lock = threading.Lock()
        self._simulating = False
        self._release_now = False

    # ----- signals ----------------------------------------------------------------------

    def _on_term(self, signum: int, frame: object) -> None:
        if self.stopping.is_set() or self.settings.shutdown_grace_seconds <= 0:
            self._release_now = True
            if self._simulating:
                raise Shutdown()
            return
        log.info(
            "worker %s: signal %s, finishing the current run (grace %.0f s)",
            self.id,
            signum,
            self.settings.shutdown_grace_seconds,
        )
        self.stopping.set()
        if self._simulating:
            signal.setitimer(signal.ITIMER_REAL, self.settings.shutdown_grace_seconds)

    def _on_alarm(self, signum: int, frame: object) -> None:
        self._release_now = True
        if self._simulating:
            raise Shutdown()

    def install_signals(self) -> None:
        signal.signal(signal.SIGTERM, self._on_term)
        signal.signal(signal.SIGINT, self._on_term)
        signal.signal(signal.SIGALRM, self._on_alarm)

    # ----- heartbeats -------------------------------------------------------------------

    def _heartbeat_loop(self, done: threading.Event) -> None:
        while not done.wait(self.settings.heartbeat_seconds):
            with self._lock:
                held = list(self._held.items())
            try:
                lost = self.store.heartbeat(self.id, held, lease_seconds=self.settings.lease_seconds)
            except Exception:
                log.exception("worker %s: heartbeat failed", self.id)
                continue
            for run_seq in lost:
                log.warning(
                    "worker %s: lost the lease of run #%s; its result will be dropped", self.id, run_seq
                )

    # ----- the loop ---------------------------------------------------------------------

    def run(self) -> int:
        """Work until told to stop; returns the exit status."""
        if self.parent_pid is not None:
            _die_with_parent(self.parent_pid)
        self.store.register_worker(self.id, os.getpid(), socket.gethostname())
        done = threading.Event()
        beat = threading.Thread(target=self._heartbeat_loop, args=(done,), name="heartbeat", daemon=True)
        beat.start()
        log.info("worker %s started on %s", self.id, self.settings.db)
        try:
            while not self.stopping.is_set():
                if self.parent_pid is not None and os.getppid() != self.parent_pid:
                    log.warning("worker %s: supervisor is gone, stopping", self.id)
                    break
                claims = self.store.claim(
                    self.id,
                    batch=self.settings.claim_batch,
                    lease_seconds=self.settings.lease_seconds,
                    max_attempts=self.settings.max_attempts,
                )
                if not claims:
                    self.stopping.wait(self.settings.poll_seconds)
                    continue
                for n, claim in enumerate(claims):
                    if self.stopping.is_set() and n > 0:
                        for rest in claims[n:]:
                            self.store.release(rest, self.id)
                        break
                    self.process(claim)
        finally:
            done.set()
            self.store.unregister_worker(self.id)
            log.info("worker %s stopped", self.id)
        return 0

    def process(self, claim: Claim) -> None:
        """Simulate one claimed run and store its result (or error, or release it)."""
        from slosh.engine import simulate
        from slosh.scenario import Scenario

        with self._lock:
            self._held[claim.run_seq] = claim.attempt
        try:
            try:
                self._simulating = True
                if self._release_now:
                    raise Shutdown()
                scenario = Scenario.model_validate(claim.scenario)
                result = simulate(scenario, history=claim.store_history, engine=claim.engine)
            finally:
                self._simulating = False
                signal.setitimer(signal.ITIMER_REAL, 0)
        except Shutdown:
            log.info("worker %s: releasing run %s (attempt %s)", self.id, claim.run_id, claim.attempt)
            self.store.release(claim, self.id)
            self.stopping.set()
            return
        except Exception as error:
            message = f"{type(error).__name__}: {error}"
            log.warning(
                "worker %s: run %s failed: %s\n%s", self.id, claim.run_id, message, traceback.format_exc()
            )
            self.store.fail(claim, self.id, message)
            return
        finally:
            with self._lock:
                self._held.pop(claim.run_seq, None)
        blob = None
        if result.history is not None:
            h = result.history
            blob = encode(h.t, h.channels, h.units, h.events)
        if not self.store.complete(claim, self.id, _finite(result.summary), blob):
            log.warning(
                "worker %s: run %s attempt %s was taken over; result dropped",
                self.id,
                claim.run_id,
                claim.attempt,
            )


def main(argv: list[str] | None = None) -> int:
    """`python -m slosh.worker [--parent-pid PID]`: one worker process."""
    import argparse

    parser = argparse.ArgumentParser(prog="slosh.worker")
    parser.add_argument("--parent-pid", type=int, default=None)
    args = parser.parse_args(argv)
    settings = Settings()
    logging.basicConfig(
        level=settings.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    worker = Worker(settings, parent_pid=args.parent_pid)
    worker.install_signals()
    return worker.run()
