"""Extreme physical values against the reference engine: what breaks, and where the schema refuses.

Each trial takes the Apollo base scenario (slosh.presets.apollo, converted to SI, shortened
to --duration seconds), changes one physical value, and reports
- whether validation accepts it (the schema's "Accepted ranges", docs/model.md), and
- what the reference engine (SciPy, no compile) does with it: its steps and wall time, or
  the exception, or that it ran past --timeout (the run is in a forked process, killed then).

The engine runs even on what validation refuses: the value is set on an already validated
SI scenario (pydantic does not validate assignment), which is what a schema without the
bound would have handed it. Never the fast engine: its compile takes minutes.

    .venv/bin/python bench/degenerate_inputs.py [--duration 30] [--timeout 15] [--only mass]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time
from collections.abc import Callable

import numpy as np
from pydantic import ValidationError

from slosh.engine import simulate
from slosh.presets.apollo import base_scenario
from slosh.scenario import Scenario

Edit = Callable[[Scenario], None]


def _base(duration: float) -> Scenario:
    data = base_scenario()
    data["duration"] = duration
    return Scenario.model_validate(data).to_si()


def _mass_ratio(r: float, friction: bool = True) -> Edit:
    """m_P = r m_B; C_f scaled with the reduced mass (the friction rate kept), or zero."""

    def edit(s: Scenario) -> None:
        t = s.tanks[0]
        rate = _friction_rate(s)
        t.particle.mass = r * s.spacecraft.mass
        t.friction_coefficient = rate * _reduced_mass(s) if friction else 0.0

    return edit


def _conditioning(k: float) -> Edit:
    """Principal moments (I/k, I, I): a rod, triangle inequality kept."""

    def edit(s: Scenario) -> None:
        i = float(np.trace(np.asarray(s.spacecraft.inertia))) / 3.0
        s.spacecraft.inertia = [[i / k, 0.0, 0.0], [0.0, i, 0.0], [0.0, 0.0, i]]

    return edit


def _inertia_scale(f: float) -> Edit:
    def edit(s: Scenario) -> None:
        s.spacecraft.inertia = [[x * f for x in row] for row in s.spacecraft.inertia]

    return edit


def _reduced_mass(s: Scenario) -> float:
    m_p, m_b = s.tanks[0].particle.mass, s.spacecraft.mass
    return m_p * m_b / (m_p + m_b)


def _friction_rate(s: Scenario) -> float:
    return s.tanks[0].friction_coefficient / _reduced_mass(s)


def _friction(rate: float) -> Edit:
    """C_f = rate x the reduced mass m_P m_B / (m_P + m_B)."""

    def edit(s: Scenario) -> None:
        s.tanks[0].friction_coefficient = rate * _reduced_mass(s)

    return edit


def _particle_speed(v: float) -> Edit:
    def edit(s: Scenario) -> None:
        s.tanks[0].particle.velocity = [0.0, v, 0.0]

    return edit


def _rate(w: float) -> Edit:
    def edit(s: Scenario) -> None:
        s.spacecraft.angular_velocity = [w, w / 2.0, w / 3.0]

    return edit


def _bus_speed(v: float) -> Edit:
    def edit(s: Scenario) -> None:
        u = np.asarray(s.spacecraft.velocity)
        s.spacecraft.velocity = (u / np.linalg.norm(u) * v).tolist()

    return edit


def _tank_scale(f: float) -> Edit:
    """Semi-axes times f, the centre where it was (the particle keeps its normalized place)."""

    def edit(s: Scenario) -> None:
        s.tanks[0].semi_axes = [a * f for a in s.tanks[0].semi_axes]

    return edit


def _aspect(q: float) -> Edit:
    """a1 / a2 = q at the base tank's volume."""

    def edit(s: Scenario) -> None:
        a1, a2 = s.tanks[0].semi_axes
        volume = a1 * a2 * a2
        b2 = (volume / q) ** (1.0 / 3.0)
        s.tanks[0].semi_axes = [q * b2, b2]

    return edit


def _center(d: float) -> Edit:
    def edit(s: Scenario) -> None:
        s.tanks[0].center = [0.0, d, 0.0]

    return edit


def _thrust(f: float) -> Edit:
    def edit(s: Scenario) -> None:
        s.thrusters[0].force = [x * f for x in s.thrusters[0].force]

    return edit


def _torque(f: float) -> Edit:
    def edit(s: Scenario) -> None:
        for t in s.thrusters:
            t.torque = [x * f for x in t.torque]

    return edit


# group -> (what the value is, [(value, edit)])
TRIALS: dict[str, tuple[str, list[tuple[float, Edit]]]] = {
    "mass": (
        "particle mass / bus mass (base 0.81), C_f scaled to keep the friction rate",
        [
            (r, _mass_ratio(r))
            for r in (1e-3, 1e-6, 1e-9, 1e-12, 1e-13, 1e-14, 1e-15, 1e-16, 1e-20, 1e3, 1e4, 1e6, 1e9)
        ],
    ),
    "mass_frictionless": (
        "particle mass / bus mass, C_f = 0",
        [
            (r, _mass_ratio(r, friction=False))
            for r in (1e-9, 1e-12, 1e-13, 1e-14, 1e-15, 1e-16, 1e-18, 1e-20)
        ],
    ),
    "conditioning": (
        "bus inertia I_max / I_min (base 1.8)",
        [(k, _conditioning(k)) for k in (1e2, 1e4, 1e5, 1e6, 1e8, 1e10)],
    ),
    "inertia_scale": (
        "bus inertia x factor (mass kept)",
        [(f, _inertia_scale(f)) for f in (1e-3, 1e-6, 1e-9, 1e-12, 1e3, 1e6, 1e9)],
    ),
    "friction": (
        "friction rate C_f (1/m_P + 1/m_B), 1/s (base 0.063)",
        [(r, _friction(r)) for r in (1e2, 1e3, 3e3, 1e4, 3e4, 1e5, 1e6)],
    ),
    "particle_speed": (
        "particle velocity relative to the tank, m/s",
        [(v, _particle_speed(v)) for v in (10.0, 1e2, 1e3, 1e4, 1e6)],
    ),
    "rate": (
        "bus angular velocity |(w, w/2, w/3)| with w, rad/s",
        [(w, _rate(w)) for w in (1.0, 10.0, 30.0, 100.0, 1e3, 1e4)],
    ),
    "bus_speed": (
        "bus inertial speed, m/s (base 7,900)",
        [(v, _bus_speed(v)) for v in (1e5, 1e6, 1e7, 1e9)],
    ),
    "tank_scale": (
        "tank semi-axes x factor (base a1 1.13 m)",
        [(f, _tank_scale(f)) for f in (1e-2, 1e-3, 1e-4, 1e-6, 1e2, 1e3, 1e4)],
    ),
    "aspect": (
        "tank a1 / a2 at the base volume (base 2.95)",
        [(q, _aspect(q)) for q in (1e-3, 1e-2, 1e2, 1e3, 1e4)],
    ),
    "center": (
        "tank centre distance from b, m (base 0.98)",
        [(d, _center(d)) for d in (1e2, 1e3, 1e4, 1e6, 1e8)],
    ),
    "thrust": (
        "separation thruster force x factor (base 1,780 N on 8,730 kg: 0.2 m/s^2)",
        [(f, _thrust(f)) for f in (1e2, 1e3, 1e4, 1e5, 1e6, 1e8)],
    ),
    "torque": (
        "every thruster torque x factor (base roll 3,470 N m)",
        [(f, _torque(f)) for f in (1e1, 1e2, 1e3, 1e4, 1e6)],
    ),
}


def _validation(scenario: Scenario) -> str:
    try:
        Scenario.model_validate(scenario.model_dump())
    except ValidationError as error:
        e = error.errors()[0]
        return f"refused at {'.'.join(str(p) for p in e['loc'])}"
    return "accepted"


def _run(scenario: Scenario, queue: mp.Queue) -> None:
    started = time.perf_counter()
    try:
        s = simulate(scenario, engine="reference", history=False).summary
        queue.put(
            f"ok {s['steps']} steps, {s['contacts']} contacts, |C| {s['max_constraint_violation']:.1e}, "
            f"end {s['terminated_by']}"
        )
    except Exception as error:
        queue.put(f"{type(error).__name__}: {str(error)[:90]}")
    queue.put(time.perf_counter() - started)


def trial(scenario: Scenario, timeout: float) -> tuple[str, float]:
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    process = ctx.Process(target=_run, args=(scenario, queue))
    started = time.perf_counter()
    process.start()
    process.join(timeout)
    if process.is_alive():
        process.kill()
        process.join()
        return f"still running after {timeout:g} s (killed)", time.perf_counter() - started
    return queue.get(), queue.get()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--timeout", type=float, default=15.0)
    parser.add_argument("--only", nargs="*", default=None, help="groups to run (default: all)")
    args = parser.parse_args()
    base = _base(args.duration)
    outcome, seconds = trial(base, args.timeout)
    print(f"base (Apollo, {args.duration:g} s, SI): {outcome} [{seconds:.2f} s]")
    for group, (what, cases) in TRIALS.items():
        if args.only and group not in args.only:
            continue
        print(f"\n{group}: {what}")
        for value, edit in cases:
            scenario = base.model_copy(deep=True)
            edit(scenario)
            outcome, seconds = trial(scenario, args.timeout)
            print(f"  {value:>8g}  {_validation(scenario):<42} {outcome} [{seconds:.2f} s]", flush=True)


if __name__ == "__main__":
    main()
