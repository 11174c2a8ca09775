"""The reference integrator: SciPy's DOP853 stepper, one step at a time, one segment per call.

The steps are `scipy.integrate.DOP853`'s own (its error control, step-size controller,
dense output); this module only drives them as `solve_ivp` does (t_eval points from
the dense output, events located by Brent's method on it to 4 machine epsilons, the
earliest terminal root ending the segment) and adds what solve_ivp cannot: the events
evaluated at each step's interior nodes too (`_events.py`), the attitude kept a
rotation after every step, and the wall monitor. The fast engine (`_fast.py`) does
exactly this in compiled code; the two take the same steps.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from scipy.integrate import DOP853
from scipy.optimize import brentq

from . import _events as ev
from . import _kernels as k
from ._events import LAST_NODE, NODE_C, NODE_STAGES
from ._limits import HALT_INTERRUPT, HALT_NUMERICAL, HALT_STEP_LIMIT
from ._model import Model
from ._segment import OBSERVER_NAMES, SegmentResult

BRENT_TOL = 4.0 * float(np.finfo(float).eps)  # solve_ivp's solve_event_equation
STAGE_CALLS = 12  # right-hand-side calls of one DOP853 attempt: stages 1 .. 11 and f(y_new)


class _RecordedRhs:
    """The right-hand side, remembering the state of each call and what the kernels found there.

    DOP853's accepted attempt is its last twelve calls: stages 1 .. 11, then f(y_new), so
    the node values come from the very evaluations the step was made of.
    """

    def __init__(self, p: np.ndarray, u: np.ndarray, mode: int, ws: np.ndarray) -> None:
        self.p, self.u, self.mode, self.ws = p, u, mode, ws
        self.calls: deque = deque(maxlen=STAGE_CALLS)
        # a call since the last accepted step met a non-finite state or derivative: SciPy
        # rejects such an attempt and shrinks the step (by MIN_FACTOR, its NaN error norm);
        # if it then fails ("step size less than spacing"), the run failed as numerical
        self.non_finite = False

    def __call__(self, t: float, y: np.ndarray) -> np.ndarray:
        dy = np.empty(y.size)
        a_bm = k.rhs_into_and_wall(y, self.p, self.u, self.mode, dy, self.ws)
        if not (np.isfinite(dy).all() and np.isfinite(y).all()):
            self.non_finite = True
        self.calls.append((np.array(y, dtype=float), (a_bm, self.ws.copy())))
        return dy


EVERY_STEP_SIZE = "the error estimate of every step size tried (a stage's state or derivative)"
AT_START = "the segment's initial state or its derivative"


def _non_finite(t, y, steps, max_c, max_tension, nfev=1, what: str = EVERY_STEP_SIZE) -> SegmentResult:
    """The segment halted at t, the last accepted step's end, for a non-finite number."""
    return SegmentResult(
        t_end=float(t), y_end=np.array(y, dtype=float), terminal=None, steps=steps,
        rhs_evaluations=int(nfev), max_constraint_violation=max_c, max_held_tension=max_tension,
        halted=HALT_NUMERICAL, non_finite=what,
    )  # fmt: skip


def _rotation_kept(y: np.ndarray) -> np.ndarray:
    """A state the segment reports, its attitude brought back onto the rotations (in place)."""
    k.orthonormalize_attitude(y)
    return y


def _node_values(table: ev.EventTable, call: tuple, p, stop_radius: float, node_g, node_rate, row: int):
    """`_fast._node_values`: the events at node `row`, from a recorded right-hand-side call."""
    y, (a_bm, ws) = call
    ev.event_values_from(table.kinds, y, p, stop_radius, a_bm, ws, node_g, node_rate, row)


class _Step:
    """One accepted step's dense output, built on first need, and event functions on it."""

    def __init__(self, solver: DOP853, p, u, mode: int, stop_radius: float, ws: np.ndarray) -> None:
        self.solver, self.p, self.u, self.mode, self.stop_radius = solver, p, u, mode, stop_radius
        self.ws = ws
        self.t_old, self.t = solver.t_old, solver.t
        self.h = self.t - self.t_old
        self._sol = None

    def sol(self):
        if self._sol is None:
            self._sol = self.solver.dense_output()
        return self._sol

    def value(self, kind: int, t: float) -> float:
        return ev.event_value(kind, self.sol()(t), self.p, self.u, self.mode, self.stop_radius, self.ws)

    def root(self, kind: int, t_a: float, t_b: float) -> float:
        """Brent's root of event `kind` in [t_a, t_b]; t_b if the dense output shows no sign change.

        (The bracket comes from node values; where the dense output disagrees with them in
        sign there is no root to locate there, and `_fast._brentq` answers the same.)
        """
        g_a, g_b = self.value(kind, t_a), self.value(kind, t_b)
        if g_a == 0.0:
            return t_a
        if g_b == 0.0 or (g_a < 0.0) == (g_b < 0.0):
            return t_b
        return brentq(lambda t: self.value(kind, t), t_a, t_b, xtol=BRENT_TOL, rtol=BRENT_TOL)

    def node_time(self, r: int) -> float:
        return self.t if r == LAST_NODE else self.t_old + NODE_C[r] * self.h


def _close_look(
    step: _Step, j: int, kind: int, direction: float, only_first: bool, is_contact: bool,
    node_g: np.ndarray, node_rate: np.ndarray, node_y: list,
) -> list[tuple[float, int]]:  # fmt: skip
    """`_fast._close_look`: the event on the dense output at the nodes, a root in each bracket."""
    p = step.p
    dense_g = np.array(
        [node_g[0, j]]
        + [ev.event_value(kind, y, p, step.u, step.mode, step.stop_radius, step.ws) for y in node_y]
        + [node_g[LAST_NODE, j]]
    )
    dense_rate = None
    tank = ev.event_tank(kind)
    if is_contact:
        inside = [ev.contact_rate(y, p, tank) for y in node_y]
        dense_rate = np.array([node_rate[0, j], *inside, node_rate[LAST_NODE, j]])
    roots = []
    for r in range(LAST_NODE):
        t_a, t_b = step.node_time(r), step.node_time(r + 1)
        root = None
        if ev.crosses(dense_g[r], dense_g[r + 1], direction):
            root = step.root(kind, t_a, t_b)
        elif (
            is_contact
            and dense_rate[r] > 0.0
            and dense_rate[r + 1] <= 0.0
            and dense_g[r] < 0.0
            and dense_g[r + 1] < 0.0
        ):
            t_peak = step.root(ev.EV_CONTACT_RATE + ev.TANK_KIND * tank, t_a, t_b)
            if step.value(kind, t_peak) >= p[k.P_GRAZE_MIN]:
                root = step.root(kind, t_a, t_peak)
        if root is not None:
            roots.append((root, j))
            if only_first:
                break
    return roots


def _find_active_events(
    step: _Step, table: ev.EventTable, watching: np.ndarray, node_g: np.ndarray, node_rate: np.ndarray
) -> list[tuple[float, int]]:
    """`_fast._find_active_events`: the step's roots (time, column), in time order."""
    roots: list[tuple[float, int]] = []
    node_y = None
    for j, kind in enumerate(table.kinds.tolist()):
        if not watching[j]:
            continue
        direction = float(table.directions[j])
        is_contact = bool(table.contact[j])
        if ev.needs_close_look(node_g, j, is_contact, node_rate):
            if node_y is None:
                node_y = [step.sol()(step.node_time(r)) for r in range(1, LAST_NODE)]
            only_first = bool(table.terminal[j] or table.first_only[j])
            roots += _close_look(step, j, kind, direction, only_first, is_contact, node_g, node_rate, node_y)
        elif ev.crosses(node_g[0, j], node_g[LAST_NODE, j], direction):
            roots.append((step.root(kind, step.t_old, step.t), j))
    roots.sort(key=lambda root: root[0])
    return roots


def integrate_segment(
    model: Model,
    mode: int,
    t0: float,
    y0: np.ndarray,
    t1: float,
    u: np.ndarray,
    output_times: np.ndarray,
    release_enabled: bool | int = True,
    observers: tuple[str, ...] = OBSERVER_NAMES,
    stop_flag: np.ndarray | None = None,
    max_steps: int | None = None,
) -> SegmentResult:
    """Integrate from t0 to t1 (or the first terminal event) in one contact mode.

    `observers` names the observer functions to watch; a FIRST_ONLY one reports only its
    first root and is then no longer watched. Before each step the run limits are
    checked (`_limits`): `stop_flag[0]` set, or `max_steps` steps taken (default: the
    model's), halt the segment where it is.
    """
    max_steps = model.max_steps if max_steps is None else int(max_steps)
    p = model.params
    table = ev.event_table(model, mode, release_enabled, observers)
    n_ev = table.kinds.size
    ws = k.workspace(model.n_tanks)
    stop_radius = model.stop_radius if model.stop_radius is not None else 0.0
    output_times = np.asarray(output_times, dtype=float)
    appended = not (output_times.size and output_times[-1] == t1)
    t_eval = np.append(output_times, t1) if appended else output_times

    y = np.array(y0, dtype=float)
    node_g = np.empty((LAST_NODE + 1, n_ev))
    node_rate = np.zeros((LAST_NODE + 1, n_ev))
    for j, kind in enumerate(table.kinds.tolist()):
        node_g[0, j] = ev.event_value(kind, y, p, u, mode, stop_radius, ws)
        if table.contact[j]:
            node_rate[0, j] = ev.contact_rate(y, p, table.tanks[j])
    watching = np.ones(n_ev, dtype=bool)

    rhs = _RecordedRhs(p, u, mode, ws)
    out_t: list[float] = []
    out_y: list[np.ndarray] = []
    roots: list[tuple[str, float, np.ndarray]] = []
    steps, max_c, max_tension, max_speed = 0, 0.0, 0.0, 0.0
    terminal, t_end, y_end = None, t1, y
    terminal_tank, tied = None, []
    nfev = 1
    if t1 > t0:
        # a non-finite y0 is SciPy's ValueError, a non-finite f(y0) (the solver's own first
        # evaluation, solver.f) a NaN first step that SciPy retries for ever (h0 = 0.01 d0 / d1
        # is NaN): both end the segment here
        if not np.isfinite(y).all():
            return _non_finite(t0, y, 0, max_c, max_tension, what=AT_START)
        solver = DOP853(rhs, t0, y, t1, rtol=model.rtol, atol=model.atol, max_step=model.max_step)
        if not np.isfinite(solver.f).all():
            return _non_finite(t0, y, 0, max_c, max_tension, what=AT_START)
        t_eval_i = 0
        while True:
            if steps >= max_steps or (stop_flag is not None and stop_flag[0]):
                halted = HALT_STEP_LIMIT if steps >= max_steps else HALT_INTERRUPT
                return SegmentResult(
                    t_end=float(solver.t), y_end=np.array(solver.y, dtype=float), terminal=None,
                    steps=steps, rhs_evaluations=int(solver.nfev), max_constraint_violation=max_c,
                    max_held_tension=max_tension, max_normal_speed=max_speed, halted=halted,
                )  # fmt: skip
            message = solver.step()
            if solver.status == "failed":
                if rhs.non_finite:
                    return _non_finite(solver.t, solver.y, steps, max_c, max_tension, solver.nfev)
                raise RuntimeError(f"DOP853 failed in [{t0}, {t1}]: {message}")
            rhs.non_finite = False
            steps += 1
            calls = list(rhs.calls)
            step_c, step_speed, step_tension = 0.0, 0.0, 0.0
            if mode != k.MODE_FREE:  # counted below unless a terminal root ends the segment first
                step_c, step_speed, step_tension = k.wall_monitor(0.0, 0.0, 0.0, calls[-1][1][1], p, mode)
            for s in NODE_STAGES:
                _node_values(table, calls[s - 1], p, stop_radius, node_g, node_rate, int(ev.NODE_ROW[s]))
            # the attitude back onto the rotations first, as _fast does, then the step end
            k.orthonormalize_attitude(solver.y)
            _node_values(table, (solver.y, calls[-1][1]), p, stop_radius, node_g, node_rate, LAST_NODE)

            step = _Step(solver, p, u, mode, stop_radius, ws)
            t_stop = step.t
            found = _find_active_events(step, table, watching, node_g, node_rate)
            for n_found, (t_root, j) in enumerate(found):
                y_root = _rotation_kept(step.sol()(t_root))
                if mode != k.MODE_FREE:
                    max_c, max_speed = k.wall_violation(max_c, max_speed, y_root, p, mode)
                if table.first_only[j] and t_root > 0.0:
                    watching[j] = False
                if table.terminal[j]:
                    terminal = ev.TERMINAL_NAMES[ev.event_base(int(table.kinds[j]))]
                    terminal_tank = table.tanks[j]
                    t_end, y_end, t_stop = t_root, y_root, t_root
                    tied = [  # the same event of other tanks at the same instant
                        table.tanks[i]
                        for t_other, i in found[n_found + 1 :]
                        if table.terminal[i] and ev.tied(t_other, t_root) and table.names[i] == terminal
                    ]
                    break
                roots.append((table.names[j], float(t_root), y_root))
            if terminal is None:  # the step's end is part of the solution
                max_c, max_tension = max(max_c, step_c), max(max_tension, step_tension)
                max_speed = max(max_speed, step_speed)
            node_g[0] = node_g[LAST_NODE]
            node_rate[0] = node_rate[LAST_NODE]

            t_eval_new = int(np.searchsorted(t_eval, t_stop, side="right"))
            for t_out in t_eval[t_eval_i:t_eval_new]:
                out_t.append(float(t_out))
                out_y.append(_rotation_kept(step.sol()(t_out)))
                if mode != k.MODE_FREE:  # the largest |C| counts every point the run reports
                    max_c, max_speed = k.wall_violation(max_c, max_speed, out_y[-1], p, mode)
            t_eval_i = t_eval_new
            if terminal is not None:
                break
            if solver.status == "finished":
                y_end = solver.y.copy()
                break
        nfev = solver.nfev

    roots = [root for root in roots if 0.0 < root[1] <= t_end]
    out_t_arr = np.asarray(out_t, dtype=float)
    out_y_arr = np.asarray(out_y, dtype=float).reshape(out_t_arr.size, y0.size)
    keep = out_t_arr <= t_end
    if appended and terminal is None and keep.size:
        keep[-1] = False
    return SegmentResult(
        t_end=float(t_end),
        y_end=np.array(y_end, dtype=float),
        terminal=terminal,
        terminal_tank=terminal_tank,
        tied_tanks=tuple(t for t in tied if t is not None),
        roots=sorted(roots, key=lambda root: root[1]),
        output_t=out_t_arr[keep],
        output_y=out_y_arr[keep],
        steps=steps,
        rhs_evaluations=int(nfev),
        max_constraint_violation=max_c,
        max_held_tension=max_tension,
        max_normal_speed=max_speed,
    )
