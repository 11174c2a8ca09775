"""Computing one claimed run, the same for a local worker and a Dask task: the engine, the
result's encoding, the compute budget.

`compute` turns a claim into an `Outcome` (a result to store, a failure to record, or an
interrupted run); `charge_budget` names the budget in a run stopped for it; `ThreadClock`
is the compute thread's own CPU time, which the budget counts. A run that does not stop
within STOP_GRACE_SECONDS of its interrupt is wedged: its process exits with EXIT_WEDGED.
"""

from __future__ import annotations

import logging
import math
import threading
import time
import traceback
from dataclasses import dataclass
from typing import Any

from slosh.provenance import run_provenance
from slosh.store import Claim
from slosh.store.blobs import encode
from slosh.store.schema import BUDGET, NUMERICAL
from slosh.sweeps.history import reduce_history

log = logging.getLogger("slosh.worker")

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


class ThreadClock:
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
