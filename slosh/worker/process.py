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

What the local worker and the Dask executor (slosh.executors.dask) share lives below both,
in slosh.execution: `compute` (one claim -> `Outcome`: the engine, the result encoding),
`ThreadClock` and `charge_budget` (the compute budget), and `LeaseHolder`, the claims' side
of the store: heartbeats and the 0.5-s check of the held runs, the fenced writes
(`complete_many`, `fail`, `release`), the buffer of results and its flushes, the stop
rules, the signals. A `Worker` computes its claims here, one at a time; the executor sends
them to Dask.
"""

from __future__ import annotations

import concurrent.futures
import logging
import os
import socket
import threading
import time
from typing import Any

from slosh.execution import compute as computing
from slosh.execution.compute import (
    EXIT_WEDGED,
    SHUTDOWN,
    STOP_GRACE_SECONDS,
    TIMEOUT,
    Outcome,
    ThreadClock,
    charge_budget,
)
from slosh.execution.leases import (
    COMPUTING,
    IDLE,
    OVER_BUDGET,
    WARMING,
    LeaseHolder,
    die_with_parent,
    run_process,
)
from slosh.settings import Settings
from slosh.store import Claim
from slosh.store.schema import BUDGET

log = logging.getLogger("slosh.worker")

# How often the main thread looks at the computing run's limits (it wakes at once when
# the run ends).
_WATCH_SECONDS = 0.1


class Worker(LeaseHolder):
    """The claim/compute/store loop of one process."""

    def __init__(
        self, settings: Settings, worker_id: str | None = None, parent_pid: int | None = None
    ) -> None:
        super().__init__(settings, worker_id, parent_pid)
        self._computing: tuple[Claim, Any, ThreadClock] | None = None  # (claim, its Interrupt, clock)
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
            die_with_parent()
            if self._parent_gone():
                return 0
        from slosh.engine import warm_up

        self._warming = True  # from here a signal exits at once (SystemExit): unregister on the way
        done = threading.Event()
        try:
            # seen as "warming" in /v1/health (its heartbeats say so) while the engine compiles
            self.store.register_worker(self.id, os.getpid(), socket.gethostname(), state=WARMING)
            beat = threading.Thread(target=self._heartbeat_loop, args=(done,), name="heartbeat", daemon=True)
            beat.start()
            log.info("worker %s: readying the fast engine (minutes of compile unless cached)", self.id)
            seconds = warm_up()  # compile (or load from cache) before taking work: never inside a run
            self._warming = False
        except BaseException:
            done.set()
            self.store.unregister_worker(self.id)
            raise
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
        clock = ThreadClock()
        with self._lock:
            self._computing = (claim, interrupt, clock)
        stop_seen: float | None = None  # when this loop first saw the interrupt requested
        try:
            # computing.compute is read at each call: one patch point for local and Dask workers
            future = self._pool.submit(clock.run, computing.compute, claim, interrupt)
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

    def _give_up_wedged(self, claim: Claim, interrupt: Any, clock: ThreadClock) -> None:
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

    def _watch(self, interrupt: Any, clock: ThreadClock) -> None:
        """The computing run's limits: compute budget, shutdown deadline, the supervisor's life."""
        now = time.monotonic()
        if clock.seconds() > self.settings.run_timeout_seconds:
            interrupt.request(TIMEOUT)
        if self._parent_gone():
            self._stop_now()
        release_at = self._release_at()
        if release_at is not None and now >= release_at:
            interrupt.request(SHUTDOWN)


def main(argv: list[str] | None = None) -> int:
    """`python -m slosh.worker [--parent-pid PID]`: one worker process."""
    return run_process(Worker, "slosh.worker", argv)
