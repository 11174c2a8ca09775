"""Limits on one run's computation, checked at every step by both integrators.

A run can be stopped from outside while it computes, and it cannot take more steps than
its scenario allows:

- `Interrupt`: a flag that another thread raises (a cancelled sweep, a compute-time
  budget, a shutdown). The compiled integrator releases the GIL while it runs, so that
  thread keeps running; it reads the flag with an atomic load before every step, the
  reference integrator reads it before every step too. The run then raises `RunInterruptedError`.
- `solver.max_steps`: the most accepted steps one run may take, over all its segments.
  Reaching it raises `StepLimitError`.

- A non-finite number (NaN or an infinity) that smaller steps cannot cure ends the run:
  a segment's initial state or derivative, or a step non-finite at every size down to the
  smallest (an attempt that meets one is rejected and retried smaller, as SciPy does).
  That raises `NumericalError`, naming what went non-finite and when.

Either way the run has no result: it did not simulate its time. The exceptions say how
far it got.
"""

from __future__ import annotations

import numpy as np

# How a segment was halted (SegmentResult.halted)
HALT_INTERRUPT = "interrupt"
HALT_STEP_LIMIT = "step_limit"
HALT_NUMERICAL = "numerical"


class Interrupt:
    """A stop request that another thread can make while a run computes.

    `flag` is the one-element int64 array the integrators read; `request` sets it and
    keeps the reason, which `RunInterruptedError` carries back to the caller.
    """

    def __init__(self) -> None:
        self.flag = np.zeros(1, dtype=np.int64)
        self.reason: str | None = None
        # True while the engine's integration runs (`simulate` sets it), where the flag is
        # read at every step attempt: a thread still there long after a request is wedged.
        # Before and after it (validation, the summary, the history) the flag is not read.
        self.running = False

    def request(self, reason: str) -> None:
        """Stop the run at its next step (the first request's reason is kept)."""
        if self.reason is None:
            self.reason = reason
        self.flag[0] = 1

    @property
    def requested(self) -> bool:
        return bool(self.flag[0])


class RunHaltedError(Exception):
    """A run stopped before its end without a result; `t` is how far it got (s)."""

    def __init__(self, message: str, t: float, duration: float, steps: int) -> None:
        super().__init__(message)
        self.t = t
        self.duration = duration
        self.steps = steps


class RunInterruptedError(RunHaltedError):
    """The run's Interrupt was requested; `reason` is the requester's."""

    def __init__(self, reason: str, t: float, duration: float, steps: int) -> None:
        super().__init__(
            f"interrupted ({reason}) at t = {t:.6g} s of {duration:.6g} s after {steps} steps",
            t,
            duration,
            steps,
        )
        self.reason = reason


class StepLimitError(RunHaltedError):
    """The run took `solver.max_steps` steps before its end."""

    def __init__(self, max_steps: int, t: float, duration: float) -> None:
        super().__init__(
            f"solver.max_steps = {max_steps} steps reached at t = {t:.6g} s of {duration:.6g} s",
            t,
            duration,
            max_steps,
        )
        self.max_steps = max_steps


class NumericalError(RunHaltedError):
    """A non-finite number appeared at t; `what` says which (the state, a derivative, the
    error estimate of a step, the step size)."""

    def __init__(self, what: str, t: float, duration: float, steps: int) -> None:
        super().__init__(
            f"numerical: {what} became non-finite (NaN or infinite) at t = {t:.6g} s of"
            f" {duration:.6g} s after {steps} steps",
            t,
            duration,
            steps,
        )
        self.what = what


class ContactError(NumericalError):
    """The contact rules found no answer at t: an impact's complementarity problem that no set
    of walls solves, or whose small solves fail (its matrix, symmetric positive definite in
    exact arithmetic, is not).
    A numerical failure, filed as one; `what` says which impact."""

    def __init__(self, what: str, t: float, duration: float, steps: int) -> None:
        RunHaltedError.__init__(
            self,
            f"numerical: {what} could not be solved at t = {t:.6g} s of {duration:.6g} s after {steps} steps",
            t,
            duration,
            steps,
        )
        self.what = what
