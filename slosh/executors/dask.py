"""The Dask executor: one process beside the API that computes the queue's runs on a Dask cluster.

`python -m slosh.executors.dask` (started and supervised by `slosh serve` or `slosh worker`
with SLOSH_EXECUTOR=dask, like the local workers) connects a `distributed.Client` to
SLOSH_DASK_SCHEDULER, claims runs from the SQLite store with the same leases and fencing
as a local worker (it is one worker of the store, registered as such), submits them as
Dask tasks (slosh.executors.remote.run_task: scenario JSON in, summary + compressed
history out), heartbeats their leases while the tasks are in flight, and stores the
results through the same fenced completion (`Store.complete_many`, one transaction per
batch of SLOSH_CLAIM_BATCH results or per SLOSH_FLUSH_SECONDS). The SQLite file never
leaves this machine; the Dask workers need slosh installed, not the database.

The choices, and what they cost:

1. Attempts and `executing`. A local worker marks only the run it computes `executing`
   (`Store.begin`), so its death charges that run alone. Here every run is begun when it
   is submitted (its `started_at` is then; with SLOSH_DASK_IN_FLIGHT tasks per thread,
   point 6, that is about that many runs' time, less one, before it really starts): from
   then on its computation is out of this process's hands. So:
   - a Dask worker killed mid-task costs nothing in the store: the scheduler runs the
     task again on another worker (Dask's own retry of a dead worker's tasks; this
     process keeps heartbeating the lease meanwhile), and the run succeeds at its first
     attempt. A run that kills every worker that computes it (a poison run) is given up
     by the scheduler after `distributed.scheduler.allowed-failures` + 1 deaths (default
     3 + 1): `KilledWorker`, and the run fails alone with that error (Dask counts a death
     against every task its worker held: point 6 keeps that to the ones it computes).
     `retries=` (SLOSH_DASK_RETRIES) bounds the re-runs
     of a task that *raised* (not the engine's errors, which `compute` turns into failed
     runs as locally, but e.g. a worker whose slosh differs: `VersionMismatchError`);
   - this process dying (SIGKILL, OOM) charges an attempt to each run it had in flight,
     when their leases expire (the store's `_requeue_expired`): up to
     SLOSH_DASK_IN_FLIGHT x threads runs, once. A run fails for good only after
     SLOSH_MAX_ATTEMPTS such deaths while it was in flight.
2. Budgets: the task stops itself past SLOSH_RUN_TIMEOUT_SECONDS of compute (a watcher
   thread in the task raising the engine's Interrupt, slosh.executors.remote) and
   `solver.max_steps` is the engine's own; both fail the run with terminated_by
   "budget", worded as locally.
3. Cancel, delete, take-over: the heartbeat thread's 0.5-s check of the held runs sees a
   run go (as a local worker does) and cancels its future; the task, which watches its
   own state in its Dask worker, stops within 0.1 s of the worker hearing of it. A
   result that comes back anyway is dropped by the completion fence.
4. Determinism: the task calls the local worker's `compute` on the same claim; summaries
   and history blobs are bit-identical to the local executor's but for `wall_time` (and,
   on other machines, the `provenance` that describes them).
5. The scheduler going away: its futures are cancelled by the Client (which tries to
   reconnect for _CONNECT_SECONDS) or it stops answering the probe this process sends
   every SLOSH_HEARTBEAT_SECONDS; either way the runs in flight are released at once
   (back on the queue, no attempt charged: the tasks are gone with the scheduler) and the
   Client is recreated, every _RETRY_SECONDS, until a scheduler answers at the address.
   Runs a scheduler never returns at all stay leased to this process only as long as it
   is alive; if it dies too, the leases expire (point 1).
6. Bounded in flight: at most SLOSH_DASK_IN_FLIGHT x (the cluster's threads) tasks, the
   count read from the scheduler with every probe. Runs are claimed SLOSH_CLAIM_BATCH
   (or the room in flight) at a time, one transaction, and wait in a backlog, held but
   not begun, until there is room, as a local worker's claimed batch waits for its turn.
   The rest stays queued in the store, so a cancel reaches a bounded number of tasks, a
   sweep submitted later starts after at most that many runs, and a local
   `slosh worker` on the same database can still take runs. The default, 3, is more
   than twice the threads on purpose: Dask queues such a group of tasks on the
   scheduler ("root-ish" tasks) instead of assigning them all to workers up front, and
   sends a worker only `worker-saturation` x its threads at a time; with
   `distributed.scheduler.worker-saturation` 1.0 a worker then holds only the runs it
   computes, and its death counts (allowed-failures, point 1) against those alone. With
   2 or less, each worker holds waiting runs too, and a death counts against them.

SIGTERM stops taking work, lets the tasks in flight finish within
SLOSH_SHUTDOWN_GRACE_SECONDS (their results are stored), then cancels the rest and
releases their runs; a second signal, or the supervisor's death, releases at once.
"""

from __future__ import annotations

import contextlib
import logging
import os
import queue
import socket
import sys
import threading
import time
import uuid

from distributed import Client, Future, KilledWorker

from slosh.execution.compute import SHUTDOWN, TIMEOUT, Outcome
from slosh.execution.leases import LeaseHolder, die_with_parent, run_process
from slosh.settings import Settings
from slosh.store import Claim

from .remote import PLUGIN_NAME, EngineReady, TaskResult, expected_versions, run_task, task_input, task_key

log = logging.getLogger("slosh.executors.dask")

# How long the Client waits for the scheduler when it connects, and how long it keeps
# trying to reconnect after losing it, before it closes (and this process makes another).
_CONNECT_SECONDS = 5.0
# Between two attempts at a new Client when no scheduler answers.
_RETRY_SECONDS = 1.0
# The longest a probe of the scheduler may take before the scheduler counts as gone.
_PROBE_SECONDS = 10.0
# The most runs claimed in one transaction (a large cluster fills up over a few of them).
_MAX_CLAIM = 256
# How long a finished task's result may take to come back before it is asked for again,
# and how many times it is asked for before its run fails.
_RESULT_SECONDS = 10.0
_RESULT_TRIES = 3


def threads_of(identity: dict) -> int:
    """The cluster's worker threads, from the scheduler's identity."""
    total = identity.get("total_threads")
    if total is None:
        total = sum(w.get("nthreads", 0) for w in identity.get("workers", {}).values())
    return int(total)


def outcome_of(result: TaskResult) -> Outcome:
    """A task's result as the Outcome a local worker's compute would have given."""
    from slosh.store.schema import _load

    outcome = Outcome(
        summary=None if result.summary is None else _load(result.summary),
        blob=result.blob,
        error=result.error,
        terminated_by=result.terminated_by,
        interrupted=result.interrupted,
    )
    if outcome.interrupted not in (None, TIMEOUT):
        # The task saw itself cancelled while this process still holds its run (a
        # scheduler that went away, say): the run goes back to the queue, not charged.
        outcome.interrupted = SHUTDOWN
    return outcome


def error_of(error: BaseException, retries: int) -> str:
    """The error a run fails with when its task did not return."""
    if isinstance(error, KilledWorker):
        return (
            f"gave up after {error.allowed_failures + 1} Dask workers died while computing this run"
            f" (distributed.scheduler.allowed-failures = {error.allowed_failures}); last worker"
            f" {getattr(error.last_worker, 'address', error.last_worker)}"
        )
    again = f" (and {retries} time{'s' if retries != 1 else ''} again: SLOSH_DASK_RETRIES)" if retries else ""
    return f"the Dask task raised{again}: {type(error).__name__}: {error}"


class DaskExecutor(LeaseHolder):
    """Claims runs, computes them on a Dask cluster, stores their results; see the module docstring."""

    def __init__(
        self, settings: Settings, worker_id: str | None = None, parent_pid: int | None = None
    ) -> None:
        worker_id = worker_id or f"dask@{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        super().__init__(settings, worker_id, parent_pid)
        self.address = settings.dask_scheduler or ""
        self.client: Client | None = None
        self.versions = expected_versions()
        self.threads = 0  # the cluster's threads at the last probe (0: no scheduler, or no worker)
        # Claimed, held (their leases renewed), not begun yet: submitted as room frees up,
        # as a local worker computes its claimed batch one run after another.
        self._backlog: list[Claim] = []
        # (run_seq, attempt) -> (its claim, its future), every task in flight
        self._flight: dict[tuple[int, int], tuple[Claim, Future]] = {}
        self._done: queue.Queue[Future] = queue.Queue()  # futures that finished, by their callback
        self._keys: dict[str, tuple[int, int]] = {}  # task key -> (run_seq, attempt)
        self._fetches: dict[str, int] = {}  # task key -> failed fetches of its result
        self._scheduler_id: str | None = None
        self._next_connect = 0.0
        self._next_probe = 0.0
        self._registered = False
        self._slim_identity = True
        self.stats = {"submitted": 0, "results": 0, "released": 0, "failed": 0, "connections": 0}

    # ----- the cluster --------------------------------------------------------------------

    def _connect(self) -> bool:
        """A Client that a scheduler answers, made now if there is none; False while none answers."""
        if self.client is not None and self.client.status in ("closed", "closing"):
            self._abandon("the Dask client closed (no scheduler answered)")
        if self.client is None:
            now = time.monotonic()
            if now < self._next_connect:
                return False
            self._next_connect = now + _RETRY_SECONDS
            try:
                client = Client(
                    self.address, timeout=_CONNECT_SECONDS, set_as_default=False, name="slosh-executor"
                )
            except Exception as error:
                log.warning("dask executor: no scheduler at %s (%s); retrying", self.address, error)
                return False
            self.client = client
            self.stats["connections"] += 1
            self._next_probe = 0.0
        if self.client.status != "running":
            self._next_probe = 0.0  # probe as soon as it is back: it may be a new scheduler
            return False  # reconnecting: the Client has cancelled the futures it had
        if time.monotonic() >= self._next_probe:
            self._probe()
        return self.client is not None and self.threads > 0

    def _probe(self) -> None:
        """Ask the scheduler who it is and how many threads it has (with a timeout: a
        scheduler that stopped answering is gone); set the engine up on a new one's workers."""
        assert self.client is not None
        self._next_probe = time.monotonic() + self.settings.heartbeat_seconds
        try:
            identity = self._identity()
        except Exception as error:
            self._abandon(f"the scheduler at {self.address} did not answer ({type(error).__name__}: {error})")
            return
        if identity["id"] != self._scheduler_id:
            # A new scheduler (or the first): the plugin readies its workers, and every
            # worker that joins it later, before they take a task.
            try:
                self.client.register_plugin(EngineReady(self.versions), name=PLUGIN_NAME)
            except Exception as error:
                log.error("dask executor: the slosh plugin failed on a worker of %s, no runs sent"
                          " (%s: %s); trying again", self.address, type(error).__name__, error)  # fmt: skip
                self.threads = 0
                return
            if self._scheduler_id is not None:
                log.warning("dask executor: a new scheduler at %s", self.address)
            self._scheduler_id = identity["id"]
        threads = threads_of(identity)
        if threads != self.threads:
            log.info("dask executor: %s has %s worker threads: up to %s runs in flight", self.address,
                     threads, threads * self.settings.dask_in_flight)  # fmt: skip
        self.threads = threads
        if not self._registered:
            self.store.register_worker(self.id, os.getpid(), socket.gethostname())
            self._registered = True
            self._warming = False  # from now on a signal stops, releases and unregisters
            log.info("dask executor %s started on %s, scheduler %s", self.id, self.settings.db, self.address)

    def _identity(self) -> dict:
        """The scheduler's identity, without the per-worker part where it can leave it out."""
        assert self.client is not None
        identity = self.client.scheduler.identity
        if self._slim_identity:
            try:
                return self.client.sync(identity, n_workers=0, callback_timeout=_PROBE_SECONDS)
            except TypeError:  # a scheduler older than identity(n_workers=)
                self._slim_identity = False
        return self.client.sync(identity, callback_timeout=_PROBE_SECONDS)

    def _abandon(self, why: str) -> None:
        """The scheduler is gone: release every run in flight (not charged) and drop the Client."""
        with self._lock:
            flight = list(self._flight.values())
            self._flight.clear()
            self._keys.clear()
        client, self.client = self.client, None
        self.threads = 0
        self._scheduler_id = None
        log.warning("dask executor: %s; releasing the %s runs in flight", why, len(flight))
        backlog, self._backlog = self._backlog, []
        for claim in [c for c, _future in flight] + backlog:
            if self._holds(claim):
                self._let_go(claim, release=True)
                self.stats["released"] += 1
        if client is not None:
            with contextlib.suppress(Exception):
                client.close(timeout=2)

    # ----- the loop -----------------------------------------------------------------------

    def run(self) -> int:
        """Work until told to stop; returns the exit status."""
        if self.parent_pid is not None:
            die_with_parent()
            if self._parent_gone():
                return 0
        self._warming = True  # until the first scheduler answers, a signal exits at once
        done = threading.Event()
        beat = threading.Thread(target=self._heartbeat_loop, args=(done,), name="heartbeat", daemon=True)
        beat.start()
        try:
            while not self.stopping:
                if self._parent_gone():
                    log.warning("dask executor %s: supervisor is gone, stopping", self.id)
                    self._stop_now()
                    break
                ready = self._connect()
                if self._registered:  # not while a signal may still exit at once (_warming)
                    self._sweep_stop_rules()
                if ready:
                    self._submit()
                self._collect(self.settings.poll_seconds)
                if self._pending and (len(self._pending) >= self.settings.claim_batch or self._flush_due()):
                    self.flush()
        finally:
            log.info("dask executor %s: stopping", self.id)
            self._drain()
            self.flush()
            self._let_go_of_all()
            done.set()
            if self._registered:
                self.store.unregister_worker(self.id)
            if self.client is not None:
                with contextlib.suppress(Exception):
                    self.client.close(timeout=2)
            log.info("dask executor %s stopped: %s", self.id, self.stats)
        return 0

    def _submit(self) -> None:
        """Begin and submit as many claimed runs as there is room for in flight, claiming
        more (SLOSH_CLAIM_BATCH or the room, whichever is more) when the backlog runs short."""
        with self._lock:
            room = self.settings.dask_in_flight * self.threads - len(self._flight)
        if room <= 0:
            return
        self._backlog = [c for c in self._backlog if self._holds(c)]  # less the ones lost meanwhile
        if len(self._backlog) < room and self.store.has_work():
            claims = self.store.claim(
                self.id,
                batch=min(max(self.settings.claim_batch, room - len(self._backlog)), _MAX_CLAIM),
                lease_seconds=self.settings.lease_seconds,
                max_attempts=self.settings.max_attempts,
            )
            self._hold(claims)
            self._backlog += claims
        claims, self._backlog = self._backlog[:room], self._backlog[room:]
        begun = []
        for claim in claims:
            # Begun now, all of them: each is computing from here on (module docstring, 1).
            if self._holds(claim) and self.store.begin(claim, self.id):
                begun.append(claim)
            else:
                self._let_go(claim)  # cancelled, deleted or taken over before it began
        if not begun:
            return
        assert self.client is not None
        try:
            futures = self.client.map(
                run_task,
                [task_input(c, self.settings, self.versions) for c in begun],
                key=[task_key(c) for c in begun],
                retries=self.settings.dask_retries,
                pure=False,
            )
        except Exception as error:
            log.warning("dask executor: submitting %s runs failed (%s); releasing them", len(begun), error)
            for claim in begun:
                self._let_go(claim, release=True)
            return
        with self._lock:
            for claim, future in zip(begun, futures, strict=True):
                self._flight[(claim.run_seq, claim.attempt)] = (claim, future)
                self._keys[future.key] = (claim.run_seq, claim.attempt)
        self.stats["submitted"] += len(begun)
        for claim, future in zip(begun, futures, strict=True):
            future.add_done_callback(self._done.put)
            if not self._holds(claim):  # lost between begin and now: the heartbeat found no future
                future.cancel()

    def _stop_computing(self, claim: Claim, why: str) -> None:
        """A held run was cancelled, deleted or taken over: cancel its task (which stops itself)."""
        with self._lock:
            entry = self._flight.get((claim.run_seq, claim.attempt))
        if entry is None:
            return
        try:  # on the heartbeat thread, which must go on whatever happens here
            entry[1].cancel()
        except Exception as error:  # its client closed meanwhile: the task went with it
            log.info("dask executor: cancelling run %s: %s", claim.run_id, error)

    def _collect(self, timeout: float) -> None:
        """Settle the tasks that have finished (waiting up to `timeout` for the first)."""
        try:
            done = [self._done.get(timeout=timeout)]
        except queue.Empty:
            return
        while True:
            try:
                done.append(self._done.get_nowait())
            except queue.Empty:
                break
        entries = []
        with self._lock:
            for future in done:
                key = self._keys.pop(future.key, None)
                entry = self._flight.pop(key, None) if key is not None else None
                if entry is not None and entry[1] is future:
                    entries.append(entry)
        entries = [(c, f) for c, f in entries if self._holds(c)]  # else cancelled, deleted, taken over
        finished = [(c, f) for c, f in entries if f.status == "finished"]
        results = self._results([f for _c, f in finished])
        for claim, future in finished:
            result = results.get(future.key)
            if not isinstance(result, TaskResult):  # its worker died meanwhile, say: ask again
                tries = self._fetches[future.key] = self._fetches.get(future.key, 0) + 1
                if tries < _RESULT_TRIES:
                    self._refly(claim, future)
                    continue
                result = TaskResult(error=f"its result could not be fetched from Dask: {result!r}")
            self._fetches.pop(future.key, None)
            outcome = outcome_of(result)
            if outcome.summary is not None:
                self.stats["results"] += 1
            self._settle(claim, outcome)
        for claim, future in entries:
            if (claim, future) in finished:
                continue  # settled, or watched again, above
            if future.status in ("pending", "lost"):  # done, then lost with its worker: computed again
                self._refly(claim, future)
            elif future.status == "error":
                try:
                    error = future.exception(timeout=_RESULT_SECONDS)
                except Exception as unknown:
                    error = unknown
                log.warning("dask executor: run %s failed on Dask: %s", claim.run_id, error)
                self.stats["failed"] += 1
                self._settle(claim, Outcome(error=error_of(error, self.settings.dask_retries)))
            else:  # cancelled, not by us: the scheduler connection was lost
                self._let_go(claim, release=True)
                self.stats["released"] += 1

    def _results(self, futures: list[Future]) -> dict[str, TaskResult | BaseException]:
        """The results of finished futures, gathered together (one at a time if that fails,
        each then a result or the exception that fetching it raised)."""
        if not futures:
            return {}
        try:
            client = futures[0].client
            return dict(zip([f.key for f in futures], client.gather(futures), strict=True))
        except Exception:
            results: dict[str, TaskResult | BaseException] = {}
            for future in futures:
                try:
                    results[future.key] = future.result(timeout=_RESULT_SECONDS)
                except Exception as error:
                    results[future.key] = error
            return results

    def _refly(self, claim: Claim, future: Future) -> None:
        """Watch a future again whose result could not be had (it is being recomputed)."""
        with self._lock:
            self._flight[(claim.run_seq, claim.attempt)] = (claim, future)
            self._keys[future.key] = (claim.run_seq, claim.attempt)
        future.add_done_callback(self._done.put)

    def _drain(self) -> None:
        """Shutdown: let the tasks in flight finish until the grace is over, then cancel the
        rest and release their runs (not charged); the backlog, never begun, goes back at once."""
        backlog, self._backlog = self._backlog, []
        for claim in backlog:
            if self._holds(claim):
                self._let_go(claim, release=True)
        while True:
            with self._lock:
                left = len(self._flight)
            release_at = self._release_at()
            if not left or self.client is None or (release_at is not None and time.monotonic() >= release_at):
                break
            self._collect(0.1)
            if self._flush_due():
                self.flush()
        with self._lock:
            flight = list(self._flight.values())
            self._flight.clear()
            self._keys.clear()
        if flight and self.client is not None:
            with contextlib.suppress(Exception):
                self.client.cancel([f for _c, f in flight])
        for claim, _future in flight:
            if self._holds(claim):
                self._let_go(claim, release=True)
                self.stats["released"] += 1


def main(argv: list[str] | None = None) -> int:
    """`python -m slosh.executors.dask [--parent-pid PID]`: the Dask executor process."""
    return run_process(DaskExecutor, "slosh.executors.dask", argv)


if __name__ == "__main__":
    sys.exit(main())
