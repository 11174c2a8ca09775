"""The reference integrator: scipy.integrate.solve_ivp (DOP853), one segment per call.

Events are located by solve_ivp on the dense output (Brent's method to 4 machine
epsilons in time, far inside the 1e-9 s the model asks for); the segment never steps
across its end, which is always a thruster breakpoint or the end time.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from . import _kernels as k
from ._model import Model
from ._segment import CONTACT, OBSERVER_NAMES, OBSERVERS, RELEASE, STOP, SegmentResult

METHOD = "DOP853"


class _Observer:
    """Evaluates the observables once per (t, y) although several events ask for them."""

    def __init__(self, p: np.ndarray, u: np.ndarray, mode: int) -> None:
        self.p, self.u, self.mode = p, u, mode
        self._key: tuple[float, int] | None = None
        self._value: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def __call__(self, t: float, y: np.ndarray) -> tuple[float, float, float, float]:
        key = (t, id(y))
        if key != self._key:
            self._value = k.separation_observables(y, self.p, self.u, self.mode)
            self._key = key
        return self._value


def _event(function, direction: float, terminal: bool):
    function.direction = direction
    function.terminal = terminal
    return function


def integrate_segment(
    model: Model,
    mode: int,
    t0: float,
    y0: np.ndarray,
    t1: float,
    u: np.ndarray,
    output_times: np.ndarray,
    release_enabled: bool = True,
    observers: tuple[str, ...] = OBSERVER_NAMES,
) -> SegmentResult:
    """Integrate from t0 to t1 (or the first terminal event) in one contact mode.

    `observers` names the observer functions to watch (every root of each is reported).
    """
    p = model.params
    stats = {"steps": 0, "last_t": t0, "max_c": 0.0, "max_tension": 0.0}

    def fun(t: float, y: np.ndarray) -> np.ndarray:
        return k.rhs(y, p, u, mode)

    def monitor(t: float, y: np.ndarray) -> float:
        # solve_ivp evaluates every event once at each accepted step's end, in time
        # order, and then at earlier times while locating roots: count the former.
        if t > stats["last_t"]:
            stats["last_t"] = t
            stats["steps"] += 1
            if mode == k.MODE_WALL:
                rho_b, rhod_b, c = k.tank_geometry(y, p)
                stats["max_c"] = max(stats["max_c"], abs(k.constraint_value(c, p)))
                excess, c_ddot_free = k.wall_release(y, p, u)
                if excess > 0.0 and c_ddot_free >= 0.0:
                    stats["max_tension"] = max(stats["max_tension"], excess + p[k.P_FADH])
        return 1.0

    events = [_event(monitor, 0.0, False)]
    terminal_names = [None]
    if model.has_particle and mode == k.MODE_FREE:
        events.append(_event(lambda t, y: k.surface_value(y, p), 1.0, True))
        terminal_names.append(CONTACT)
    if model.has_particle and mode == k.MODE_WALL and release_enabled:
        events.append(_event(lambda t, y: k.release_indicator(y, p, u), 1.0, True))
        terminal_names.append(RELEASE)
    if model.stop_radius is not None:
        radius = model.stop_radius
        events.append(_event(lambda t, y: k.stop_value(y, radius), -1.0, True))
        terminal_names.append(STOP)
    observe = _Observer(p, u, mode)
    n_terminal = len(events)
    watched = [(name, index, direction) for name, index, direction in OBSERVERS if name in observers]
    for _name, index, direction in watched:
        events.append(_event(lambda t, y, i=index: observe(t, y)[i], direction, False))

    # The segment end is always an output point, so the final state comes from the
    # solver's own step, not from interpolation; it is dropped again unless on the grid.
    appended = not (output_times.size and output_times[-1] == t1)
    t_eval = np.append(output_times, t1) if appended else output_times
    solution = solve_ivp(
        fun,
        (t0, t1),
        y0,
        method=METHOD,
        t_eval=t_eval,
        events=events,
        rtol=model.rtol,
        atol=model.atol,
        max_step=model.max_step,
    )
    if solution.status < 0:
        raise RuntimeError(f"solve_ivp failed in [{t0}, {t1}]: {solution.message}")

    terminal, t_end = None, t1
    y_end = solution.y[:, -1] if solution.status == 0 else None
    for index in range(1, n_terminal):
        if solution.t_events[index].size:
            terminal = terminal_names[index]
            t_end = float(solution.t_events[index][0])
            y_end = solution.y_events[index][0]
            break

    roots = []
    for offset, (name, _index, _direction) in enumerate(watched):
        times = solution.t_events[n_terminal + offset]
        states = solution.y_events[n_terminal + offset]
        roots.extend(
            (name, float(t), y.copy()) for t, y in zip(times, states, strict=True) if 0.0 < t <= t_end
        )
    roots.sort(key=lambda root: root[1])

    out_t = np.asarray(solution.t, dtype=float)
    out_y = np.asarray(solution.y, dtype=float).reshape(k.N_STATE, out_t.size)
    keep = out_t <= t_end
    if appended and terminal is None:
        keep[-1] = False
    return SegmentResult(
        t_end=t_end,
        y_end=np.array(y_end, dtype=float),
        terminal=terminal,
        roots=roots,
        output_t=out_t[keep],
        output_y=out_y[:, keep].T.copy(),
        steps=stats["steps"],
        rhs_evaluations=int(solution.nfev),
        max_constraint_violation=stats["max_c"],
        max_held_tension=stats["max_tension"],
    )
