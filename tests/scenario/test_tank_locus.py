"""The liquid's centroid locus over tilt (issue 23), against closed forms and the sizing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slosh.scenario import tank_locus as tl
from slosh.scenario.tank_sizing import fill_from_mass, semi_axes, sizing_report, tank_volume


@pytest.mark.parametrize("f", [0.05, 0.3, 0.5, 0.8])
def test_a_spheres_locus_is_the_sizings_circle(f):
    """In a sphere the liquid below any flat surface is the same cap, turned: its centroid lies
    a1 = a2 from the centre along gravity, so the ellipsoid (a circle) misses it nowhere."""
    a1, a2 = semi_axes(2.0, 0.0, f)
    points = tl.locus(2.0, 0.0, f)
    assert np.allclose(tl.misses(points, a1, a2), 0.0, atol=1e-8 * a1)  # the quadratures: ~1e-9
    assert tl.locus_report(2.0, 0.0, f)["worst_miss"] < 1e-8 * a1


@pytest.mark.parametrize("f", [0.05, 0.3])
def test_a_capsule_tilted_a_hair_gives_the_sizings_two_points(f):
    """The slice-by-slice integral at 1e-4 deg from either end meets the closed forms."""
    a1, a2 = semi_axes(2.125, 10.0, f)
    x, y = tl.centroid(2.125, 10.0, f, 1e-4)
    assert math.isclose(x, a1, rel_tol=1e-9) and y < 1e-5 * a2
    x, y = tl.centroid(2.125, 10.0, f, 90.0 - 1e-4)
    assert math.isclose(y, a2, rel_tol=1e-6) and x < 1e-3 * a1


def test_the_tilted_liquid_holds_the_fill_and_its_centroid_lies_inside_the_tank():
    R, L, f, tilt = 2.125, 10.0, 0.05, math.radians(40.0)
    support = 0.5 * L * math.cos(tilt) + R
    full = tl._liquid(R, L, tilt, support)[0]
    assert math.isclose(full, tank_volume(R, L), rel_tol=1e-9)
    x, y = tl.centroid(R, L, f, 40.0)
    u = x - 0.5 * L  # inside the hemispherical end's ball, or the cylinder
    assert (u <= 0.0 and y < R) or math.hypot(u, y) < R


def test_the_two_tank_presets_ellipsoids_miss_the_locus_by_what_docs_model_says():
    """docs/model.md, "The centroid locus": 1.32 ft (oxidizer) and 1.64 ft (fuel) at 85 deg;
    0.18 to 0.59 ft between 15 and 75 deg for the oxidizer."""
    R, L = 2.125, 10.0
    ox = fill_from_mass(R, L, 850.0, 90.1)
    fuel = fill_from_mass(R, L, 370.0, 56.3)
    report = tl.locus_report(R, L, ox)
    assert (round(report["worst_miss"], 2), report["worst_miss_tilt_deg"]) == (1.32, 85.0)
    assert round(tl.locus_report(R, L, fuel)["worst_miss"], 2) == 1.64
    a1, a2 = semi_axes(R, L, ox)
    middle = [t for t in tl.LOCUS_TILTS_DEG if 15.0 <= t <= 75.0]
    miss = tl.misses(tl.locus(R, L, ox, middle), a1, a2, middle)
    assert (round(miss.min(), 2), round(miss.max(), 2)) == (0.18, 0.59)
    # the least-squares ellipsoid helps little: the locus of a long, nearly empty capsule is
    # no ellipse (tilted a little from level, the liquid runs to an end)
    assert 1.2 < report["fitted_worst_miss"] < report["worst_miss"]


def test_the_sizing_report_says_the_worst_miss():
    report = sizing_report("capsule", 2.125, 10.0, 0.05, "english")
    assert report["locus_worst_miss"] > 1.0 and report["locus_worst_miss_tilt"] == 85.0
    assert report["units"]["locus_worst_miss"] == "ft" and report["units"]["locus_worst_miss_tilt"] == "deg"
    assert sizing_report("sphere", 2.0, None, 0.3, "si")["locus_worst_miss"] < 1e-8


@pytest.mark.parametrize("f", [1e-5, 1.0 - 1e-5])
def test_the_edges_of_the_fills_it_reports_still_give_the_spheres_circle(f):
    assert tl.locus_report(1.0, 0.0, f)["worst_miss"] < 1e-8


def test_nearer_empty_or_full_it_reports_nothing_rather_than_a_wrong_number():
    """Below 1e-5 the liquid is a film the slices do not resolve (a sphere missed by R/2)."""
    assert tl.locus_report(1.0, 0.0, 1e-6) is None and tl.locus_report(1.0, 10.0, 1.0 - 1e-6) is None
    report = sizing_report("capsule", 1.0, 1e6, 1e-300, "si")
    assert report["locus_worst_miss"] is None and report["locus_worst_miss_tilt"] is None


def test_the_miss_scales_with_the_tank():
    small = tl.locus_report(1e-100, 4e-100, 0.2)
    large = tl.locus_report(1e100, 4e100, 0.2)
    unit = tl.locus_report(1.0, 4.0, 0.2)
    assert math.isclose(small["worst_miss"] * 1e100, unit["worst_miss"], rel_tol=1e-12)
    assert math.isclose(large["worst_miss"] / 1e100, unit["worst_miss"], rel_tol=1e-12)
