"""`slosh tank-size`: the sizing computed locally, the same numbers as the function (and as
GET /v1/tank-sizing, which answers the same report), each printed with its unit."""

from __future__ import annotations

import json

import pytest

from slosh.cli import main
from slosh.scenario import tank_sizing as ts

CAPSULE = ["tank-size", "--kind", "capsule", "--radius", "2", "--cylinder-length", "8", "--fill-ratio", "0.3"]


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _table(out: str) -> dict[str, list[str]]:
    return {line.split()[0]: line.split()[1:] for line in out.splitlines()}


def test_the_table_prints_the_functions_numbers_with_their_units(capsys):
    code, out, err = run_cli(capsys, *CAPSULE, "--units", "english", "--density", "60")
    assert code == 0, err
    rows = _table(out)
    s = ts.size_tank("capsule", 2.0, 8.0, 0.3, density=60.0)
    assert rows["semi_axes"] == [repr(s.a1), repr(s.a2), "ft"]
    assert float(rows["semi_axes"][0]) == s.a1 and float(rows["semi_axes"][1]) == s.a2  # no digit lost
    assert rows["tank_volume"] == [repr(s.tank_volume), "ft^3"]
    assert rows["standing_liquid_height"] == [repr(s.standing_liquid_height), "ft"]
    assert rows["lying_liquid_depth"] == [repr(s.lying_liquid_depth), "ft"]
    assert rows["particle_mass"] == [repr(s.mass), "lbm"]
    assert rows["density"] == ["60.0", "lbm/ft^3"]
    assert rows["fill_ratio"] == ["0.3"]  # dimensionless: no unit


def test_json_is_the_endpoints_answer(capsys):
    code, out, _ = run_cli(capsys, *CAPSULE, "--units", "si", "--json")
    assert code == 0
    body = json.loads(out)
    assert body == ts.sizing_report("capsule", 2.0, 8.0, 0.3, "si")
    assert body["semi_axes"] == list(ts.semi_axes(2.0, 8.0, 0.3)) and body["units"]["semi_axes"] == "m"
    assert "particle_mass" not in _table(run_cli(capsys, *CAPSULE, "--units", "si")[1])  # no density


def test_a_sphere_takes_no_cylinder_length(capsys):
    sphere = ["tank-size", "--kind", "sphere", "--radius", "1", "--fill-ratio", "0.5", "--units", "si"]
    code, out, _ = run_cli(capsys, *sphere)
    assert code == 0
    a1, a2 = (float(x) for x in _table(out)["semi_axes"][:2])
    assert a1 == pytest.approx(3 / 8, rel=1e-14)  # half full: a hemisphere's 3R/8
    assert a2 == pytest.approx(3 / 8, rel=1e-14)
    code, out, err = run_cli(capsys, *sphere, "--cylinder-length", "2")
    assert code == 2 and out == ""
    assert err.startswith("slosh tank-size: --cylinder-length: a sphere takes no cylinder_length")


@pytest.mark.parametrize(
    "change, option",
    [
        (["--fill-ratio", "1"], "--fill-ratio"),
        (["--radius", "0"], "--radius"),
        (["--density", "nan"], "--density"),
    ],
)
def test_a_refused_input_is_status_2_naming_its_option(capsys, change, option):
    argv = [*CAPSULE, "--units", "english"]
    i = argv.index(change[0]) if change[0] in argv else len(argv)
    argv[i : i + 2] = change
    code, out, err = run_cli(capsys, *argv)
    assert code == 2 and out == ""
    assert err.startswith(f"slosh tank-size: {option}: "), err


def test_units_are_required_as_a_scenarios_are(capsys):
    with pytest.raises(SystemExit) as stop:
        main(CAPSULE)
    assert stop.value.code == 2
    assert "--units" in capsys.readouterr().err
