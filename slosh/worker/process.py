"""One worker process: claim a run, simulate it, store the result, repeat.

Why it is built this way:
- The lease of every held run is renewed by a heartbeat thread (its own SQLite
  connection), so a long run keeps its claim while a killed worker's claim expires and
  goes back to the queue.
- Runs are claimed in batches (`SLOSH_CLAIM_BATCH`) and their results written together
  with `Store.complete_many`, one transaction per batch (or per `SLOSH_FLUSH_SECONDS`
  for slow runs), each fenced on (run, attempt, worker): if this worker lost a lease,
  that late result is dropped, never stored twice. Every claimed run is heartbeated
  until its result is stored.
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
import time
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
        self._pending: list[tuple[Claim, dict, bytes | None]] = []
        self._pending_since = 0.0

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
        from slosh.engine import warm_up

        warm_up()  # compile (or load from cache) before taking work: never inside a run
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
                with self._lock:  # every claimed run is heartbeated until its result is stored
                    self._held.update((c.run_seq, c.attempt) for c in claims)
                self.process_batch(claims)
        finally:
            self.flush()
            done.set()
            self.store.unregister_worker(self.id)
            log.info("worker %s stopped", self.id)
        return 0

    def process_batch(self, claims: list[Claim]) -> None:
        """Run a batch of claims; results are written together (one transaction per flush)."""
        for n, claim in enumerate(claims):
            if self.stopping.is_set():
                for rest in claims[n:]:
                    self._let_go(claim=rest, release=True)
                break
            outcome = self.process(claim)
            if outcome is not None:
                if not self._pending:
                    self._pending_since = time.monotonic()
                self._pending.append((claim, *outcome))
            if time.monotonic() - self._pending_since > self.settings.flush_seconds:
                self.flush()
        self.flush()

    def flush(self) -> None:
        """Store the buffered results in one transaction, fenced run by run."""
        if not self._pending:
            return
        pending, self._pending = self._pending, []
        stored = self.store.complete_many(pending, self.id)
        for (claim, _summary, _blob), ok in zip(pending, stored, strict=True):
            self._let_go(claim)
            if not ok:
                log.warning(
                    "worker %s: run %s attempt %s was taken over; result dropped",
                    self.id,
                    claim.run_id,
                    claim.attempt,
                )

    def _let_go(self, claim: Claim, release: bool = False) -> None:
        with self._lock:
            self._held.pop(claim.run_seq, None)
        if release:
            log.info("worker %s: releasing run %s (attempt %s)", self.id, claim.run_id, claim.attempt)
            self.store.release(claim, self.id)

    def process(self, claim: Claim) -> tuple[dict, bytes | None] | None:
        """Simulate one claimed run: (summary, history blob), or None if it failed or was released."""
        from slosh.engine import simulate
        from slosh.scenario import Scenario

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
            self._let_go(claim, release=True)
            self.stopping.set()
            return None
        except Exception as error:
            message = f"{type(error).__name__}: {error}"
            log.warning(
                "worker %s: run %s failed: %s\n%s", self.id, claim.run_id, message, traceback.format_exc()
            )
            self.store.fail(claim, self.id, message)
            self._let_go(claim)
            return None
        blob = None
        if result.history is not None:
            h = result.history
            blob = encode(h.t, h.channels, h.units, h.events)
        return _finite(result.summary), blob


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
