"""Tank sizing (slosh.scenario.tank_sizing, docs/model.md "Tank sizing"): the semi-axes from a
capsule's or sphere's geometry and fill, against closed forms; and a scenario tank given that way.

Each closed form below is derived independently of the module's own formulas (a hemisphere's
centroid 3R/8 from its base, a half disk's 4R/(3 pi) from its diameter, the cylinder's linear
volume), so that a wrong constant or piece there fails here.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from pydantic import ValidationError

from slosh.presets import get_preset
from slosh.scenario import Scenario, nominal_scenario
from slosh.scenario import tank_sizing as ts
from slosh.scenario.fields import field_kind, field_unit
from slosh.scenario.units import to_si_factor

FILLS = [1e-9, 1e-4, 0.01, 0.1, 0.25, 0.4, 0.5, 0.6, 0.75, 0.9, 0.99, 1 - 1e-6]
SHAPES = [(1.0, 0.0), (1.0, 0.5), (2.0, 8.0), (0.3, 3.7), (1.5, 40.0)]  # (R, L)


# ----- closed forms --------------------------------------------------------------------------


@pytest.mark.parametrize("f", FILLS)
@pytest.mark.parametrize("R", [1.0, 0.01, 37.5])
def test_a_sphere_has_equal_semi_axes(R, f):
    a1, a2 = ts.semi_axes(R, 0.0, f)
    assert a1 == pytest.approx(a2, rel=1e-12, abs=0.0)
    # and its liquid height is the same standing and lying
    assert ts.standing_liquid(R, 0.0, f)[0] == pytest.approx(ts.lying_liquid(R, 0.0, f)[0], rel=1e-12)


def test_a_half_disk_has_its_centroid_4r_over_3pi_from_the_diameter():
    for R in (1.0, 0.25, 12.0):
        area, centroid = ts.circular_segment(R, R)
        assert area == pytest.approx(math.pi * R * R / 2, rel=1e-15)
        assert centroid == pytest.approx(4 * R / (3 * math.pi), rel=1e-14)


@pytest.mark.parametrize("R, L", [(1.0, 3.0), (2.0, 8.0), (0.5, 0.1)])
def test_a_half_full_lying_capsule(R, L):
    """Half full, the surface is at the axis: a half cylinder (4R/(3 pi)) plus a hemisphere
    pair (3R/8), volume-weighted."""
    depth, a2 = ts.lying_liquid(R, L, 0.5)
    half_cylinder, half_sphere = math.pi * R * R * L / 2, 2 * math.pi * R**3 / 3
    expected = (half_cylinder * 4 * R / (3 * math.pi) + half_sphere * 3 * R / 8) / (
        half_cylinder + half_sphere
    )
    assert depth == pytest.approx(R, rel=1e-14)
    assert a2 == pytest.approx(expected, rel=1e-13)


def test_a_long_half_full_lying_capsule_tends_to_the_half_cylinder():
    R = 1.0
    _, a2 = ts.lying_liquid(R, 1e6 * R, 0.5)
    assert a2 == pytest.approx(4 * R / (3 * math.pi), rel=1e-6)


@pytest.mark.parametrize("R, L", [(1.0, 0.0), (1.0, 2.0), (2.0, 8.0), (0.3, 3.7)])
def test_liquid_filling_the_bottom_hemisphere_is_3r_over_8_below_its_base(R, L):
    f = (2 * math.pi * R**3 / 3) / ts.tank_volume(R, L)
    height, a1 = ts.standing_liquid(R, L, f)
    assert height == pytest.approx(R, rel=1e-14)
    assert a1 == pytest.approx(L / 2 + 3 * R / 8, rel=1e-14)


@pytest.mark.parametrize("f", [0.3, 0.45, 0.6, 0.7])
def test_standing_liquid_in_the_cylinder_rises_linearly(f):
    R, L = 1.5, 10.0  # hemisphere 2/3 pi R^3 = 7.07 < 0.3 V
    height, a1 = ts.standing_liquid(R, L, f)
    cap = 2 * math.pi * R**3 / 3
    hy = (f * ts.tank_volume(R, L) - cap) / (math.pi * R * R)  # cylinder part's height
    assert height == pytest.approx(R + hy, rel=1e-14)
    moment = cap * (L / 2 + 3 * R / 8) + math.pi * R * R * hy * (L / 2 - hy / 2)
    assert a1 == pytest.approx(moment / (cap + math.pi * R * R * hy), rel=1e-13)


def test_tank_volume():
    assert ts.tank_volume(2.0, 0.0) == pytest.approx(4 / 3 * math.pi * 8, rel=1e-15)
    assert ts.tank_volume(1.0, 3.0) == pytest.approx(math.pi * 3 + 4 / 3 * math.pi, rel=1e-15)


def test_the_series_of_x_minus_sin_x_joins_the_direct_formula():
    for x in (1e-8, 1e-3, 0.1, 0.49, 0.5, 0.51, 2.0):
        exact = float(sum((-1) ** k * x ** (2 * k + 3) / math.factorial(2 * k + 3) for k in range(30)))
        assert ts._x_minus_sin(x) == pytest.approx(exact, rel=1e-14), x


# ----- limits, monotonicity, scale ---------------------------------------------------------


@pytest.mark.parametrize("R, L", SHAPES)
def test_fill_to_zero_gives_the_tanks_extreme_extent(R, L):
    a1, a2 = ts.semi_axes(R, L, 1e-12)
    assert a1 == pytest.approx(L / 2 + R, rel=1e-5)
    assert a2 == pytest.approx(R, rel=1e-5)
    a1, a2 = ts.semi_axes(R, L, 1e-300)  # as near the limit as a float gets
    assert a1 == pytest.approx(L / 2 + R, rel=1e-14)
    assert a2 == pytest.approx(R, rel=1e-14)


@pytest.mark.parametrize("R, L", SHAPES)
def test_fill_to_one_shrinks_the_ellipsoid_to_the_centre(R, L):
    """Near full, a is (1 - f) times the tank's extent: the empty space, a thin cap of height
    of order sqrt(1 - f), sits at the tank's extreme (relative error of that order)."""
    for eps in (1e-6, 1e-12, 1e-15):
        a1, a2 = ts.semi_axes(R, L, 1 - eps)
        e = 1 - (1 - eps)  # the float's own 1 - f
        assert a1 == pytest.approx(e * (L / 2 + R), rel=2 * math.sqrt(e))
        assert a2 == pytest.approx(e * R, rel=2 * math.sqrt(e))
        assert a1 > 0 and a2 > 0


@pytest.mark.parametrize("R, L", SHAPES)
def test_the_symmetry_of_the_two_halves(R, L):
    for f in (0.1, 0.3, 0.45):
        a1, a2 = ts.semi_axes(R, L, f)
        b1, b2 = ts.semi_axes(R, L, 1 - f)
        assert (1 - f) * b1 == pytest.approx(f * a1, rel=1e-13)
        assert (1 - f) * b2 == pytest.approx(f * a2, rel=1e-13)
        h, _ = ts.standing_liquid(R, L, f)
        assert ts.standing_liquid(R, L, 1 - f)[0] == pytest.approx(L + 2 * R - h, rel=1e-13)


@pytest.mark.parametrize("R, L", SHAPES)
def test_the_semi_axes_decrease_as_the_tank_fills(R, L):
    fills = np.concatenate([np.geomspace(1e-10, 0.5, 60), 1 - np.geomspace(0.5, 1e-10, 60)[1:]])
    axes = np.array([ts.semi_axes(R, L, float(f)) for f in fills])
    assert np.all(np.diff(axes[:, 0]) < 0) and np.all(np.diff(axes[:, 1]) < 0)
    assert np.all(axes[:, 0] <= (L / 2 + R) * (1 + 1e-15)) and np.all(axes[:, 1] <= R * (1 + 1e-15))
    heights = np.array([ts.standing_liquid(R, L, float(f))[0] for f in fills])
    depths = np.array([ts.lying_liquid(R, L, float(f))[0] for f in fills])
    assert np.all(np.diff(heights) > 0) and np.all(np.diff(depths) > 0)


def test_sizing_is_scale_free():
    for f in (0.05, 0.5, 0.8):
        a1, a2 = ts.semi_axes(1.2, 4.4, f)
        for k in (0.3048, 1e-3, 1e4):
            b1, b2 = ts.semi_axes(1.2 * k, 4.4 * k, f)
            assert (b1, b2) == pytest.approx((a1 * k, a2 * k), rel=1e-14)


@pytest.mark.parametrize("f", [0.0, 1.0, -0.1, 1.5, math.nan, math.inf])
def test_a_fill_outside_zero_to_one_is_refused(f):
    with pytest.raises(ts.SizingInputError) as error:
        ts.semi_axes(1.0, 2.0, f)
    assert error.value.field == "fill_ratio"


@pytest.mark.parametrize(
    "R, L, field",
    [(0.0, 1.0, "radius"), (-1.0, 1.0, "radius"), (math.inf, 1.0, "radius"), (1e200, 0.0, "radius"),
     (1.0, -1.0, "cylinder_length"), (1.0, math.nan, "cylinder_length"), (1.0, 1e7, "cylinder_length")],
)  # fmt: skip
def test_a_geometry_that_cannot_be_sized_is_refused_naming_it(R, L, field):
    with pytest.raises(ts.SizingInputError) as error:
        ts.semi_axes(R, L, 0.5)
    assert error.value.field == field


# ----- quadrature against the closed forms -------------------------------------------------


@pytest.mark.parametrize("R, L", SHAPES)
def test_lying_quadrature_agrees_with_the_closed_form(R, L):
    for f in FILLS:
        d, a2 = ts.lying_liquid(R, L, f)
        dq, a2q = ts.lying_liquid(R, L, f, method="quadrature")
        assert dq == d
        assert a2q == pytest.approx(a2, rel=1e-12), f
        volume, moment = ts.lying_moment_by_quadrature(R, L, d)  # over the whole depth, any fill
        assert volume == pytest.approx(f * ts.tank_volume(R, L), rel=1e-12), f
        # past half full the moment is small beside its parts: good to round-off of those
        assert moment / volume == pytest.approx(a2, rel=1e-11, abs=1e-13 * R), f


@pytest.mark.parametrize("R, L", SHAPES)
def test_standing_quadrature_agrees_with_the_closed_form(R, L):
    for f in FILLS:
        h, a1 = ts.standing_liquid(R, L, f)
        volume, moment = ts.standing_moment_by_quadrature(R, L, h)
        assert volume == pytest.approx(f * ts.tank_volume(R, L), rel=1e-12), f
        assert moment / volume == pytest.approx(a1, rel=1e-11, abs=1e-13 * (L / 2 + R)), f


# ----- the result, mass and density ---------------------------------------------------------


def test_size_tank_gives_every_number():
    s = ts.size_tank("capsule", 2.0, 8.0, 0.3, density=60.0)
    assert s.semi_axes == ts.semi_axes(2.0, 8.0, 0.3)
    assert s.tank_volume == ts.tank_volume(2.0, 8.0)
    assert s.liquid_volume == pytest.approx(0.3 * s.tank_volume, rel=1e-15)
    assert s.mass == pytest.approx(0.3 * 60.0 * s.tank_volume, rel=1e-15)
    assert s.standing_liquid_height == ts.standing_liquid(2.0, 8.0, 0.3)[0]
    assert s.lying_liquid_depth == ts.lying_liquid(2.0, 8.0, 0.3)[0]
    assert ts.size_tank("sphere", 2.0, None, 0.3).mass is None
    with pytest.raises(ts.SizingInputError, match="cylinder_length"):
        ts.size_tank("capsule", 2.0, None, 0.3)
    with pytest.raises(ts.SizingInputError, match="cylinder_length"):
        ts.size_tank("sphere", 2.0, 1.0, 0.3)


def test_the_fill_from_mass_and_density():
    V = ts.tank_volume(2.0, 8.0)
    assert ts.fill_from_mass(2.0, 8.0, 0.25 * 60 * V, 60.0) == pytest.approx(0.25, rel=1e-15)
    for mass in (60 * V, 2 * 60 * V):
        with pytest.raises(ts.SizingInputError) as error:
            ts.fill_from_mass(2.0, 8.0, mass, 60.0)
        assert error.value.field == "density" and "does not fit" in str(error.value)


# ----- a scenario tank given by geometry -----------------------------------------------------

CAPSULE = {"kind": "capsule", "radius": 2.0, "cylinder_length": 8.0}


def _doc(**tank) -> dict:
    """The Apollo base scenario (English units) with its tank's semi_axes replaced by `tank`."""
    doc = copy.deepcopy(get_preset("apollo-sm-jettison")["scenario"])
    t = doc["tanks"][0]
    del t["semi_axes"]
    for key, value in tank.items():
        if key == "mass":
            if value is None:
                del t["particle"]["mass"]
            else:
                t["particle"]["mass"] = value
        else:
            t[key] = copy.deepcopy(value)
    return doc


def _loc(doc: dict) -> tuple:
    with pytest.raises(ValidationError) as error:
        Scenario.model_validate(doc)
    return error.value.errors()[0]["loc"]


def test_geometry_and_fill_give_the_semi_axes_and_mass():
    s = Scenario.model_validate(_doc(geometry=CAPSULE, fill_ratio=0.3))
    assert s.tanks[0].semi_axes == list(ts.semi_axes(2.0, 8.0, 0.3))
    assert s.tanks[0].particle.mass == 8600.0  # as given
    both = Scenario.model_validate(_doc(geometry=CAPSULE, fill_ratio=0.3, density=60.0, mass=None))
    assert both.tanks[0].semi_axes == s.tanks[0].semi_axes
    assert both.tanks[0].particle.mass == pytest.approx(0.3 * 60.0 * ts.tank_volume(2.0, 8.0), rel=1e-15)
    V = ts.tank_volume(2.0, 8.0)
    by_density = Scenario.model_validate(_doc(geometry=CAPSULE, density=90.0, mass=0.4 * 90.0 * V))
    assert by_density.tanks[0].semi_axes == pytest.approx(list(ts.semi_axes(2.0, 8.0, 0.4)), rel=1e-13)
    sphere = Scenario.model_validate(_doc(geometry={"kind": "sphere", "radius": 3.0}, fill_ratio=0.2))
    a1, a2 = sphere.tanks[0].semi_axes
    assert a1 == pytest.approx(a2, rel=1e-12)


def test_geometry_and_fill_run_as_the_equivalent_semi_axes():
    from slosh.engine import simulate

    sized = Scenario.model_validate(_doc(geometry=CAPSULE, fill_ratio=0.3, density=60.0, mass=None))
    plain = copy.deepcopy(get_preset("apollo-sm-jettison")["scenario"])
    plain["tanks"][0]["semi_axes"] = list(sized.tanks[0].semi_axes)
    plain["tanks"][0]["particle"]["mass"] = sized.tanks[0].particle.mass
    plain = Scenario.model_validate(plain)
    assert sized.to_si().tanks[0].semi_axes == pytest.approx(plain.to_si().tanks[0].semi_axes, rel=1e-12)
    assert nominal_scenario(sized).spacecraft.mass == nominal_scenario(plain).spacecraft.mass
    for s in (sized, plain):
        s.duration, s.output.interval = 20.0, 1.0
    a = simulate(sized, history=False, engine="reference").summary
    b = simulate(plain, history=False, engine="reference").summary
    assert a["contacts"] > 0  # the particle reached its (computed) wall
    numbers = [k for k, v in a.items() if isinstance(v, float) and k != "wall_time"]
    assert len(numbers) > 5
    for k in numbers:
        assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-12), k


LENGTH, NORMALIZED = "cylinder_length", "position_normalized"


@pytest.mark.parametrize(
    "tank, loc",
    [
        ({"geometry": CAPSULE}, ("tanks", 0, "fill_ratio")),  # no fill
        ({"geometry": CAPSULE, "fill_ratio": 0.3, "semi_axes": [3.0, 1.0]}, ("tanks", 0, "semi_axes")),
        ({"fill_ratio": 0.3, "semi_axes": [3.0, 1.0]}, ("tanks", 0, "fill_ratio")),  # fill without geometry
        ({"density": 60.0, "semi_axes": [3.0, 1.0]}, ("tanks", 0, "density")),
        ({}, ("tanks", 0, "semi_axes")),  # neither
        ({"semi_axes": [3.0, 1.0], "mass": None}, ("tanks", 0, "particle", "mass")),
        ({"geometry": CAPSULE, "fill_ratio": 0.3, "density": 60.0}, ("tanks", 0, "particle", "mass")),
        ({"geometry": CAPSULE, "fill_ratio": 0.3, "mass": None}, ("tanks", 0, "particle", "mass")),
        ({"geometry": CAPSULE, "density": 60.0, "mass": None}, ("tanks", 0, "particle", "mass")),
        ({"geometry": CAPSULE, "density": 60.0, "mass": 1e5}, ("tanks", 0, "density")),  # does not fit
        ({"geometry": CAPSULE, "fill_ratio": 1.0}, ("tanks", 0, "fill_ratio")),
        ({"geometry": CAPSULE, "fill_ratio": 0.0}, ("tanks", 0, "fill_ratio")),
        ({"geometry": {"kind": "capsule", "radius": 2}, "fill_ratio": 0.3}, ("tanks", 0, "geometry", LENGTH)),
        ({"geometry": {**CAPSULE, "kind": "sphere"}, "fill_ratio": 0.3}, ("tanks", 0, "geometry", LENGTH)),
        ({"geometry": {**CAPSULE, "radius": 1e200}, "fill_ratio": 0.3}, ("tanks", 0, "geometry", "radius")),
        ({"geometry": {**CAPSULE, "kind": "cube"}, "fill_ratio": 0.3}, ("tanks", 0, "geometry", "kind")),
        ({"geometry": {**CAPSULE, "radius": 0.5}, "fill_ratio": 0.3}, ("tanks", 0, "particle", NORMALIZED)),
    ],
)  # fmt: skip
def test_a_contradiction_or_a_gap_is_refused_naming_the_field(tank, loc):
    doc = _doc(**tank)
    if loc[-1] == "position_normalized":  # a particle outside the computed ellipsoid
        doc["tanks"][0]["particle"]["position_normalized"] = [-1.0, 0.0, 0.5]
    assert _loc(doc)[: len(loc)] == loc


FORMS = {
    "fill_ratio": {"geometry": CAPSULE, "fill_ratio": 0.3},
    "density": {"geometry": CAPSULE, "density": 90.0, "mass": 3000.0},
    "fill_ratio and density": {"geometry": CAPSULE, "fill_ratio": 0.3, "density": 60.0, "mass": None},
    "sphere": {"geometry": {"kind": "sphere", "radius": 4.0}, "fill_ratio": 0.1},
}


@pytest.mark.parametrize("form", list(FORMS))
def test_validation_is_idempotent_and_a_dump_is_what_was_given(form):
    s = Scenario.model_validate(_doc(**FORMS[form]))
    again = Scenario.model_validate(s.model_dump())
    assert again == s
    assert Scenario.model_validate(s.model_dump(mode="json")).model_dump(mode="json") == s.model_dump(
        mode="json"
    )
    tank = s.model_dump()["tanks"][0]
    assert "semi_axes" not in tank  # computed, not given
    assert ("mass" in tank["particle"]) == (FORMS[form].get("mass", 0) is not None)
    si = s.to_si()
    assert Scenario.model_validate(si.model_dump()) == si


def test_a_tank_given_by_semi_axes_dumps_as_before():
    doc = copy.deepcopy(get_preset("apollo-sm-jettison")["scenario"])
    tank = Scenario.model_validate(doc).model_dump(mode="json")["tanks"][0]
    assert set(tank) == set(doc["tanks"][0])
    assert Scenario.model_validate(doc).tanks[0].sizing() is None


@pytest.mark.parametrize("form", list(FORMS))
def test_english_and_si_give_the_same_si_semi_axes(form):
    english = Scenario.model_validate(_doc(**FORMS[form]))
    doc = _doc(**FORMS[form])
    doc = english.to_si().model_dump()  # the scenario as an SI user would write it
    si = Scenario.model_validate(doc)
    assert si.units == "si"
    ft = to_si_factor("length", "english")
    assert si.tanks[0].semi_axes == pytest.approx([a * ft for a in english.tanks[0].semi_axes], rel=1e-12)
    assert si.tanks[0].particle.mass == pytest.approx(english.tanks[0].particle.mass * 0.45359237, rel=1e-12)
    # written by hand in SI: the same semi-axes
    hand = _doc(**FORMS[form])
    hand["units"] = "si"
    g = hand["tanks"][0]["geometry"]
    g["radius"] *= ft
    if "cylinder_length" in g:
        g["cylinder_length"] *= ft
    if "density" in hand["tanks"][0]:
        hand["tanks"][0]["density"] *= 0.45359237 / ft**3
    if "mass" in hand["tanks"][0]["particle"]:
        hand["tanks"][0]["particle"]["mass"] *= 0.45359237
    hand["gravity"]["mu"] = 0.0  # the rest of the scenario need not be converted for this
    by_hand = Scenario.model_validate(hand)
    assert by_hand.tanks[0].semi_axes == pytest.approx(si.tanks[0].semi_axes, rel=1e-12)


def test_sizing_reports_every_number_in_the_scenarios_units():
    s = Scenario.model_validate(_doc(geometry=CAPSULE, fill_ratio=0.3, density=60.0, mass=None))
    report = s.tanks[0].sizing("english")
    expected = ts.size_tank("capsule", 2.0, 8.0, 0.3, density=60.0)
    assert report == {
        "fill_ratio": 0.3,
        "semi_axes": [expected.a1, expected.a2],
        "particle_mass": expected.mass,
        "density": 60.0,
        "tank_volume": expected.tank_volume,
        "liquid_volume": expected.liquid_volume,
        "standing_liquid_height": expected.standing_liquid_height,
        "lying_liquid_depth": expected.lying_liquid_depth,
        "computed": ["semi_axes", "particle_mass"],
        "units": {
            "semi_axes": "ft",
            "particle_mass": "lbm",
            "density": "lbm/ft^3",
            "tank_volume": "ft^3",
            "liquid_volume": "ft^3",
            "standing_liquid_height": "ft",
            "lying_liquid_depth": "ft",
        },
    }
    by_density = Scenario.model_validate(_doc(geometry=CAPSULE, density=90.0, mass=3000.0)).tanks[0]
    assert by_density.sizing()["computed"] == ["semi_axes", "fill_ratio"]
    assert by_density.sizing()["fill_ratio"] == pytest.approx(3000.0 / (90.0 * ts.tank_volume(2.0, 8.0)))
    assert "units" not in by_density.sizing()


def test_the_new_fields_have_their_units():
    for path, english, si in [
        ("tanks.0.geometry.radius", "ft", "m"),
        ("tanks.0.geometry.cylinder_length", "ft", "m"),
        ("tanks.0.density", "lbm/ft^3", "kg/m^3"),
        ("tanks.0.fill_ratio", None, None),
    ]:
        assert (field_unit(path, "english"), field_unit(path, "si")) == (english, si), path
    assert field_kind("tanks.0.fill_ratio") == "dimensionless"
    assert field_kind("tanks.0.geometry.kind") is None


def test_a_grid_over_the_fill_ratio_resizes_each_run():
    from slosh.sweeps import Grid
    from slosh.sweeps.grid import expand

    doc = _doc(geometry=CAPSULE, fill_ratio=0.3)
    grid = Grid.model_validate(
        {"factors": [{"name": "fill", "path": "tanks.0.fill_ratio", "values": [0.2, 0.6]}]}
    )
    runs = expand(doc, grid, include_nominal=False, max_runs=10).runs
    axes = [Scenario.model_validate(r.scenario).tanks[0].semi_axes for r in runs]
    assert axes == [list(ts.semi_axes(2.0, 8.0, f)) for f in (0.2, 0.6)]


@pytest.mark.parametrize("fill", [5e-324, 1e-320, 1e-310])
def test_a_subnormal_fill_is_refused_naming_it(fill):
    """Below the smallest normal float the volumes lose their precision (a sphere's a1 came out
    at 1.667 R at 5e-324): refused, not sized wrongly."""
    from slosh.scenario.tank_sizing import SizingInputError, semi_axes

    with pytest.raises(SizingInputError) as raised:
        semi_axes(1.0, 0.0, fill)
    assert raised.value.field == "fill_ratio"
