"""The events a segment watches, in one table both integrators read, and how a step finds them.

A segment watches terminal events (contact while free, release while on the wall, the
stop radius) and observers (roots of the separation speed, its derivative and cos
theta, which never change the trajectory). `event_table` lists them for a segment,
in the order both engines evaluate them; `event_value` and `event_values_from` are the
functions themselves.

**Finding events inside a step (docs/model.md, "Event completeness").** Checking an
event function only at the ends of each accepted step misses an excursion that starts
and ends within one step. Every accepted DOP853 step evaluates the right-hand side at
ten interior stage states; at the eight of them that are good estimates of the solution
(the abscissae in `NODE_C`, at most 0.267 h apart) the event functions are evaluated
too, from that very evaluation; the contact
function also gets its rate Ċ there. A step whose node values show more sign changes
than its end values (an excursion), or, for the contact, a maximum of C between two
nodes (a graze), is looked at closely: the same functions are evaluated on the dense
output (the solution between steps) at the node times, and every sign change found
there is located by Brent's method in its own bracket. Steps with no such sign are
handled as solve_ivp handles them (ends only): what every step costs more is the event
functions at its nodes, a few dot products each.

All the functions here are `jitable` (the small ones inlined by numba): the reference
engine calls them as Python, the fast engine compiles them into its step loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate._ivp import dop853_coefficients as _coef

from . import _kernels as k
from ._kernels import inlined, jitable
from ._model import Model
from ._segment import CONTACT, FIRST_ONLY, LIGHT, OBSERVERS, RELEASE, STOP

# Event kinds. Observer kinds are OBS_BASE + their index in separation_observables'
# (d, sdot, d(sdot)/dt, cos theta); CONTACT_RATE (dC/dt while free) is no event of a
# table, only what the graze check locates the maximum of C with. A tank's events are
# its kind + TANK_KIND * i (tank 0's are the kinds themselves): `event_tank` and
# `event_base` take a kind apart.
EV_CONTACT, EV_RELEASE, EV_STOP, EV_CONTACT_RATE, OBS_BASE = 0, 1, 2, 3, 4
EV_LIGHT = OBS_BASE + 4  # a light contact's start (upward) or end (downward), on the wall
TANK_KIND_BITS = 4  # the low bits of a kind are its base kind, the high bits its tank
TANK_KIND = 1 << TANK_KIND_BITS
TERMINAL_NAMES = {EV_CONTACT: CONTACT, EV_RELEASE: RELEASE, EV_STOP: STOP, EV_LIGHT: LIGHT}


# Two terminal roots this close in time (s, relative to max(1, |t|)) are one instant: the
# events of mirror-image tanks, whose event functions differ by round-off, are found that
# close together, and their jump rules must apply together (docs/model.md, "Several tanks").
TIE_TIME = 1e-12


@jitable
def tied(t_a, t_b):
    """Whether two event times are the same instant (TIE_TIME)."""
    return abs(t_a - t_b) <= TIE_TIME * max(1.0, abs(t_b))


@jitable
def event_tank(kind):
    """The tank a contact, release or contact-rate kind is of (0 for the others)."""
    return kind >> TANK_KIND_BITS


@jitable
def event_base(kind):
    """The kind without its tank: EV_CONTACT, EV_RELEASE, EV_STOP, EV_CONTACT_RATE, EV_LIGHT or an
    observer."""
    return kind & (TANK_KIND - 1)


# --- the nodes of a step: its start, DOP853's interior stage abscissae, its end ----------
# Stages 1 .. 10 lie inside the step (stage 11 is at c = 1, a second estimate of the end,
# and the end itself is the step's solution). A stage state is the stage's own estimate
# of the solution there, not the solution: stages 1 and 2 (c = 0.053, 0.079, an Euler
# predictor and its first correction) are too rough to be nodes (their C was off by up
# to 6e-2 and 3e-4 of the step's largest |C| in an Apollo run at rtol 1e-8, against 1e-5
# at c = 0.28 and 1e-6 from c = 0.6 on), and leaving them out keeps the largest gap.
# NODE_STAGES lists the nodes in time order; NODE_ROW[s] is the row (in time order) of
# stage s, 0 for stages that are not nodes.
_C = np.asarray(_coef.C[: _coef.N_STAGES], dtype=float)
NODE_STAGES = tuple(int(s) for s in sorted(range(3, 11), key=lambda s: _C[s]))
NODE_C = np.array([0.0, *(_C[s] for s in NODE_STAGES), 1.0])
N_NODES = NODE_C.size  # 10
NODE_ROW = np.zeros(_coef.N_STAGES, dtype=np.int64)
for _row, _stage in enumerate(NODE_STAGES, start=1):
    NODE_ROW[_stage] = _row
LAST_NODE = N_NODES - 1
MAX_NODE_GAP = float(np.max(np.diff(NODE_C)))  # 0.2667: the bound of docs/model.md


@dataclass(frozen=True)
class EventTable:
    """The events of one segment: kinds, directions (+1 upward, -1 downward), terminal flags."""

    kinds: np.ndarray
    directions: np.ndarray
    terminal: np.ndarray
    first_only: np.ndarray
    names: tuple[str, ...]
    contact: np.ndarray  # True in the columns of contact events (their rates are watched too)
    tanks: tuple[int | None, ...]  # the tank of each column's event (None: stop, observers)


_TABLES: dict[tuple, EventTable] = {}


def event_table(
    model: Model, mode: int, release_enabled: bool | int, observers: tuple[str, ...]
) -> EventTable:
    """The segment's events: its terminal events first (each tank's contact while its particle
    is free, or release while on its wall and, with friction, the start or end of a light
    contact, in tank order, then the stop radius), then the observers named, in OBSERVERS
    order. `release_enabled` is every tank's (True or False) or a bit mask by tank (a
    chattering-guard hold turns off one particle's release)."""
    n_tanks, has_stop = model.n_tanks, model.stop_radius is not None
    if isinstance(release_enabled, bool):
        release_enabled = (1 << n_tanks) - 1 if release_enabled else 0
    rubbing = tuple(bool(model.params[k.tank_param(i) + k.T_CF] > 0.0) for i in range(n_tanks))
    key = (n_tanks, has_stop, mode, release_enabled, observers, rubbing)
    table = _TABLES.get(key)
    if table is None:
        rows: list[tuple[int, float, bool, str, int | None]] = []
        for i in range(n_tanks):
            if not k.on_wall(mode, i):
                rows.append((EV_CONTACT + TANK_KIND * i, 1.0, True, CONTACT, i))
            else:
                if (release_enabled >> i) & 1:
                    rows.append((EV_RELEASE + TANK_KIND * i, 1.0, True, RELEASE, i))
                if rubbing[i]:
                    direction = -1.0 if k.light(mode, i) else 1.0
                    rows.append((EV_LIGHT + TANK_KIND * i, direction, True, LIGHT, i))
        if has_stop:
            rows.append((EV_STOP, -1.0, True, STOP, None))
        watched = [(name, i, direction) for name, i, direction in OBSERVERS if name in observers]
        rows += [(OBS_BASE + i, direction, False, name, None) for name, i, direction in watched]
        table = EventTable(
            kinds=np.array([r[0] for r in rows], dtype=np.int64),
            directions=np.array([r[1] for r in rows], dtype=np.float64),
            terminal=np.array([r[2] for r in rows], dtype=np.bool_),
            first_only=np.array([r[3] in FIRST_ONLY for r in rows], dtype=np.bool_),
            names=tuple(r[3] for r in rows),
            contact=np.array([r[3] == CONTACT for r in rows], dtype=np.bool_),
            tanks=tuple(r[4] for r in rows),
        )
        _TABLES[key] = table
    return table


# --- the event functions ---------------------------------------------------------------
@inlined
def contact_rate(y, p, i):
    """dC/dt = G . rhod_b of tank i: positive while its particle approaches its wall."""
    rho_b, rhod_b, c = k.tank_geometry(y, p, i)
    return k.dot(k.constraint_gradient(c, p, i), rhod_b)


@jitable
def event_value(kind, y, p, u, mode, stop_radius, ws):
    """Event function `kind` at the state y, evaluated from scratch (ws: the kernels' workspace)."""
    base, i = event_base(kind), event_tank(kind)
    if base == EV_CONTACT:
        return k.surface_value(y, p, i)
    if base == EV_RELEASE:
        return k.release_indicator(y, p, u, mode, i, ws)
    if base == EV_LIGHT:
        return k.light_contact_value(y, p, u, mode, i, ws)
    if base == EV_STOP:
        return k.stop_value(y, stop_radius)
    if base == EV_CONTACT_RATE:
        return contact_rate(y, p, i)
    return k.separation_observables(y, p, u, mode, ws)[base - OBS_BASE]


@inlined
def event_values_from(kinds, y, p, stop_radius, a_bm, ws, out, rates, row):
    """Every event function at y into out[row], or a value of the same sign and zeros, and
    each contact event's rate dC/dt into rates[row] (the graze check's).

    a_bm and the workspace ws are what `rhs_into_and_wall` left at this very y in the
    segment's mode: the release indicator is the same expression of them as
    `release_indicator` forms from its own `accelerations` call. Only the signs of node
    values are ever read (roots are located on the dense output with `event_value`), so
    the observers are given without their divisions by d: r.v for sdot and
    d^2 (|v|^2 + r.a) - (r.v)^2 for d(sdot)/dt (d > 0 after t = 0, where the nodes are).
    """
    r = k.vec(y, k.R_BM)
    v = k.vec(y, k.V_BM)
    rv = k.dot(r, v)
    for j in range(kinds.size):
        kind = kinds[j]
        base, i = event_base(kind), event_tank(kind)
        if base == EV_CONTACT:
            out[row, j] = k.surface_value(y, p, i)
            rates[row, j] = contact_rate(y, p, i)
        elif base == EV_RELEASE:
            excess = ws[i, k.WS_TENSION] - p[k.tank_param(i) + k.T_FADH]
            out[row, j] = min(excess, -ws[i, k.WS_C_DDOT_FREE])
        elif base == EV_LIGHT:
            out[row, j] = ws[i, k.WS_TENSION] - p[k.tank_param(i) + k.T_FADH]
        elif kind == EV_STOP:
            out[row, j] = k.stop_value(y, stop_radius)
        elif kind == OBS_BASE + 3:
            out[row, j] = k.dot(k.vec(y, k.DCM), k.vec(p, k.P_XB0))
        elif kind == OBS_BASE + 1:
            out[row, j] = rv
        elif kind == OBS_BASE + 2:
            out[row, j] = k.dot(r, r) * (k.dot(v, v) + k.dot(r, a_bm)) - rv * rv
        else:  # no event of a table (d itself, the contact rate): never watched
            out[row, j] = math.nan


# --- which steps need a closer look -------------------------------------------------------
@inlined
def crosses(g_a, g_b, direction):
    """solve_ivp's find_active_events: a sign change from g_a to g_b in the event's direction."""
    up = g_a <= 0.0 and g_b >= 0.0
    down = g_a >= 0.0 and g_b <= 0.0
    return (up and direction > 0.0) or (down and direction < 0.0) or ((up or down) and direction == 0.0)


@inlined
def sign_changes(values, column):
    """How many times values[:, column] changes sign from one node to the next."""
    n = 0
    for r in range(values.shape[0] - 1):
        if (values[r, column] < 0.0) != (values[r + 1, column] < 0.0):
            n += 1
    return n


@inlined
def has_hump(c_values, column, rates):
    """A maximum of C between two nodes (rate from + to -) with C below zero at both: a possible graze.

    rates[:, column] are dC/dt at the nodes."""
    for r in range(rates.shape[0] - 1):
        peak = rates[r, column] > 0.0 and rates[r + 1, column] <= 0.0
        if peak and c_values[r, column] < 0.0 and c_values[r + 1, column] < 0.0:
            return True
    return False


@inlined
def needs_close_look(node_g, column, is_contact, node_rate):
    """Whether the node values of an event show what its end values cannot: an excursion or a graze."""
    ends_change = (node_g[0, column] < 0.0) != (node_g[LAST_NODE, column] < 0.0)
    if sign_changes(node_g, column) > (1 if ends_change else 0):
        return True
    return is_contact and has_hump(node_g, column, node_rate)
