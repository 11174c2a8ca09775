"""A dotted path's quantity kind is the one its schema field documents (and to_si converts by)."""

from __future__ import annotations

import pytest

from slosh.scenario import Scenario
from slosh.scenario.fields import field_kind, field_unit
from tests.scenario.test_documented_units import kind_of, numeric_fields


def test_every_numeric_field_has_the_kind_its_description_says():
    fields = numeric_fields(Scenario)
    assert len(fields) >= 25
    for path, description in fields:
        dotted = ".".join("0" if p == "*" else p for p in path)
        assert field_kind(dotted) == kind_of(description) is not None, dotted


@pytest.mark.parametrize(
    ("path", "english", "si"),
    [
        ("tanks.0.particle.mass", "lbm", "kg"),
        ("spacecraft.position.2", "ft", "m"),  # a component keeps its vector's unit
        ("spacecraft.inertia.0.1", "lbm*ft^2", "kg*m^2"),
        ("thrusters.1.force.0", "lbf", "N"),
        ("schedule.-1.on", "s", "s"),
        ("tanks.0.restitution", None, None),  # dimensionless
        ("solver.max_steps", None, None),  # a count
        ("tanks.0", None, None),  # a whole tank: no one unit
        ("thrusters.0.name", None, None),  # not a number
        ("spacecraft.nope", None, None),
        ("spacecraft.mass.x", None, None),
    ],
)
def test_a_path_gets_its_fields_unit_in_either_system(path, english, si):
    assert (field_unit(path, "english"), field_unit(path, "si")) == (english, si)
