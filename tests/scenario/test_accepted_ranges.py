"""Accepted ranges (docs/model.md): each bound refuses a value just outside it and accepts one
just inside, the error naming the field and stating the bound, in the scenario's units; the
presets pass; a grid level or a dispersion outside a bound is a 422 naming it."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable

import numpy as np
import pytest
from pydantic import ValidationError

from slosh.app import create_app
from slosh.presets import get_preset, preset_names
from slosh.scenario import Scenario
from slosh.scenario import schema as s
from slosh.scenario.units import FT_M, LBF_N, LBM_KG
from slosh.settings import Settings
from tests.service_helpers import InProcess, short_scenario

# Just outside and just inside a bound, relatively: far above round-off, far below any margin.
EPS = 1e-6


def apollo() -> dict:
    """The Apollo base case: English units, bus 10,650 lbm, particle 8,600 lbm."""
    return copy.deepcopy(get_preset("apollo-sm-jettison")["scenario"])


def _smallest_moment_si(data: dict) -> float:
    return float(np.linalg.eigvalsh(np.asarray(data["spacecraft"]["inertia"]))[0]) * LBM_KG * FT_M**2


def _total_mass_si(data: dict) -> float:
    return (data["spacecraft"]["mass"] + sum(t["particle"]["mass"] for t in data["tanks"])) * LBM_KG


def _bus_light(data: dict, f: float) -> None:
    data["spacecraft"]["mass"] = s.MIN_BUS_MASS / LBM_KG / f
    for tank in data["tanks"]:  # the particle scaled with it: its mass ratio kept
        tank["particle"]["mass"] = data["spacecraft"]["mass"]
        tank["friction_coefficient"] = 0.0
    data["thrusters"] = data["schedule"] = []


def _bus_heavy(data: dict, f: float) -> None:
    data["spacecraft"]["mass"] = m = s.MAX_BUS_MASS / LBM_KG * f
    data["spacecraft"]["inertia"] = [[m, 0, 0], [0, m, 0], [0, 0, m]]  # 1 ft of gyration: within its bound
    data["tanks"][0]["particle"]["mass"] = data["spacecraft"]["mass"]


def _mass_low(data: dict, f: float) -> None:
    data["tanks"][0]["friction_coefficient"] = 0.0  # else the friction rate refuses it first
    data["tanks"][0]["particle"]["mass"] = s.MIN_MASS_RATIO * data["spacecraft"]["mass"] / f


def _mass_high(data: dict, f: float) -> None:
    data["tanks"][0]["particle"]["mass"] = s.MAX_MASS_RATIO * data["spacecraft"]["mass"] * f


def _conditioning(data: dict, f: float) -> None:
    big = 5.0e5
    data["spacecraft"]["inertia"] = [[big / (s.MAX_INERTIA_CONDITIONING * f), 0, 0], [0, big, 0], [0, 0, big]]
    for thruster in data["thrusters"]:  # a torque on the slender axis would be refused on its own
        thruster["torque"] = [0.0, 0.0, 0.0]


def _friction(data: dict, f: float) -> None:
    m_p, m_b = data["tanks"][0]["particle"]["mass"], data["spacecraft"]["mass"]
    data["tanks"][0]["friction_coefficient"] = s.MAX_FRICTION_RATE / (1 / m_p + 1 / m_b) * f


def _rate(data: dict, f: float) -> None:
    w = s.MAX_ANGULAR_RATE * f / math.sqrt(3.0)
    data["spacecraft"]["angular_velocity"] = [w, -w, w]


def _bus_speed(data: dict, f: float) -> None:
    v = np.asarray(data["spacecraft"]["velocity"])
    data["spacecraft"]["velocity"] = (v / np.linalg.norm(v) * s.MAX_BUS_SPEED / FT_M * f).tolist()


def _particle_speed(data: dict, f: float) -> None:
    data["tanks"][0]["particle"]["velocity"] = [0.0, 0.0, s.MAX_PARTICLE_SPEED / FT_M * f]


def _semi_axis_low(data: dict, f: float) -> None:
    data["tanks"][0]["semi_axes"][1] = s.MIN_SEMI_AXIS / FT_M / f


def _semi_axis_high(data: dict, f: float) -> None:
    data["tanks"][0]["semi_axes"][0] = s.MAX_SEMI_AXIS / FT_M * f


def _center(data: dict, f: float) -> None:
    d = s.MAX_TANK_DISTANCE / FT_M * f / math.sqrt(2.0)
    data["tanks"][0]["center"] = [d, 0.0, -d]


def _thrust(data: dict, f: float) -> None:
    data["thrusters"][0]["force"] = [-s.MAX_THRUST_ACCELERATION * _total_mass_si(data) / LBF_N * f, 0.0, 0.0]


def _torque(data: dict, f: float) -> None:
    data["thrusters"][1]["torque"] = [
        s.MAX_ANGULAR_ACCELERATION * _smallest_moment_si(data) / (LBF_N * FT_M) * f,
        0,
        0,
    ]


def _gyration(radius_m: float) -> Callable[[dict], None]:
    def change(data: dict) -> None:
        moment = data["spacecraft"]["mass"] * (radius_m / FT_M) ** 2
        data["spacecraft"]["inertia"] = [[moment, 0, 0], [0, moment, 0], [0, 0, moment]]
        for thruster in data["thrusters"]:  # a torque on a tiny inertia is refused on its own
            thruster["torque"] = [0.0, 0.0, 0.0]

    return change


def _gyration_low(data: dict, f: float) -> None:
    _gyration(s.MIN_GYRATION_RADIUS / f)(data)


def _gyration_high(data: dict, f: float) -> None:
    _gyration(s.MAX_GYRATION_RADIUS * f)(data)


def _far(data: dict, f: float) -> None:
    data["spacecraft"]["position"] = [s.MAX_POSITION / FT_M * f, 0.0, 0.0]


def _mu(data: dict, f: float) -> None:
    data["gravity"]["mu"] = s.MAX_MU / FT_M**3 * f
    data["spacecraft"]["position"] = [0.5 * s.MAX_POSITION / FT_M, 0.0, 0.0]  # weak gravity there


def _near(data: dict, f: float) -> None:
    mu_si = data["gravity"]["mu"] * FT_M**3
    data["spacecraft"]["position"] = [math.sqrt(mu_si / s.MAX_START_GRAVITY) / FT_M / f, 0.0, 0.0]


def _aspect(data: dict, f: float) -> None:
    a2 = 5e-4 / FT_M  # a1 = 50 m at the bound: both semi-axes within theirs
    data["tanks"][0]["semi_axes"] = [a2 * s.MAX_TANK_ASPECT * f, a2]


def _adhesion(data: dict, f: float) -> None:
    m_p = data["tanks"][0]["particle"]["mass"] * LBM_KG
    data["tanks"][0]["adhesion_force"] = s.MAX_ADHESION_ACCELERATION * m_p / LBF_N * f


def _density(data: dict, f: float) -> None:
    data["tanks"][0] = copy.deepcopy(get_preset("apollo-sm-two-tank")["scenario"]["tanks"][0])
    data["tanks"][0]["density"] = s.MAX_DENSITY / (LBM_KG / FT_M**3) * f


# name -> (the edit, given the factor past the bound (> 1 outside); its loc; words of its error)
BOUNDS: dict[str, tuple[Callable[[dict, float], None], tuple, list[str]]] = {
    "bus too light": (
        _bus_light,
        ("spacecraft", "mass"),
        ["spacecraft.mass", f"{s.MIN_BUS_MASS / LBM_KG:.4g} lbm"],
    ),
    "bus too heavy": (
        _bus_heavy,
        ("spacecraft", "mass"),
        ["spacecraft.mass", f"{s.MAX_BUS_MASS / LBM_KG:.4g} lbm"],
    ),
    "particle too light": (_mass_low, ("tanks", 0, "particle", "mass"), ["particle.mass", "1e-13", "lbm"]),
    "particle too heavy": (_mass_high, ("tanks", 0, "particle", "mass"), ["particle.mass", "1e+04", "lbm"]),
    "bus too slender": (_conditioning, ("spacecraft", "inertia"), ["times the smallest", "1e+05"]),
    "friction too fast": (
        _friction,
        ("tanks", 0, "friction_coefficient"),
        ["friction_coefficient", "1e+04 /s", "lbm/s"],
    ),
    "spinning too fast": (_rate, ("spacecraft", "angular_velocity"), ["angular_velocity", "100 rad/s"]),
    "bus too fast": (
        _bus_speed,
        ("spacecraft", "velocity"),
        ["spacecraft.velocity", f"{s.MAX_BUS_SPEED / FT_M:.4g} ft/s"],
    ),
    "particle too fast": (
        _particle_speed,
        ("tanks", 0, "particle", "velocity"),
        ["particle.velocity", f"{s.MAX_PARTICLE_SPEED / FT_M:.4g} ft/s"],
    ),
    "tank too small": (
        _semi_axis_low,
        ("tanks", 0, "semi_axes"),
        ["semi_axes", f"{s.MIN_SEMI_AXIS / FT_M:.4g} ft"],
    ),
    "tank too big": (
        _semi_axis_high,
        ("tanks", 0, "semi_axes"),
        ["semi_axes", f"{s.MAX_SEMI_AXIS / FT_M:.4g} ft"],
    ),
    "tank too far": (_center, ("tanks", 0, "center"), ["center", f"{s.MAX_TANK_DISTANCE / FT_M:.4g} ft"]),
    "thrust too strong": (_thrust, ("thrusters", 0, "force"), ["thrusters[0].force", "1000 m/s^2", "lbf"]),
    "torque too strong": (
        _torque,
        ("thrusters", 1, "torque"),
        ["thrusters[1].torque", "100 rad/s^2", "ft*lbf"],
    ),
    "bus too compact": (_gyration_low, ("spacecraft", "inertia"), ["radius of gyration", "ft"]),
    "bus too spread": (_gyration_high, ("spacecraft", "inertia"), ["radius of gyration", "ft"]),
    "bus too far": (
        _far,
        ("spacecraft", "position"),
        ["spacecraft.position", f"{s.MAX_POSITION / FT_M:.4g} ft"],
    ),
    "mu too big": (_mu, ("gravity", "mu"), ["gravity.mu", "ft^3/s^2"]),
    "gravity too strong": (_near, ("spacecraft", "position"), ["mu / |r|^2", "1000 m/s^2", "ft"]),
    "tank too slender": (_aspect, ("tanks", 0, "semi_axes"), ["aspect", "1e+05"]),
    "adhesion too strong": (
        _adhesion,
        ("tanks", 0, "adhesion_force"),
        ["adhesion_force", "1e+04 m/s^2", "lbf"],
    ),
    "liquid too dense": (_density, ("tanks", 0, "density"), ["density", "lbm/ft^3"]),
}


@pytest.mark.parametrize("name", list(BOUNDS))
def test_a_value_just_outside_a_bound_is_refused_naming_the_field_and_the_bound(name):
    change, loc, words = BOUNDS[name]
    data = apollo()
    change(data, 1.0 + EPS)
    with pytest.raises(ValidationError) as info:
        Scenario.model_validate(data)
    [error] = info.value.errors()
    assert error["loc"] == loc, error
    for word in words:
        assert word in error["msg"], (word, error["msg"])


@pytest.mark.parametrize("name", list(BOUNDS))
def test_a_value_just_inside_a_bound_is_accepted(name):
    change, _, _ = BOUNDS[name]
    data = apollo()
    change(data, 1.0 - EPS)
    Scenario.model_validate(data)


def test_an_si_scenario_is_held_to_the_same_bound_stated_in_si():
    data = Scenario.model_validate(apollo()).to_si().model_dump(mode="json")
    data["tanks"][0]["particle"]["velocity"] = [0.0, s.MAX_PARTICLE_SPEED * (1 + EPS), 0.0]
    with pytest.raises(ValidationError, match=r"above 300 m/s"):
        Scenario.model_validate(data)
    data["tanks"][0]["particle"]["velocity"] = [0.0, s.MAX_PARTICLE_SPEED * (1 - EPS), 0.0]
    Scenario.model_validate(data)


def test_the_issue_case_a_particle_of_1e_20_lbm_is_refused():
    """Issue 21: this scenario was accepted and hung the fast engine (its friction rate ~1e23 /s)."""
    data = apollo()
    data["tanks"][0]["particle"]["mass"] = 1e-20
    with pytest.raises(ValidationError) as info:
        Scenario.model_validate(data)
    assert info.value.errors()[0]["loc"] == ("tanks", 0, "particle", "mass")
    data["tanks"][0]["friction_coefficient"] = 0.0
    data["tanks"][0]["particle"]["mass"] = 1e-10  # ratio 9e-15: the mass ratio alone refuses it
    with pytest.raises(ValidationError, match="is outside"):
        Scenario.model_validate(data)


@pytest.mark.parametrize(
    ("moments", "ok"),
    [((1.0, 1.0, 2.0), True), ((1.0, 1.0, 2.0 * (1 + 1e-8)), False), ((0.0, 1.0, 1.0), False)],
    ids=["triangle-equality", "triangle-just-broken", "semi-definite"],
)
def test_the_inertia_triangle_inequality_and_positive_definiteness(moments, ok):
    """Equality passes, 1e-8 past it fails (the tolerance is 1e-9). A zero moment is refused by
    the positive-definiteness check and, were that gone, by the conditioning bound; a negative
    one breaks the sorted triangle inequality as well (I1 >= I3 - I2 >= 0)."""
    data = apollo()
    data["spacecraft"]["inertia"] = np.diag(np.asarray(moments) * 1e5).tolist()
    for thruster in data["thrusters"]:
        thruster["torque"] = [0.0, 0.0, 0.0]
    if ok:
        Scenario.model_validate(data)
        return
    with pytest.raises(ValidationError) as info:
        Scenario.model_validate(data)
    assert info.value.errors()[0]["loc"] == ("spacecraft", "inertia")


def test_semi_axes_computed_from_geometry_are_held_to_the_bounds_too():
    data = copy.deepcopy(get_preset("apollo-sm-two-tank")["scenario"])
    data["tanks"][0]["geometry"] = {"kind": "sphere", "radius": 1e-4}  # ft: a 0.03-mm tank, 850 lbm
    data["tanks"][0].pop("density")
    data["tanks"][0]["fill_ratio"] = 0.5
    with pytest.raises(ValidationError) as info:
        Scenario.model_validate(data)
    [error] = info.value.errors()
    assert error["loc"] == ("tanks", 0, "semi_axes") and "computed from geometry" in error["msg"]


@pytest.mark.parametrize("name", preset_names())
def test_every_preset_is_inside_every_bound(name):
    Scenario.model_validate(get_preset(name)["scenario"])


# ----- through the service: a grid level or a dispersion outside a bound ----------------------


@pytest.fixture
def local(tmp_path) -> InProcess:
    return InProcess(create_app(Settings(db=str(tmp_path / "slosh.db"), workers=0)))


def test_a_grid_level_outside_a_bound_is_a_422_naming_the_level_and_the_field(local):
    grid = {"factors": [{"name": "wx", "path": "spacecraft.angular_velocity.0", "values": [0.0, 1.5e2]}]}
    r = local.post("/v1/sweeps", json={"scenario": short_scenario(), "grid": grid})
    assert r.status_code == 422, r.text
    (error,) = r.json()["errors"]
    assert error["loc"] == ["body", "grid", "factors", 0, "values", 1]
    assert "spacecraft.angular_velocity: " in error["msg"] and "100 rad/s" in error["msg"]
    assert local.get("/v1/sweeps").json()["sweeps"] == []


def test_a_levels_factor_breaking_a_cross_field_bound_names_its_level(local):
    """The friction rate depends on C_f and both masses: the level that sets them is blamed."""
    light = {"tanks.0.particle.mass": 0.01, "tanks.0.friction_coefficient": 300.0}  # 3e4 /s
    grid = {
        "factors": [
            {
                "name": "fill",
                "levels": [
                    {"label": "full", "set": {"tanks.0.particle.mass": 8600.0}},
                    {"label": "drop", "set": light},
                ],
            }
        ]
    }
    r = local.post("/v1/sweeps", json={"scenario": short_scenario(), "grid": grid})
    assert r.status_code == 422, r.text
    (error,) = r.json()["errors"]
    assert error["loc"][:5] == ["body", "grid", "factors", 0, "levels"] and error["loc"][5] == 1
    assert "'drop'" in error["msg"] and "tanks.0.friction_coefficient: " in error["msg"]


def test_a_normal_that_can_reach_a_bound_is_refused_at_its_extreme_quantile(local):
    """As today for any invalid draw: a normal is checked at 6 standard deviations."""
    dispersions = {
        "seed": 1,
        "samples": 4,
        "variables": [
            {
                "name": "wx",
                "path": "spacecraft.angular_velocity.0",
                "distribution": {"kind": "normal", "mean": 0.0, "std": 20.0},  # 6 sigma: 120 rad/s
            }
        ],
    }
    r = local.post("/v1/sweeps", json={"scenario": short_scenario(), "dispersions": dispersions})
    assert r.status_code == 422, r.text
    (error,) = r.json()["errors"]
    assert error["loc"] == ["body", "dispersions", "variables", 0, "distribution"]
    assert "spacecraft.angular_velocity" in error["msg"] and "100 rad/s" in error["msg"]
    assert local.get("/v1/sweeps").json()["sweeps"] == []
