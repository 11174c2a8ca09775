"""GET /v1/tank-sizing: the semi-axes of a capsule or sphere from its fill, as the scenario's
`geometry` computes them, with every number's unit; a refused parameter is a 422 naming it."""

from __future__ import annotations

import pytest

from slosh.app import create_app
from slosh.scenario import tank_sizing as ts
from slosh.settings import Settings
from tests.service_helpers import InProcess

URL = "/v1/tank-sizing"
CAPSULE = {"kind": "capsule", "radius": "2", "cylinder_length": "8", "fill_ratio": "0.3", "units": "english"}


@pytest.fixture(scope="module")
def api(tmp_path_factory) -> InProcess:
    db = tmp_path_factory.mktemp("tank-sizing") / "slosh.db"
    return InProcess(create_app(Settings(db=str(db), workers=0)))


def _problem(r, name: str) -> str:
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    body = r.json()
    assert body["errors"][0]["loc"] == ["query", name], body
    return body["detail"]


def test_a_capsule_answers_the_semi_axes_the_scenario_would_compute(api):
    r = api.get(URL, params=CAPSULE)
    assert r.status_code == 200, r.text
    body = r.json()
    s = ts.size_tank("capsule", 2.0, 8.0, 0.3)
    assert body["semi_axes"] == [s.a1, s.a2]
    assert body["tank_volume"] == s.tank_volume and body["liquid_volume"] == s.liquid_volume
    assert body["standing_liquid_height"] == s.standing_liquid_height
    assert body["lying_liquid_depth"] == s.lying_liquid_depth
    assert (body["radius"], body["cylinder_length"], body["fill_ratio"]) == (2.0, 8.0, 0.3)
    assert body["density"] is None and body["particle_mass"] is None
    assert body["unit_system"] == "english" and body["kind"] == "capsule"
    assert body["units"] == {
        "radius": "ft",
        "cylinder_length": "ft",
        "semi_axes": "ft",
        "tank_volume": "ft^3",
        "liquid_volume": "ft^3",
        "standing_liquid_height": "ft",
        "lying_liquid_depth": "ft",
        "density": "lbm/ft^3",
        "particle_mass": "lbm",
        "locus_worst_miss": "ft",
        "locus_worst_miss_tilt": "deg",
    }


def test_a_sphere_in_si_with_a_density_gives_the_mass(api):
    r = api.get(
        URL, params={"kind": "sphere", "radius": "1.5", "fill_ratio": "0.2", "units": "si", "density": "1000"}
    )
    assert r.status_code == 200, r.text
    body = r.json()
    a1, a2 = body["semi_axes"]
    assert a1 == pytest.approx(a2, rel=1e-12)
    assert body["cylinder_length"] == 0.0
    assert body["particle_mass"] == pytest.approx(0.2 * 1000 * ts.tank_volume(1.5, 0.0), rel=1e-15)
    assert body["units"]["semi_axes"] == "m" and body["units"]["particle_mass"] == "kg"
    assert body["units"]["density"] == "kg/m^3" and body["units"]["tank_volume"] == "m^3"


def test_the_same_geometry_in_either_system_gives_the_same_numbers(api):
    """The sizing is scale-free: the unit system only names the units."""
    english = api.get(URL, params=CAPSULE).json()
    si = api.get(URL, params={**CAPSULE, "units": "si"}).json()
    assert english["semi_axes"] == si["semi_axes"]
    assert english["units"]["semi_axes"] == "ft" and si["units"]["semi_axes"] == "m"


@pytest.mark.parametrize(
    "change, name",
    [
        ({"kind": "sphere"}, "cylinder_length"),  # a sphere takes no length
        ({"cylinder_length": None}, "cylinder_length"),  # a capsule needs one
        ({"cylinder_length": "-1"}, "cylinder_length"),
        ({"cylinder_length": "1e9"}, "cylinder_length"),  # longer than any tank
        ({"kind": "cube"}, "kind"),
        ({"kind": None}, "kind"),
        ({"radius": None}, "radius"),
        ({"radius": "0"}, "radius"),
        ({"radius": "nan"}, "radius"),
        ({"radius": "abc"}, "radius"),
        ({"radius": "1e200"}, "radius"),  # a volume no float holds
        ({"fill_ratio": None}, "fill_ratio"),
        ({"fill_ratio": "0"}, "fill_ratio"),
        ({"fill_ratio": "1"}, "fill_ratio"),
        ({"fill_ratio": "1.5"}, "fill_ratio"),
        ({"units": None}, "units"),  # required, as a scenario's
        ({"units": "metric"}, "units"),
        ({"density": "0"}, "density"),
        ({"density": "1e308"}, "density"),  # a mass no float holds
    ],
)
def test_a_refused_parameter_is_a_422_naming_it(api, change, name):
    params = {k: v for k, v in {**CAPSULE, **change}.items() if v is not None}
    _problem(api.get(URL, params=params), name)


def test_an_unknown_or_repeated_parameter_is_a_422_naming_it(api):
    detail = _problem(api.get(URL, params={**CAPSULE, "fill": "0.3"}), "fill")
    assert "fill_ratio" in detail  # it lists what the endpoint takes
    _problem(api.get(URL, params=[*CAPSULE.items(), ("radius", "3")]), "radius")


def test_the_openapi_document_describes_it(api):
    spec = api.get("/openapi.json").json()
    operation = spec["paths"][URL]["get"]
    params = {p["name"]: p for p in operation["parameters"]}
    assert set(params) == {"kind", "radius", "cylinder_length", "fill_ratio", "units", "density"}
    assert {n for n, p in params.items() if p["required"]} == {"kind", "radius", "fill_ratio", "units"}
    ref = operation["responses"]["200"]["content"]["application/json"]["schema"]["$ref"]
    assert ref.endswith("/TankSizingOut")
    assert "422" in operation["responses"]


def test_it_needs_the_key_where_reads_do(tmp_path):
    app = create_app(Settings(db=str(tmp_path / "slosh.db"), workers=0, api_key="k", protect_reads=True))
    local = InProcess(app)
    assert local.get(URL, params=CAPSULE).status_code == 401
    assert local.get(URL, params=CAPSULE, headers={"Authorization": "Bearer k"}).status_code == 200
    open_reads = InProcess(create_app(Settings(db=str(tmp_path / "o.db"), workers=0, api_key="k")))
    assert open_reads.get(URL, params=CAPSULE).status_code == 200  # as /v1/presets: reference data
