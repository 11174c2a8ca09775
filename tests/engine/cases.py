"""Scenario documents for the engine tests: small, SI, each with one purpose."""

from __future__ import annotations

import copy

import numpy as np

from slosh.presets import get_preset

IDENTITY = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]


def rotation(axis: list[float], angle: float) -> list[list[float]]:
    """A DCM (rows: body axes in the inertial frame) for a rotation about `axis`."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    R = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    return R.T.tolist()


def isolated(duration: float = 60.0, friction: float = 0.0, restitution: float = 0.0) -> dict:
    """No gravity, no thrust: a tumbling bus with an offset, tilted tank and a moving particle.

    The particle starts free, hits the wall, slides (and with e > 0 bounces), so the
    conservation checks see free flight, impacts and sliding in one run.
    """
    return {
        "units": "si",
        "duration": duration,
        "gravity": {"mu": 0.0},
        "spacecraft": {
            "mass": 5000.0,
            "inertia": [[12000.0, -200.0, 500.0], [-200.0, 18000.0, -300.0], [500.0, -300.0, 16000.0]],
            "position": [100.0, -50.0, 20.0],
            "velocity": [1.5, -0.3, 0.2],
            "attitude": rotation([0.3, -0.5, 0.8], 0.7),
            "angular_velocity": [0.25, -0.12, 0.31],
        },
        "tanks": [
            {
                "center": [0.4, 1.1, -0.3],
                "orientation": rotation([1.0, 2.0, -0.5], 0.4),
                "semi_axes": [1.6, 0.7],
                "friction_coefficient": friction,
                "restitution": restitution,
                "adhesion_force": 0.0,
                "particle": {"mass": 900.0, "position": [0.3, -0.2, 0.1], "velocity": [0.6, 0.25, -0.4]},
            }
        ],
        "thrusters": [],
        "schedule": [],
        "output": {"interval": 0.5},
    }


def thrust_from_rest(duration: float = 6.0) -> dict:
    """Gravity off, constant thrust along -x through b, particle at rest on the tank axis.

    Relative to the tank the particle then moves as s_x = x0 + (F / 2 m_B) t^2 (no
    torque, no rotation) until it reaches the forward end at s_x = a1.
    """
    return {
        "units": "si",
        "duration": duration,
        "gravity": {"mu": 0.0},
        "spacecraft": {
            "mass": 4000.0,
            "inertia": [[9000.0, 0.0, 0.0], [0.0, 15000.0, 0.0], [0.0, 0.0, 14000.0]],
            "position": [0.0, 0.0, 0.0],
            "velocity": [0.0, 0.0, 0.0],
            "attitude": IDENTITY,
        },
        "tanks": [
            {
                "center": [0.0, 0.9, 0.0],
                "semi_axes": [1.5, 0.6],
                "friction_coefficient": 50.0,
                "particle": {"mass": 700.0, "position": [-0.5, 0.0, 0.0]},
            }
        ],
        "thrusters": [{"name": "main", "force": [-1800.0, 0.0, 0.0], "torque": [0.0, 0.0, 0.0]}],
        "schedule": [{"thruster": "main", "on": 0.0, "off": duration}],
        "output": {"interval": 0.25},
    }


def accelerating_frame(
    duration: float, position, velocity, restitution: float = 0.0, accel: float = 1.0, interval: float = 0.01
) -> dict:
    """A unit spherical tank in a bus 1e12 times heavier than the particle, thrust along +x.

    The bus is then an ideal accelerating frame: the particle feels a pseudo-force
    -accel x (accel = F / m_B) and nothing rotates, so a free particle moves on the
    parabola s0 + v0 t - accel t^2 x / 2, which DOP853 integrates exactly.
    """
    heavy = 1e12
    return {
        "units": "si",
        "duration": duration,
        "gravity": {"mu": 0.0},
        "spacecraft": {
            "mass": heavy,
            "inertia": [[heavy, 0.0, 0.0], [0.0, heavy, 0.0], [0.0, 0.0, heavy]],
            "position": [0.0, 0.0, 0.0],
            "velocity": [0.0, 0.0, 0.0],
            "attitude": IDENTITY,
        },
        "tanks": [
            {
                "center": [0.0, 0.0, 0.0],
                "semi_axes": [1.0, 1.0],
                "friction_coefficient": 0.0,
                "restitution": restitution,
                "particle": {"mass": 1.0, "position": list(position), "velocity": list(velocity)},
            }
        ],
        "thrusters": [{"name": "push", "force": [accel * heavy, 0.0, 0.0], "torque": [0.0, 0.0, 0.0]}],
        "schedule": [{"thruster": "push", "on": 0.0, "off": duration}],
        "output": {"interval": interval},
    }


def loop_the_loop(v0_squared_over_AR: float = 2.6) -> dict:
    """A particle sliding round the inside of a spherical tank in a uniform field.

    In the `accelerating_frame` (R = 1, A = 1) the particle starts at s = (-R, 0, 0),
    pressed outward, moving along +y with speed v0, and climbs the wall. Frictionless, it
    leaves where v^2 = A R cos(phi), i.e. at cos(phi*) = (v0^2 - 2 A R) / (3 A R): the
    classic loop-the-loop.
    """
    R, A = 1.0, 1.0
    v0 = float(np.sqrt(v0_squared_over_AR * A * R))
    return accelerating_frame(3.0, [-R, 0.0, 0.0], [0.0, v0, 0.0], accel=A, interval=0.5)


def apollo(duration: float, **changes) -> dict:
    """The Apollo preset's base scenario, shortened; `changes` are dotted-path edits."""
    data = copy.deepcopy(get_preset("apollo-sm-jettison")["scenario"])
    data["duration"] = duration
    for path, value in changes.items():
        node = data
        keys = path.split(".")
        for key in keys[:-1]:
            node = node[int(key)] if key.isdigit() else node[key]
        node[int(keys[-1]) if keys[-1].isdigit() else keys[-1]] = value
    return data


# Four different tanks for the several-tank cases: centre (body), orientation, semi-axes,
# particle mass, its start in tank coordinates and its velocity relative to the tank.
_TANKS = (
    ([0.4, 1.1, -0.3], ([1.0, 2.0, -0.5], 0.4), [1.6, 0.7], 900.0, [0.3, -0.2, 0.1], [0.6, 0.25, -0.4]),
    ([-0.8, -1.2, 0.5], ([0.2, -1.0, 0.7], 1.1), [1.1, 0.9], 450.0, [-0.4, 0.3, -0.2], [-0.5, 0.4, 0.3]),
    ([1.5, -0.2, 1.0], ([-0.6, 0.3, 1.0], 2.0), [0.8, 0.5], 300.0, [0.1, 0.2, 0.1], [0.3, -0.6, 0.2]),
    ([-1.4, 0.6, -1.1], ([1.0, 0.0, 0.3], 0.9), [1.3, 0.6], 650.0, [0.5, 0.0, -0.2], [-0.2, -0.3, 0.5]),
)


def several_tanks(n: int, duration: float = 40.0, friction: float = 0.0, restitution: float = 0.0) -> dict:
    """`isolated` with n of four different tanks: no gravity, no thrust, a tumbling bus.

    Each particle starts free and moving, hits its wall, slides (with e > 0 bounces), while
    the others do the same in their own tanks: the conservation checks see several
    particles free, on their walls and in between at once.
    """
    data = isolated(duration, friction, restitution)
    data["tanks"] = [
        {
            "center": center,
            "orientation": rotation(*orientation),
            "semi_axes": semi_axes,
            "friction_coefficient": friction,
            "restitution": restitution,
            "adhesion_force": 0.0,
            "particle": {"mass": mass, "position": position, "velocity": velocity},
        }
        for center, orientation, semi_axes, mass, position, velocity in _TANKS[:n]
    ]
    return data


def eight_tanks(duration: float = 10.0, friction: float = 60.0) -> dict:
    """The cap: `several_tanks(4)`'s tanks and, opposite each through the bus's centre of mass,
    a copy half as heavy whose particle moves the other way."""
    data = several_tanks(4, duration, friction)
    copies = []
    for tank in data["tanks"]:
        copy_ = copy.deepcopy(tank)
        copy_["center"] = [-c for c in tank["center"]]
        copy_["particle"]["mass"] = tank["particle"]["mass"] / 2
        copy_["particle"]["velocity"] = [-v for v in tank["particle"]["velocity"]]
        copies.append(copy_)
    data["tanks"] += copies
    return data


def mirrored_pair(duration: float = 30.0, friction: float = 80.0, restitution: float = 0.0) -> dict:
    """Two identical tanks placed mirror-symmetrically about the bus's x-z plane.

    The bus's inertia and every initial condition share that symmetry (spin about body y
    only, velocities in the plane, the particles each other's mirror images), and the
    thrust lies in the plane, so the motion keeps it: r_bm,y = 0, omega_x = omega_z = 0, and
    each particle the mirror image of the other, both hitting and leaving their walls at
    the same instants.
    """

    def tank(side: float) -> dict:
        return {
            "center": [0.3, side * 1.4, 0.2],
            "semi_axes": [1.2, 0.6],
            "friction_coefficient": friction,
            "restitution": restitution,
            "particle": {
                "mass": 600.0,
                "position": [0.2, side * 0.1, -0.1],
                "velocity": [-0.3, side * 0.4, 0.2],
            },
        }

    return {
        "units": "si",
        "duration": duration,
        "gravity": {"mu": 0.0},
        "spacecraft": {
            "mass": 5000.0,
            "inertia": [[12000.0, 0.0, 500.0], [0.0, 18000.0, 0.0], [500.0, 0.0, 16000.0]],
            "position": [100.0, 0.0, 20.0],
            "velocity": [1.5, 0.0, 0.2],
            "attitude": IDENTITY,
            "angular_velocity": [0.0, 0.2, 0.0],
        },
        "tanks": [tank(1.0), tank(-1.0)],
        "thrusters": [{"name": "aft", "force": [-800.0, 0.0, 0.0], "torque": [0.0, 150.0, 0.0]}],
        "schedule": [{"thruster": "aft", "on": 0.0, "off": 8.0}],
        "output": {"interval": 0.1},
    }
