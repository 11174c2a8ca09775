"""One worker process: claim a batch of runs, compute them one by one, store the results.

Why it is built this way:
- The engine computes in a thread of its own (the fast engine releases the GIL), so
  that the process stays responsive while a run computes: the main thread handles
  signals and watches the run's limits, the heartbeat thread renews the leases. A run
  that lasts many leases keeps its claim.
- Every run has limits (`Limits`): a compute budget (SLOSH_RUN_TIMEOUT_SECONDS) and the
  scenario's own `solver.max_steps`. A run past either is stopped (the engine's
  `Interrupt`) and fails with `terminated_by: "budget"` and an error naming the limit;
  it does not go back to the queue.
- A run that is cancelled, deleted or taken over while it computes is stopped within
  about a second: the heartbeat thread checks every `_CHECK_SECONDS` whether this worker
  still holds its runs (a read) and interrupts the one computing if not.
- A compute thread that does not stop within STOP_GRACE_SECONDS of its interrupt is
  wedged (the engines read the interrupt at every step attempt, so this is an engine
  bug): a thread cannot be killed, so the process fails a run past its budget as
  "budget", gives its other claims back, and exits (EXIT_WEDGED); the supervisor starts
  a fresh worker. Nothing accepted can hold a worker for good.
- Each heartbeat says what the worker is doing (`activity`: warming, idle, computing the
  run for so many CPU seconds, over budget), which /v1/health shows.
- Only the run being computed is marked `executing` in the store (`Store.begin`), so if
  this process dies (a poison run, kill -9), that run alone is charged an attempt; the
  rest of its batch goes back to the queue as it was. `started_at` is when the
  computation began.
- Results are written together (`Store.complete_many`, one transaction per batch or per
  `SLOSH_FLUSH_SECONDS` for slow runs), each fenced on (run, attempt, worker): a late
  result of a run this worker lost is dropped, never stored twice.
- After each write of results or of a failure, the stop rules of those runs' sweeps are
  checked (`apply_stop_rules`; one read when there is nothing to check): a sweep whose
  index-ordered prefix meets its `stop_when` stops there, and the runs it no longer
  needs are cancelled, this worker's included (it sees them go as it sees a cancel).
- An engine exception fails that run with a readable error; the worker goes on.
- SIGTERM (or SIGINT) stops taking work; the current run may finish within
  `shutdown_grace_seconds`, after which it is stopped and released back to the queue;
  a second signal, or the supervisor's death (Linux: PR_SET_PDEATHSIG; elsewhere: the
  parent pid is watched), releases at once.
- An idle worker polls with a read (`Store.has_work`), not a write transaction.

What the local worker and the Dask executor (slosh.executors.dask) share lives here:
`compute` (one claim -> `Outcome`: the engine, the result encoding), `_ThreadClock` and
`charge_budget` (the compute budget), and `LeaseHolder`, the claims' side of the store:
heartbeats and the 0.5-s check of the held runs, the fenced writes (`complete_many`,
`fail`, `release`), the buffer of results and its flushes, the stop rules, the signals.
A `Worker` computes its claims here, one at a time; the executor sends them to Dask.
"""

from __future__ import annotations

import concurrent.futures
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
from dataclasses import dataclass
from typing import Any

from slosh.provenance import run_provenance
from slosh.settings import Settings
from slosh.store import Claim, Store
from slosh.store.blobs import encode
from slosh.store.schema import BUDGET, NUMERICAL
from slosh.sweeps.history import reduce_history
from slosh.sweeps.stopping import Counts, StopRule, first_stop

log = logging.getLogger("slosh.worker")
# How often a worker checks the pending stop rules of every sweep (Worker._sweep_stop_rules).
STOP_SWEEP_SECONDS = 5.0

# The signal the kernel sends this process when its supervisor dies (_die_with_parent).
PARENT_DEATH_SIGNAL = signal.SIGUSR1

# How often the heartbeat thread checks that the held runs are still this worker's (a
# read; the leases themselves are renewed every heartbeat_seconds): the bound on how
# long a cancelled or deleted run keeps computing.
_CHECK_SECONDS = 0.5
# How often the main thread looks at the computing run's limits (it wakes at once when
# the run ends).
_WATCH_SECONDS = 0.1
# Why this process interrupts a computing run (the engine's Interrupt reason); a lost
# run's reason is the store's ("cancelled", "deleted", "taken over").
TIMEOUT, SHUTDOWN = "compute budget", "shutdown"
# How long a computing run may take to stop once interrupted while the engine integrates
# (`Interrupt.running`). Both engines read the interrupt before every step and every retry
# of one, so a run stops within milliseconds; a compute thread still integrating past this
# is wedged (an engine bug): the process records the run's failure, hands its other runs
# back and exits, and its supervisor replaces it. Outside the integration (validation, the
# summary, encoding a large history: seconds for a million samples) it is not counted.
STOP_GRACE_SECONDS = 1.5
# The exit status of a process that gave up on a wedged compute thread.
EXIT_WEDGED = 75
# What a worker is doing, as /v1/health shows it (the workers table's `state`).
WARMING, IDLE, COMPUTING, OVER_BUDGET = "warming", "idle", "computing", "over budget"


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


def _die_with_parent() -> None:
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


@dataclass
class Outcome:
    """What computing one claim gave: a result to store, a failure to record, or neither."""

    summary: dict | None = None
    blob: bytes | None = None
    error: str | None = None
    terminated_by: str | None = None
    interrupted: str | None = None  # the Interrupt's reason, if the run was stopped


def compute(claim: Claim, interrupt: Any) -> Outcome:
    """Validate and simulate one claimed run; runs in the compute thread.

    Every way a run can end becomes an Outcome; only a bug of this function raises.
    """
    from slosh.engine import NumericalError, RunInterruptedError, StepLimitError, simulate
    from slosh.scenario import Scenario

    try:
        scenario = Scenario.model_validate(claim.scenario)
        result = simulate(scenario, history=claim.store_history, engine=claim.engine, interrupt=interrupt)
    except RunInterruptedError as stopped:
        return Outcome(error=str(stopped), interrupted=stopped.reason)
    except StepLimitError as over:
        return Outcome(error=f"budget: {over}", terminated_by=BUDGET)
    except NumericalError as error:
        return Outcome(error=str(error), terminated_by=NUMERICAL)
    except Exception as error:
        message = f"{type(error).__name__}: {error}"
        log.warning("run %s failed: %s\n%s", claim.run_id, message, traceback.format_exc())
        return Outcome(error=message)
    blob = None
    if result.history is not None and claim.history is not None:  # what the sweep stores of it
        h = result.history
        blob = encode(*reduce_history(h.t, h.channels, h.units, h.events, claim.history))
    summary = _finite(result.summary)
    summary["provenance"] = run_provenance(claim.engine, summary.get("rtol"), scenario.solver.max_step)
    return Outcome(summary=summary, blob=blob)


def charge_budget(outcome: Outcome, run_timeout_seconds: float) -> Outcome:
    """A run stopped for its compute budget (the TIMEOUT interrupt) fails with terminated_by
    "budget" and an error naming SLOSH_RUN_TIMEOUT_SECONDS; any other outcome is unchanged."""
    if outcome.interrupted == TIMEOUT:
        outcome.error = (
            f"budget: the run computed for more than SLOSH_RUN_TIMEOUT_SECONDS ="
            f" {run_timeout_seconds:g} s and was stopped ({outcome.error})"
        )
        outcome.terminated_by = BUDGET
    return outcome


class _ThreadClock:
    """The CPU time of the thread a function runs in, readable from another thread.

    The compute budget counts the run's own computation, not the time it waited for a
    core: a run near its budget then fails or not whatever the load and the number of
    workers. Where a thread's CPU clock cannot be read, it falls back to elapsed time.
    """

    def __init__(self) -> None:
        self._clock: int | None = None
        self._start = time.monotonic()

    def run(self, function: Any, *args: Any) -> Any:
        try:
            self._clock = time.pthread_getcpuclockid(threading.get_ident())
            self._start = time.clock_gettime(self._clock)
        except (AttributeError, OSError):
            self._clock = None
        return function(*args)

    def seconds(self) -> float:
        if self._clock is None:
            return time.monotonic() - self._start
        return time.clock_gettime(self._clock) - self._start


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
        if self._warming:  # nothing claimed yet: leave now rather than after the compilation
            raise SystemExit(0)
        self._signals.append(time.monotonic())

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


class Worker(LeaseHolder):
    """The claim/compute/store loop of one process."""

    def __init__(
        self, settings: Settings, worker_id: str | None = None, parent_pid: int | None = None
    ) -> None:
        super().__init__(settings, worker_id, parent_pid)
        self._computing: tuple[Claim, Any, _ThreadClock] | None = None  # (claim, its Interrupt, clock)
        self._pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="compute")

    def activity(self) -> tuple[str, str | None, float | None]:
        with self._lock:
            computing = self._computing
        if computing is None:
            return super().activity()
        claim, interrupt, clock = computing
        state = OVER_BUDGET if interrupt.reason == TIMEOUT else COMPUTING
        return state, claim.run_id, clock.seconds()

    def _stop_computing(self, claim: Claim, why: str) -> None:
        with self._lock:
            computing = self._computing
        if computing is not None and computing[0] is claim:
            computing[1].request(why)

    # ----- the loop ---------------------------------------------------------------------

    def run(self) -> int:
        """Work until told to stop; returns the exit status."""
        if self.parent_pid is not None:
            _die_with_parent()
            if self._parent_gone():
                return 0
        from slosh.engine import warm_up

        self._warming = True
        # seen as "warming" in /v1/health (its heartbeats say so) while the engine compiles
        self.store.register_worker(self.id, os.getpid(), socket.gethostname(), state=WARMING)
        done = threading.Event()
        beat = threading.Thread(target=self._heartbeat_loop, args=(done,), name="heartbeat", daemon=True)
        beat.start()
        log.info("worker %s: readying the fast engine (minutes of compile unless cached)", self.id)
        try:
            seconds = warm_up()  # compile (or load from cache) before taking work: never inside a run
        except BaseException:
            done.set()
            self.store.unregister_worker(self.id)
            raise
        self._warming = False
        self.store.register_worker(self.id, os.getpid(), socket.gethostname(), state=IDLE)
        log.info("worker %s started on %s (engine ready in %.1f s)", self.id, self.settings.db, seconds)
        try:
            while not self.stopping:
                if self._parent_gone():
                    log.warning("worker %s: supervisor is gone, stopping", self.id)
                    break
                self._sweep_stop_rules()
                if not self.store.has_work():
                    time.sleep(self.settings.poll_seconds)  # a stop is seen within one poll
                    continue
                claims = self.store.claim(
                    self.id,
                    batch=self.settings.claim_batch,
                    lease_seconds=self.settings.lease_seconds,
                    max_attempts=self.settings.max_attempts,
                )
                self._hold(claims)
                self.process_batch(claims)
        finally:
            log.info("worker %s: stopping", self.id)
            self.flush()
            self._let_go_of_all()  # claimed, never settled (an error between claim and store)
            done.set()
            self._pool.shutdown(wait=False, cancel_futures=True)
            self.store.unregister_worker(self.id)
            log.info("worker %s stopped", self.id)
        return 0

    def process_batch(self, claims: list[Claim]) -> None:
        """Compute a batch of claims in order; results are written together (one transaction per flush)."""
        previous: Claim | None = None
        for n, claim in enumerate(claims):
            if self.stopping:
                for rest in claims[n:]:
                    self._let_go(rest, release=True)
                break
            if not self._holds(claim) or not self.store.begin(claim, self.id, previous):
                self._let_go(claim)  # cancelled, deleted or taken over before it began
                continue
            previous = claim
            self._settle(claim, self.process(claim))
            if self._flush_due():
                self.flush()
        self.flush()

    def process(self, claim: Claim) -> Outcome:
        """Compute one begun claim in the compute thread, watching its limits meanwhile."""
        from slosh.engine import Interrupt

        interrupt = Interrupt()
        clock = _ThreadClock()
        with self._lock:
            self._computing = (claim, interrupt, clock)
        stop_seen: float | None = None  # when this loop first saw the interrupt requested
        try:
            future = self._pool.submit(clock.run, compute, claim, interrupt)
            while True:
                try:
                    outcome = future.result(timeout=_WATCH_SECONDS)
                    break
                except concurrent.futures.TimeoutError:
                    pass
                self._watch(interrupt, clock)
                if interrupt.requested and interrupt.running:  # asked to stop, still integrating
                    stop_seen = time.monotonic() if stop_seen is None else stop_seen
                    if time.monotonic() - stop_seen > STOP_GRACE_SECONDS:
                        self._give_up_wedged(claim, interrupt, clock)
                else:  # not asked, or out of the engine (its summary, its history): not wedged
                    stop_seen = None
                if self._flush_due():
                    self.flush()  # the results before this long run do not wait for its end
        finally:
            with self._lock:
                self._computing = None
        return charge_budget(outcome, self.settings.run_timeout_seconds)

    def _give_up_wedged(self, claim: Claim, interrupt: Any, clock: _ThreadClock) -> None:
        """The compute thread did not stop within STOP_GRACE_SECONDS of its interrupt: a
        thread cannot be killed, so this process settles what it holds and exits
        (EXIT_WEDGED); its supervisor starts a fresh one. A run past its budget fails as
        "budget" (its attempt charged); a run stopped for a shutdown goes back to the queue;
        a lost run (cancelled, deleted, taken over) is not ours to write."""
        why = interrupt.reason
        log.error(
            "worker %s: run %s did not stop within %g s of its interrupt (%s) after %.1f compute"
            " seconds; this process exits and is replaced", self.id, claim.run_id, STOP_GRACE_SECONDS,
            why, clock.seconds(),
        )  # fmt: skip
        try:
            self.flush()
            if why == TIMEOUT and self._holds(claim):
                error = (
                    f"budget: the run computed for more than SLOSH_RUN_TIMEOUT_SECONDS ="
                    f" {self.settings.run_timeout_seconds:g} s and did not stop within"
                    f" {STOP_GRACE_SECONDS:g} s of being interrupted; its worker process was replaced"
                )
                if self.store.fail(claim, self.id, error, terminated_by=BUDGET):
                    self._check_stops([claim.run_seq])
                self._let_go(claim)
            self._let_go_of_all()  # the shutdown's run and the rest of the batch back to the queue
            self.store.unregister_worker(self.id)
        finally:
            logging.shutdown()
            os._exit(EXIT_WEDGED)

    def _watch(self, interrupt: Any, clock: _ThreadClock) -> None:
        """The computing run's limits: compute budget, shutdown deadline, the supervisor's life."""
        now = time.monotonic()
        if clock.seconds() > self.settings.run_timeout_seconds:
            interrupt.request(TIMEOUT)
        if self._parent_gone():
            self._stop_now()
        release_at = self._release_at()
        if release_at is not None and now >= release_at:
            interrupt.request(SHUTDOWN)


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


def main(argv: list[str] | None = None) -> int:
    """`python -m slosh.worker [--parent-pid PID]`: one worker process."""
    return run_process(Worker, "slosh.worker", argv)
