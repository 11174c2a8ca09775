"""The store's side of the runs one process holds, shared by a local worker (slosh.worker)
and the Dask executor (slosh.executors.dask): claims under leases, heartbeats, fenced
results and failures, the stop rules, the stop signals (`LeaseHolder`); and the process
around it (`run_process`). docs/service.md says what each guarantees.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import socket
import threading
import time
import uuid

from slosh.settings import Settings
from slosh.store import Claim, Store
from slosh.sweeps.stopping import Counts, StopRule, first_stop

from .compute import SHUTDOWN, TIMEOUT, Outcome

log = logging.getLogger("slosh.worker")

# How often a worker checks the pending stop rules of every sweep (Worker._sweep_stop_rules).
STOP_SWEEP_SECONDS = 5.0

# The signal the kernel sends this process when its supervisor dies (die_with_parent).
PARENT_DEATH_SIGNAL = signal.SIGUSR1

# How often the heartbeat thread checks that the held runs are still this worker's (a
# read; the leases themselves are renewed every heartbeat_seconds): the bound on how
# long a cancelled or deleted run keeps computing.
_CHECK_SECONDS = 0.5
# What a worker is doing, as /v1/health shows it (the workers table's `state`).
WARMING, IDLE, COMPUTING, OVER_BUDGET = "warming", "idle", "computing", "over budget"


def die_with_parent() -> None:
    """Linux: get PARENT_DEATH_SIGNAL when the supervising process dies (even by SIGKILL).

    The kernel sends it when the *thread* that started this process exits, which in
    `slosh serve` (a supervisor thread) happens at an orderly shutdown too, while the
    parent lives on: so it is not SIGTERM (that would count as a second SIGTERM and skip
    the grace), and its handler acts only if the parent is really gone.
    """
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, PARENT_DEATH_SIGNAL)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def apply_stop_rules(store: Store, run_seqs: list[int] | None) -> dict[int, int]:
    """Check the stop rules of the sweeps of these (just stored) runs, or of every sweep
    with None, over the prefix lengths not checked yet (slosh.sweeps.stopping), and stop
    the sweeps that meet theirs.

    Returns {sweep seq: stopped_at} of the sweeps stopped now. Several workers may check
    the same sweep at once: each finds the same first length (it depends on runs 0..n-1
    only, all finished), the stop is written once and the last length checked only grows.
    """
    stopped = {}
    for sweep in store.stop_pending(run_seqs):
        rule = StopRule.from_dict(sweep["rule"])
        lengths = rule.lengths(sweep["checked"], sweep["finished"], sweep["total"])
        if not lengths:
            continue
        before, rows = store.stop_prefix(sweep["seq"], sweep["checked"], lengths[-1], rule.step)
        cells = [Counts(*cell) for cell in before]
        n, checked = first_stop(rule, rows, checked=sweep["checked"], before=cells)
        if n is None:
            store.record_stop_checked(sweep["seq"], checked)
        elif store.stop_sweep(sweep["seq"], n):
            stopped[sweep["seq"]] = n
    return stopped


class LeaseHolder:
    """The store's side of the runs one process holds: claims under leases, heartbeats,
    fenced results and failures, stop rules, stop signals.

    A subclass computes the claims and says how to stop a computing run it has lost
    (`_stop_computing`); a claim is in `_held` from its claim until it is let go
    (`_let_go`: stored, failed, released or lost).
    """

    def __init__(
        self, settings: Settings, worker_id: str | None = None, parent_pid: int | None = None
    ) -> None:
        self.settings = settings
        self.id = worker_id or f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self.parent_pid = parent_pid
        self.store = Store(settings.db)
        # The times of the stop signals, appended by the signal handler and read by the main
        # thread. A handler does nothing but this append (atomic): one that takes a lock
        # (threading.Event.set does) deadlocks when a second signal arrives while the first
        # holds it, and one that reads and then writes state can be interrupted between the
        # two by the next signal's handler, which runs nested inside it.
        self._signals: list[float] = []
        self._held: dict[int, Claim] = {}  # run_seq -> claim, every claim until it is let go
        self._lock = threading.Lock()
        self._pending: list[tuple[Claim, dict, bytes | None]] = []
        self._pending_since = 0.0
        self._last_stop_sweep = 0.0  # when _sweep_stop_rules last ran (monotonic)
        self._warming = False  # nothing claimed yet (compiling, connecting): a signal exits at once

    # ----- signals and the supervisor ---------------------------------------------------

    def _parent_gone(self) -> bool:
        return self.parent_pid is not None and os.getppid() != self.parent_pid

    def _on_term(self, signum: int, frame: object) -> None:
        # Recorded first, also while warming: a signal that lands while numba loads its cache
        # runs this handler inside one of llvmlite's ctypes callbacks, which swallows the
        # SystemExit below ("Exception ignored"); the record still stops the loop before it
        # claims anything, where the worker would otherwise wait for its supervisor's SIGKILL.
        self._signals.append(time.monotonic())
        if self._warming:  # nothing claimed yet: leave now rather than after the compilation
            raise SystemExit(0)

    def _stop_now(self) -> None:
        """As a second signal does: release the current run at once."""
        self._signals.extend((time.monotonic(), time.monotonic()))

    @property
    def stopping(self) -> bool:
        """A stop was asked for: take no more work."""
        return bool(self._signals)

    def _release_at(self) -> float | None:
        """When the current run is stopped and released: the first signal's time plus the
        grace, the second signal's time, or None while no stop was asked for."""
        signals = list(self._signals)
        if not signals:
            return None
        if len(signals) > 1:
            return signals[1]
        if self.settings.shutdown_grace_seconds <= 0 or self._parent_gone():
            return signals[0]
        return signals[0] + self.settings.shutdown_grace_seconds

    def install_signals(self) -> None:
        signal.signal(signal.SIGTERM, self._on_term)
        signal.signal(signal.SIGINT, self._on_term)
        signal.signal(PARENT_DEATH_SIGNAL, self._on_parent_death)

    def _on_parent_death(self, signum: int, frame: object) -> None:
        if self._parent_gone():  # else the thread that started us ended, not the parent
            self._on_term(signum, frame)

    # ----- heartbeats -------------------------------------------------------------------

    def _heartbeat_loop(self, done: threading.Event) -> None:
        """Renew the leases every heartbeat_seconds; check every _CHECK_SECONDS that they are ours."""
        last_beat = time.monotonic()
        while not done.wait(min(_CHECK_SECONDS, self.settings.heartbeat_seconds)):
            with self._lock:
                held = [(seq, claim.attempt) for seq, claim in self._held.items()]
            try:
                if time.monotonic() - last_beat >= self.settings.heartbeat_seconds:
                    last_beat = time.monotonic()
                    lost = self.store.heartbeat(
                        self.id, held, lease_seconds=self.settings.lease_seconds, activity=self.activity()
                    )
                elif held:
                    lost = self.store.lost_runs(self.id, held)
                else:
                    continue
            except Exception:
                log.exception("worker %s: heartbeat failed", self.id)
                continue
            attempts = dict(held)
            for run_seq, why in lost.items():
                self._lose(run_seq, attempts[run_seq], why)

    def _lose(self, run_seq: int, attempt: int, why: str) -> None:
        """A held (run, attempt) is no longer ours: forget it, and stop computing it if it
        computes. A newer claim of the same run (this worker took it back meanwhile) is kept."""
        with self._lock:
            claim = self._held.get(run_seq)
            if claim is None or claim.attempt != attempt:
                return
            del self._held[run_seq]
        level = logging.WARNING if why == "taken over" else logging.INFO
        log.log(level, "worker %s: run #%s was %s; it will not be stored", self.id, run_seq, why)
        self._stop_computing(claim, why)

    def _stop_computing(self, claim: Claim, why: str) -> None:
        """Stop the computation of a claim this process has just lost, if it computes."""
        raise NotImplementedError

    def activity(self) -> tuple[str, str | None, float | None]:
        """(state, run id, compute seconds) for /v1/health, sent with each heartbeat."""
        if self._warming:
            return WARMING, None, None
        with self._lock:
            busy = bool(self._held)
        return (COMPUTING if busy else IDLE), None, None

    def _holds(self, claim: Claim) -> bool:
        with self._lock:
            return self._held.get(claim.run_seq) is claim

    def _hold(self, claims: list[Claim]) -> None:
        with self._lock:  # every claimed run is heartbeated until it is let go
            self._held.update((c.run_seq, c) for c in claims)

    # ----- results, failures, releases ------------------------------------------------

    def _settle(self, claim: Claim, outcome: Outcome) -> None:
        """Buffer a result, record a failure, release (shutdown), or forget the claim (lost)."""
        if outcome.summary is not None:
            if not self._pending:
                self._pending_since = time.monotonic()
            self._pending.append((claim, outcome.summary, outcome.blob))
        elif outcome.interrupted == SHUTDOWN:
            self._let_go(claim, release=True)
        elif outcome.interrupted not in (None, TIMEOUT):
            self._let_go(claim)  # cancelled, deleted or taken over while it computed: not ours
        elif outcome.error is not None:
            if self.store.fail(claim, self.id, outcome.error, terminated_by=outcome.terminated_by):
                self._check_stops([claim.run_seq])
            self._let_go(claim)
        else:
            self._let_go(claim)

    def _flush_due(self) -> bool:
        """Whether the oldest buffered result has waited SLOSH_FLUSH_SECONDS."""
        return bool(self._pending) and time.monotonic() - self._pending_since > self.settings.flush_seconds

    def flush(self) -> None:
        """Store the buffered results in one transaction, fenced run by run."""
        if not self._pending:
            return
        pending, self._pending = self._pending, []
        stored = self.store.complete_many(pending, self.id)
        for (claim, _summary, _blob), ok in zip(pending, stored, strict=True):
            self._let_go(claim)
            if not ok:
                log.info("worker %s: run %s attempt %s was no longer ours; result dropped", self.id,
                         claim.run_id, claim.attempt)  # fmt: skip
        self._check_stops([claim.run_seq for (claim, _s, _b), ok in zip(pending, stored, strict=True) if ok])

    def _sweep_stop_rules(self) -> None:
        """Every STOP_SWEEP_SECONDS: check every sweep's pending stop rule, so that a rule
        whose last run failed without a worker's write (its lease expired for the last
        time, in a claim), or whose check failed, is still judged. Such a sweep is not
        finished until it is (the store's FINISH_SWEEPS)."""
        now = time.monotonic()
        if now - self._last_stop_sweep >= STOP_SWEEP_SECONDS:
            self._last_stop_sweep = now
            self._check_stops(None)

    def _check_stops(self, run_seqs: list[int] | None) -> None:
        """Apply the stop rules of these stored runs' sweeps (None: of every sweep); a failed
        check is logged and the next one takes it up where the last one left off."""
        if run_seqs is not None and not run_seqs:
            return
        try:
            for sweep_seq, n in apply_stop_rules(self.store, run_seqs).items():
                log.info("worker %s: sweep #%s met its stop rule after %s runs; the rest is cancelled",
                         self.id, sweep_seq, n)  # fmt: skip
        except Exception:
            log.exception("worker %s: checking the stop rules failed", self.id)

    def _let_go(self, claim: Claim, release: bool = False) -> None:
        with self._lock:
            self._held.pop(claim.run_seq, None)
        if release:
            log.info("worker %s: releasing run %s (attempt %s)", self.id, claim.run_id, claim.attempt)
            self.store.release(claim, self.id)

    def _let_go_of_all(self) -> None:
        """Release every claim still held (claimed, never settled: the way out of `run`)."""
        with self._lock:
            left = list(self._held.values())
        for claim in left:
            self._let_go(claim, release=True)


def run_process(holder: type, prog: str, argv: list[str] | None = None) -> int:
    """`python -m PROG [--parent-pid PID]`: one process of a LeaseHolder class (a local
    worker, the Dask executor), with the settings from the environment; its exit status."""
    import argparse

    parser = argparse.ArgumentParser(prog=prog)
    parser.add_argument("--parent-pid", type=int, default=None)
    args = parser.parse_args(argv)
    settings = Settings()
    logging.basicConfig(
        level=settings.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    process = holder(settings, parent_pid=args.parent_pid)
    process.install_signals()
    return process.run()
