"""The hybrid-dynamics loop shared by every integrator.

It walks the thruster schedule segment by segment, hands each smooth stretch to an
integrator (`integrate_segment`), and at each terminal event applies the model's jump
rules: the collision impulse at contact, the switch to free flight at release, the
separation test on entering the wall. It records what the summary and the histories
are made of: event records, observer marks (values of d, sdot and the sign of its
derivative at roots and on both sides of every boundary), and output rows.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from slosh.scenario.schema import SURFACE_TOLERANCE

from . import _kernels as k
from ._limits import HALT_STEP_LIMIT, Interrupt, RunInterruptedError, StepLimitError
from ._model import Model
from ._segment import CONTACT, FIRST_ONLY, OBSERVER_NAMES, RELEASE, STOP, SegmentResult

# Chattering guard: this many contact/separation switches, each within CHATTER_WINDOW
# seconds of the one before, trip the guard; the particle is then held on the wall,
# release disabled, for CHATTER_HOLD seconds. Every trip is counted in the summary.
CHATTER_SWITCHES = 20
CHATTER_WINDOW = 1e-6
CHATTER_HOLD = 1e-3
# A free flight that starts on the wall (after a separation or a bounce) starts this far
# inside it, in C = s^T W s - 1 (about 1e-12 of the tank size): exactly on it, round-off
# could put C(t0) a hair above zero, and a return to the wall within the first step would
# then show no upward crossing (the particle would escape the tank).
FREE_START_MARGIN = 1e-12
# Bounces that settle (Zeno): a rebound off a wall that accelerates into the particle
# comes back after 2 v / a, and with e < 1 the bounces would be infinitely many in finite
# time. A rebound too slow to take the particle more than REST_BAND off its wall (in C,
# the bound on |C| the engine keeps on the wall) is resting contact: the impact is made
# plastic and the particle slides (`_kernels.resting_rebound_speed`).
REST_BAND = 1e-6
# A run that reaches this many contact/separation events ends there, and says so.
MAX_EVENTS = 200_000

# How a run ended (the summary's `terminated_by`). A run that ended any other way than
# the first two did not reach its duration or its stop condition: it is incomplete, and
# its retrograde flag says nothing about the time it did not simulate.
DURATION, STOP_RADIUS, EVENT_LIMIT = "duration", "stop_radius", "event_limit"
COMPLETE_ENDINGS = frozenset({DURATION, STOP_RADIUS})


@dataclass(frozen=True)
class Integrator:
    """An engine: how it integrates a segment, and the kernels the jump rules call.

    `kernels` offers surface_value, release_indicator, resting_rebound_speed,
    normal_velocity_and_mass, impact, project_to_wall, place_at_level and
    separation_observables: the `_kernels` module itself for the reference engine,
    compiled versions of the same functions for a compiled one.
    """

    name: str
    integrate_segment: Callable[..., SegmentResult]
    kernels: Any


def _sign(x: float) -> float:
    """np.sign for a Python float (NaN stays NaN), without a numpy call per mark."""
    return 1.0 if x > 0.0 else -1.0 if x < 0.0 else 0.0 if x == 0.0 else x


@dataclass(slots=True)
class Mark:
    """Relative-motion values at one instant; `kind` is an observer root or a boundary side."""

    t: float
    kind: str
    d: float
    sdot: float
    sddot_sign: float


@dataclass
class RawRun:
    """Everything a run produced, in SI, before it is summarized."""

    model: Model
    t_end: float
    y_end: np.ndarray
    terminated_by: str
    events: list[dict] = field(default_factory=list)
    marks: list[Mark] = field(default_factory=list)
    rows_t: list[np.ndarray] = field(default_factory=list)
    rows_y: list[np.ndarray] = field(default_factory=list)
    rows_mode: list[np.ndarray] = field(default_factory=list)
    steps: int = 0
    rhs_evaluations: int = 0
    max_constraint_violation: float = 0.0
    max_held_tension: float = 0.0
    energy_impacts: float = 0.0
    energy_projection: float = 0.0
    chatter_guard_trips: int = 0


class _Hybrid:
    def __init__(
        self, model: Model, integrator: Integrator, history: bool, interrupt: Interrupt | None = None
    ) -> None:
        self.model = model
        self.interrupt = interrupt
        self.stop_flag = interrupt.flag if interrupt is not None else None
        self.p = model.params
        self.integrate = integrator.integrate_segment
        self.kern = integrator.kernels
        self.history = history
        self.recent_switches: list[float] = []
        self.hold_until = -np.inf
        self.first_found: set[str] = set()  # FIRST_ONLY observers whose first root is marked

    # --- jump rules -------------------------------------------------------------------
    def contact(self, raw: RawRun, t: float, y: np.ndarray, u: np.ndarray) -> int:
        """Collision impulse; returns the mode after it (wall unless it bounces)."""
        m = self.model
        w_n, *_ = self.kern.normal_velocity_and_mass(y, self.p)
        if w_n <= 0.0:  # touching without approaching (a graze): nothing to absorb, it stays free
            raw.events.append({"t": t, "kind": "graze"})
            self.kern.place_at_level(y, self.p, -FREE_START_MARGIN)
            return k.MODE_FREE
        e = m.restitution
        if e > 0.0:  # the bounce, on a copy: kept unless it could not leave the wall by REST_BAND
            rebound = y.copy()
            impulse, _, loss = self.kern.impact(rebound, self.p, e)
            if e * w_n < max(m.rest_speed, self.kern.resting_rebound_speed(rebound, self.p, u, REST_BAND)):
                e = 0.0
            else:
                y[:] = rebound
        if e == 0.0:
            impulse, _, loss = self.kern.impact(y, self.p, 0.0)
        raw.energy_impacts += loss
        raw.events.append(
            {
                "t": t,
                "kind": "contact",
                "impulse": impulse,
                "normal_speed": w_n,
                "energy_loss": loss,
                "bounce": e > 0.0,
            }
        )
        self.switched(raw, t)
        if e > 0.0:
            self.kern.place_at_level(y, self.p, -FREE_START_MARGIN)
            return k.MODE_FREE
        raw.energy_projection += self.kern.project_to_wall(y, self.p)
        return self.settle_on_wall(raw, t, y, u)

    def settle_on_wall(self, raw: RawRun, t: float, y: np.ndarray, u: np.ndarray) -> int:
        """The separation test on entering the wall (or at a breakpoint while on it)."""
        if t < self.hold_until:
            return k.MODE_WALL
        if self.kern.release_indicator(y, self.p, u) > 0.0:
            self.release(raw, t, y)
            return k.MODE_FREE
        return k.MODE_WALL

    def release(self, raw: RawRun, t: float, y: np.ndarray) -> None:
        raw.events.append({"t": t, "kind": "separation"})
        self.switched(raw, t)
        self.kern.place_at_level(y, self.p, -FREE_START_MARGIN)

    def switched(self, raw: RawRun, t: float) -> None:
        recent = self.recent_switches
        if recent and t - recent[-1] > CHATTER_WINDOW:
            recent.clear()
        recent.append(t)
        if len(recent) >= CHATTER_SWITCHES:
            raw.chatter_guard_trips += 1
            raw.events.append({"t": t, "kind": "chatter_guard", "hold": CHATTER_HOLD})
            self.hold_until = t + CHATTER_HOLD
            recent.clear()

    # --- the loop -----------------------------------------------------------------------
    def initial_mode(self, raw: RawRun, y: np.ndarray, u: np.ndarray) -> int:
        if not self.model.has_particle:
            return k.MODE_FREE
        if abs(self.kern.surface_value(y, self.p)) > SURFACE_TOLERANCE:
            return k.MODE_FREE
        # On the wall at t = 0: moving outward it hits the wall, inward it is free,
        # otherwise it rests on the wall and the separation test applies at once.
        w_n, *_ = self.kern.normal_velocity_and_mass(y, self.p)
        if w_n > self.model.rest_speed:
            return self.contact(raw, 0.0, y, u)
        if w_n < -self.model.rest_speed:
            self.kern.place_at_level(y, self.p, -FREE_START_MARGIN)
            return k.MODE_FREE
        raw.energy_projection += self.kern.project_to_wall(y, self.p)
        return self.settle_on_wall(raw, 0.0, y, u)

    def run(self) -> RawRun:
        m, p = self.model, self.p
        y = m.y0.copy()
        raw = RawRun(model=m, t_end=0.0, y_end=y, terminated_by=DURATION)
        grid = m.output_times
        segments = m.segments
        u = segments[0].controls
        mode = self.initial_mode(raw, y, u)
        t = 0.0
        self.record(raw, np.array([0.0]), y[None, :], mode)
        index = 0
        while index < len(segments):
            segment = segments[index]
            u = segment.controls
            t_stop = segment.end
            if self.hold_until > t:
                t_stop = min(t_stop, self.hold_until)
            outputs = grid[(grid > t) & (grid <= t_stop)] if self.history else grid[:0]
            raw.marks.append(self.mark(t, "boundary_post", y, p, u, mode))
            observers = tuple(name for name in OBSERVER_NAMES if name not in self.first_found)
            result = self.integrate(
                m, mode, t, y, t_stop, u, outputs, release_enabled=t >= self.hold_until, observers=observers,
                stop_flag=self.stop_flag, max_steps=m.max_steps - raw.steps,
            )  # fmt: skip
            raw.steps += result.steps
            if result.halted is not None:
                self.halt(result.halted, result.t_end, raw.steps)
            raw.rhs_evaluations += result.rhs_evaluations
            raw.max_constraint_violation = max(raw.max_constraint_violation, result.max_constraint_violation)
            raw.max_held_tension = max(raw.max_held_tension, result.max_held_tension)
            observed = None if result.root_observables is None else result.root_observables.tolist()
            for n, (name, t_root, y_root) in enumerate(result.roots):
                if name in FIRST_ONLY:
                    if name in self.first_found:
                        continue
                    self.first_found.add(name)
                if observed is None:
                    raw.marks.append(self.mark(t_root, name, y_root, p, u, mode))
                else:
                    d, sdot, sddot = observed[n]
                    raw.marks.append(Mark(t_root, name, d, sdot, _sign(sddot)))
            if result.output_t.size:
                self.record(raw, result.output_t, result.output_y, mode)
            t, y = result.t_end, result.y_end
            raw.marks.append(self.mark(t, "boundary_pre", y, p, u, mode))

            if result.terminal is None:
                if t >= segment.end:
                    index += 1
                    if index == len(segments):
                        break
                    u = segments[index].controls
                if mode == k.MODE_WALL:
                    mode = self.settle_on_wall(raw, t, y, u)
                    if mode == k.MODE_FREE:
                        self.record(raw, np.array([t]), y[None, :], mode)
                continue
            if result.terminal == STOP:
                raw.terminated_by = STOP_RADIUS
                raw.events.append({"t": t, "kind": "stop"})
                break
            if result.terminal == CONTACT:
                mode = self.contact(raw, t, y, u)
            elif result.terminal == RELEASE:
                self.release(raw, t, y)
                mode = k.MODE_FREE
            self.record(raw, np.array([t]), y[None, :], mode)
            if len(raw.events) >= MAX_EVENTS:
                raw.terminated_by = EVENT_LIMIT
                break
        raw.t_end, raw.y_end = t, y
        raw.marks.append(self.mark(t, "end", y, p, segments[min(index, len(segments) - 1)].controls, mode))
        if self.history and (not raw.rows_t or raw.rows_t[-1][-1] < t):
            self.record(raw, np.array([t]), y[None, :], mode)
        return raw

    def halt(self, how: str, t: float, steps: int) -> None:
        """A run limit stopped the run at t: it has no result (`_limits`)."""
        if how == HALT_STEP_LIMIT:
            raise StepLimitError(self.model.max_steps, t, self.model.duration)
        assert self.interrupt is not None
        raise RunInterruptedError(self.interrupt.reason or "requested", t, self.model.duration, steps)

    def mark(self, t: float, kind: str, y: np.ndarray, p: np.ndarray, u: np.ndarray, mode: int) -> Mark:
        d, sdot, sddot, _cos = self.kern.separation_observables(y, p, u, mode)
        return Mark(t, kind, d, sdot, _sign(sddot))

    def record(self, raw: RawRun, t: np.ndarray, y: np.ndarray, mode: int) -> None:
        if not self.history:
            return
        raw.rows_t.append(np.asarray(t, dtype=float))
        raw.rows_y.append(np.asarray(y, dtype=float).copy())
        raw.rows_mode.append(np.full(len(t), float(mode)))


def run_hybrid(
    model: Model, integrator: Integrator, history: bool = True, interrupt: Interrupt | None = None
) -> RawRun:
    """Run the whole scenario with the given integrator.

    Raises `RunInterruptedError` when `interrupt` is requested while it runs, `StepLimitError`
    when it takes the model's max_steps steps (`_limits`).
    """
    return _Hybrid(model, integrator, history, interrupt).run()
