"""Contract tests of api.md through httpx against a real `slosh serve` (real SQLite, real workers)."""

from __future__ import annotations

import copy

import pytest

from tests.app.conftest import MAX_POINTS, MAX_RUNS
from tests.service_helpers import all_runs, db_rows, finished_sweep, short_scenario, small_grid, wait_for

PROBLEM = "application/problem+json"


def assert_problem(response, status: int) -> dict:
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith(PROBLEM)
    body = response.json()
    assert body["status"] == status
    assert body["type"] and body["title"] and body["detail"]
    return body


def locs(problem: dict) -> list[list]:
    return [e["loc"] for e in problem["errors"]]


@pytest.fixture(scope="module")
def done_sweep(service):
    """A finished 4-run sweep with nominal baselines (the read-only tests share it)."""
    from tests.app.conftest import API_KEY

    return finished_sweep(service, "small", API_KEY)


# ----- health and presets --------------------------------------------------------------


def test_health(anon):
    r = anon.get("/v1/health")
    assert r.status_code == 200
    body = r.json()
    assert body["status"] == "ok" and body["version"]
    assert set(body["queue"]) >= {"queued", "running"}
    assert isinstance(body["workers"], int)


def test_presets(anon):
    r = anon.get("/v1/presets")
    assert r.status_code == 200
    names = {p["name"]: p for p in r.json()["presets"]}
    assert names["apollo-sm-jettison"]["runs"] == 1260
    r = anon.get("/v1/presets/apollo-sm-jettison")
    assert r.status_code == 200
    assert set(r.json()) >= {"scenario", "grid"}
    assert r.json()["scenario"]["spacecraft"]["mass"] == 10650.0
    assert_problem(anon.get("/v1/presets/nope"), 404)


# ----- authentication --------------------------------------------------------------------


def test_mutations_need_the_api_key(anon, service):
    body = {"scenario": short_scenario()}
    assert_problem(anon.post("/v1/sweeps", json=body), 401)
    r = anon.post("/v1/sweeps", json=body, headers={"Authorization": "Bearer wrong"})
    assert_problem(r, 401)
    assert r.headers["www-authenticate"].startswith("Bearer")
    assert_problem(anon.post("/v1/sweeps/x/cancel"), 401)
    assert_problem(anon.delete("/v1/sweeps/x"), 401)
    assert anon.get("/v1/sweeps").status_code == 200  # reads stay open


# ----- submission: 202, 422, 413 -----------------------------------------------------------


def test_sweep_lifecycle(client, done_sweep):
    sweep = done_sweep
    assert sweep["status"] == "succeeded"
    assert sweep["runs"] == {
        "total": 4,
        "queued": 0,
        "running": 0,
        "succeeded": 4,
        "failed": 0,
        "cancelled": 0,
    }
    assert sweep["nominal"]["total"] == 2 and sweep["nominal"]["succeeded"] == 2
    assert sweep["started_at"] and sweep["finished_at"] and sweep["created_at"]


def test_create_answers_202_with_location(client):
    r = client.post("/v1/sweeps", json={"scenario": short_scenario(), "history": "none"})
    assert r.status_code == 202
    body = r.json()
    assert r.headers["location"] == f"/v1/sweeps/{body['id']}"
    assert body["status"] in ("queued", "running", "succeeded")
    assert body["runs"]["total"] == 1
    assert set(body) >= {"id", "name", "status", "runs", "created_at", "started_at", "finished_at"}
    done = wait_for(client, body["id"])
    assert done["status"] == "succeeded"
    run = all_runs(client, body["id"])[0]
    assert_problem(client.get(f"/v1/runs/{run['id']}/history"), 404)  # history "none"


def test_invalid_scenario_names_the_field(client):
    scenario = short_scenario()
    scenario["spacecraft"]["mass"] = -1.0
    problem = assert_problem(client.post("/v1/sweeps", json={"scenario": scenario}), 422)
    assert ["body", "scenario", "spacecraft", "mass"] in locs(problem)


def test_more_tanks_than_the_engine_holds_are_refused(client):
    scenario = short_scenario()
    scenario["tanks"] = [copy.deepcopy(scenario["tanks"][0]) for _ in range(9)]
    problem = assert_problem(client.post("/v1/sweeps", json={"scenario": scenario}), 422)
    assert any(loc[:3] == ["body", "scenario", "tanks"] for loc in locs(problem))


def test_bad_path_is_422(client):
    grid = {"factors": [{"name": "v", "path": "tanks.0.particle.nope", "values": [1.0]}]}
    problem = assert_problem(
        client.post("/v1/sweeps", json={"scenario": short_scenario(), "grid": grid}), 422
    )
    assert ["body", "grid", "factors", 0, "path"] in locs(problem)
    grid = {"factors": [{"name": "v", "path": "tanks.3.restitution", "values": [0.5]}]}
    assert_problem(client.post("/v1/sweeps", json={"scenario": short_scenario(), "grid": grid}), 422)


def test_invalid_level_names_factor_and_level(client):
    grid = small_grid()
    grid["factors"].append(
        {
            "name": "position",
            "levels": [
                {"label": "aft", "set": {"tanks.0.particle.position_normalized": [-1.0, 0.0, 0.0]}},
                {"label": "outside", "set": {"tanks.0.particle.position_normalized": [1.5, 0.0, 0.0]}},
            ],
        }
    )
    before = db_rows(client_db(client), "SELECT COUNT(*) FROM runs")[0][0]
    problem = assert_problem(
        client.post("/v1/sweeps", json={"scenario": short_scenario(), "grid": grid}), 422
    )
    assert ["body", "grid", "factors", 2, "levels", 1, "set", "tanks.0.particle.position_normalized"] in locs(
        problem
    )
    assert "position" in problem["detail"] and "outside" in problem["detail"]
    assert db_rows(client_db(client), "SELECT COUNT(*) FROM runs")[0][0] == before  # nothing queued

    bad_value = {"factors": [{"name": "e", "path": "tanks.0.restitution", "values": [0.0, 2.0]}]}
    problem = assert_problem(
        client.post("/v1/sweeps", json={"scenario": short_scenario(), "grid": bad_value}), 422
    )
    assert ["body", "grid", "factors", 0, "values", 1] in locs(problem)


def client_db(client):
    return client._db  # set by the fixture below


@pytest.fixture(autouse=True)
def _attach_db(client, service):
    client._db = service.db


def test_request_shape_errors(client):
    assert_problem(client.post("/v1/sweeps", json={}), 422)
    both = {"scenario": short_scenario(), "preset": "apollo-sm-jettison"}
    assert_problem(client.post("/v1/sweeps", json=both), 422)
    problem = assert_problem(client.post("/v1/sweeps", json={"preset": "nope"}), 422)
    assert ["body", "preset"] in locs(problem)
    problem = assert_problem(
        client.post("/v1/sweeps", json={"scenario": short_scenario(), "engine": "warp"}), 422
    )
    assert ["body", "engine"] in locs(problem)
    r = client.post("/v1/sweeps", content=b"{not json", headers={"Content-Type": "application/json"})
    assert_problem(r, 422)


def test_grid_over_the_limit_is_413(client):
    grid = {
        "factors": [
            {
                "name": "C_f",
                "path": "tanks.0.friction_coefficient",
                "values": [float(v) for v in range(MAX_RUNS + 1)],
            }
        ]
    }
    problem = assert_problem(
        client.post("/v1/sweeps", json={"scenario": short_scenario(), "grid": grid}), 413
    )
    assert str(MAX_RUNS) in problem["detail"]
    # The Apollo preset (1,266 runs) is over this service's limit too.
    assert_problem(
        client.post("/v1/sweeps", json={"preset": "apollo-sm-jettison", "include_nominal": True}), 413
    )


def test_idempotency_key(client):
    body = {"name": "idem", "scenario": short_scenario(), "history": "none"}
    headers = {"Idempotency-Key": "k-123"}
    first = client.post("/v1/sweeps", json=body, headers=headers)
    second = client.post("/v1/sweeps", json=body, headers=headers)
    assert first.status_code == second.status_code == 202
    assert first.json()["id"] == second.json()["id"]
    assert len(db_rows(client._db, "SELECT id FROM sweeps WHERE name = 'idem'")) == 1
    other = dict(body, name="other")
    problem = assert_problem(client.post("/v1/sweeps", json=other, headers=headers), 422)
    assert ["header", "Idempotency-Key"] in locs(problem)


# ----- reading sweeps, runs, tallies ---------------------------------------------------


def test_sweep_etag_and_304(client, done_sweep):
    r = client.get(f"/v1/sweeps/{done_sweep['id']}")
    assert r.status_code == 200 and r.headers["etag"]
    r2 = client.get(f"/v1/sweeps/{done_sweep['id']}", headers={"If-None-Match": r.headers["etag"]})
    assert r2.status_code == 304 and r2.content == b""
    r3 = client.get(f"/v1/sweeps/{done_sweep['id']}", headers={"If-None-Match": 'W/"other"'})
    assert r3.status_code == 200
    assert_problem(client.get("/v1/sweeps/unknown"), 404)


def test_sweep_list_pages(client, done_sweep):
    client.post("/v1/sweeps", json={"scenario": short_scenario(), "history": "none"})
    first = client.get("/v1/sweeps", params={"page_size": 1}).json()
    assert len(first["sweeps"]) == 1 and first["next_page_token"]
    second = client.get("/v1/sweeps", params={"page_size": 1, "page_token": first["next_page_token"]}).json()
    assert second["sweeps"][0]["id"] != first["sweeps"][0]["id"]
    ids = []
    token = None
    while True:
        page = client.get(
            "/v1/sweeps", params={"page_size": 2, **({"page_token": token} if token else {})}
        ).json()
        ids += [s["id"] for s in page["sweeps"]]
        token = page["next_page_token"]
        if token is None:
            break
    assert done_sweep["id"] in ids and len(ids) == len(set(ids))
    problem = assert_problem(client.get("/v1/sweeps", params={"page_token": "garbage!"}), 400)
    assert locs(problem) == [["query", "page_token"]]
    assert_problem(client.get("/v1/sweeps", params={"page_size": 1001}), 422)
    assert_problem(client.get("/v1/sweeps", params={"page_size": 0}), 422)


def test_runs_list_filters_and_pages(client, done_sweep):
    sid = done_sweep["id"]
    runs = all_runs(client, sid)
    assert [r["index"] for r in runs] == [0, 1, 2, 3]
    assert {(r["factors"]["C_f"], r["factors"]["fill"]) for r in runs} == {
        (100.0, "1"),
        (100.0, "2"),
        (300.0, "1"),
        (300.0, "2"),
    }
    for run in runs:
        assert set(run) >= {"id", "index", "factors", "status", "summary", "error"}
        assert run["status"] == "succeeded" and run["error"] is None
        assert run["summary"]["engine"] == "fast"  # the default engine
    page = client.get(f"/v1/sweeps/{sid}/runs", params={"page_size": 3}).json()
    assert len(page["runs"]) == 3 and page["next_page_token"]
    assert len(all_runs(client, sid, status="succeeded")) == 4
    assert all_runs(client, sid, status="failed") == []
    retro = all_runs(client, sid, retrograde="true")
    not_retro = all_runs(client, sid, retrograde="false")
    assert len(retro) + len(not_retro) == 4
    assert all(r["summary"]["retrograde"] for r in retro)
    assert_problem(client.get(f"/v1/sweeps/{sid}/runs", params={"status": "bogus"}), 422)
    assert_problem(client.get("/v1/sweeps/unknown/runs"), 404)


def test_nominal_runs(client, done_sweep):
    nominal = all_runs(client, done_sweep["id"], path="nominal")
    assert len(nominal) == 2  # one per fill level: the bus mass includes m_P; C_f does not matter
    assert sorted(n["factors"]["fill"] for n in nominal) == ["1", "2"]
    assert all("C_f" not in n["factors"] for n in nominal)
    assert all(n["status"] == "succeeded" and n["summary"] for n in nominal)
    detail = client.get(f"/v1/runs/{nominal[0]['id']}").json()
    assert detail["scenario"]["tanks"] == [] and detail["nominal"] is True
    assert_problem(client.get("/v1/sweeps/unknown/nominal"), 404)


def test_tally(client, done_sweep):
    sid = done_sweep["id"]
    r = client.get(f"/v1/sweeps/{sid}/tally", params=[("by", "fill"), ("by", "C_f")])
    assert r.status_code == 200
    tally = r.json()
    runs = all_runs(client, sid)
    assert tally["runs"] == 4
    assert tally["retrograde"] == sum(bool(x["summary"]["retrograde"]) for x in runs)
    assert [x["level"] for x in tally["by"]["fill"]] == ["1", "2"]
    assert [x["level"] for x in tally["by"]["C_f"]] == [100.0, 300.0]
    assert all(x["runs"] == 2 for x in tally["by"]["fill"] + tally["by"]["C_f"])
    assert tally["cross"]["factors"] == ["fill", "C_f"]
    assert len(tally["cross"]["cells"]) == 4 and all(c["runs"] == 1 for c in tally["cross"]["cells"])
    speeds = sorted(x["summary"]["min_separation_speed"] for x in runs)
    stat = tally["stats"]["min_separation_speed"]
    assert stat["min"] == speeds[0] and stat["max"] == speeds[-1]
    assert stat["median"] == pytest.approx((speeds[1] + speeds[2]) / 2)
    assert set(tally["stats"]) >= {"closest_approach", "retrograde_time", "min_separation_speed"}
    r304 = client.get(
        f"/v1/sweeps/{sid}/tally",
        params=[("by", "fill"), ("by", "C_f")],
        headers={"If-None-Match": r.headers["etag"]},
    )
    assert r304.status_code == 304
    problem = assert_problem(client.get(f"/v1/sweeps/{sid}/tally", params={"by": "nope"}), 422)
    assert ["query", "by", 0] in locs(problem)
    assert_problem(client.get("/v1/sweeps/unknown/tally"), 404)


def test_run_detail(client, done_sweep):
    run = all_runs(client, done_sweep["id"])[0]
    r = client.get(f"/v1/runs/{run['id']}")
    assert r.status_code == 200
    detail = r.json()
    assert detail["scenario"]["tanks"][0]["friction_coefficient"] == run["factors"]["C_f"]
    assert detail["attempts"] >= 1 and detail["status"] == "succeeded" and detail["error"] is None
    for field in (
        "retrograde",
        "retrograde_time",
        "min_separation_speed",
        "closest_approach",
        "final_separation_distance",
        "contacts",
        "steps",
        "wall_time",
        "engine",
        "engine_version",
    ):
        assert field in detail["summary"]
    assert (
        client.get(f"/v1/runs/{run['id']}", headers={"If-None-Match": r.headers["etag"]}).status_code == 304
    )
    assert_problem(client.get("/v1/runs/unknown"), 404)


def test_history_json_csv_window(client, done_sweep):
    run = all_runs(client, done_sweep["id"])[0]
    url = f"/v1/runs/{run['id']}/history"
    r = client.get(url, params={"channels": "separation_distance,hill_r", "start": 1, "end": 2})
    assert r.status_code == 200
    h = r.json()
    assert h["t"] == [1.0, 1.5, 2.0]
    assert set(h["channels"]) == {"separation_distance", "hill_r"}
    assert len(h["channels"]["separation_distance"]) == 3
    assert all(len(row) == 3 for row in h["channels"]["hill_r"])
    assert h["units"]["separation_distance"] == "ft"
    assert isinstance(h["events"], list)
    csv = client.get(
        url, params={"channels": "separation_distance,omega", "end": 1}, headers={"Accept": "text/csv"}
    )
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    lines = csv.text.strip().splitlines()
    assert lines[0] == "t [s],separation_distance [ft],omega_1 [rad/s],omega_2 [rad/s],omega_3 [rad/s]"
    assert len(lines) == 1 + 3  # t = 0, 0.5, 1
    problem = assert_problem(client.get(url, params={"channels": "nope"}), 422)
    assert "separation_speed" in problem["detail"]  # lists the known channels
    assert_problem(client.get("/v1/runs/unknown/history"), 404)


def test_a_history_in_json_has_an_etag_and_in_csv_none(client, done_sweep):
    """The JSON form is a conditional read (an ETag over its bytes, 304 for it); the CSV form of
    the same URL is not; both say Vary: Accept, the 304 too."""
    run = all_runs(client, done_sweep["id"])[0]
    url = f"/v1/runs/{run['id']}/history"
    window = {"channels": "separation_distance", "end": 1}
    r = client.get(url, params=window)
    tag = r.headers["etag"]
    assert r.status_code == 200 and tag.startswith('W/"') and r.headers["vary"] == "Accept"
    again = client.get(url, params=window, headers={"If-None-Match": tag})
    assert (again.status_code, again.content, again.headers["etag"]) == (304, b"", tag)
    assert again.headers["vary"] == "Accept"
    other = client.get(url, params={**window, "end": 0.5}, headers={"If-None-Match": tag})
    assert other.status_code == 200 and other.headers["etag"] != tag  # another window, another tag
    csv = client.get(url, params=window, headers={"Accept": "text/csv", "If-None-Match": tag})
    assert csv.status_code == 200 and "etag" not in csv.headers and csv.headers["vary"] == "Accept"


def test_history_over_the_limit_is_413(client, done_sweep):
    run = all_runs(client, done_sweep["id"])[0]
    url = f"/v1/runs/{run['id']}/history"
    problem = assert_problem(client.get(url), 413)  # 7 samples x 16 columns > MAX_POINTS
    assert str(MAX_POINTS) in problem["detail"]
    assert client.get(url, params={"channels": "separation_speed"}).status_code == 200


# ----- cancel and delete (no workers: runs stay queued) ------------------------------------


def test_cancel_and_delete(idle_client):
    c = idle_client
    queued = c.get("/v1/health").json()["queue"]["queued"]  # other tests' runs on the shared idle service
    r = c.post(
        "/v1/sweeps", json={"scenario": short_scenario(), "grid": small_grid([100.0, 200.0, 300.0], 3)}
    )
    assert r.status_code == 202
    sid = r.json()["id"]
    assert c.get(f"/v1/sweeps/{sid}").json()["status"] == "queued"
    run = all_runs(c, sid)[0]
    assert_problem(c.get(f"/v1/runs/{run['id']}/history"), 409)  # not run yet
    r = c.post(f"/v1/sweeps/{sid}/cancel")
    assert r.status_code == 200
    assert r.json()["status"] == "cancelled"
    assert r.json()["runs"]["cancelled"] == 9 and r.json()["runs"]["queued"] == 0
    again = c.post(f"/v1/sweeps/{sid}/cancel")
    assert again.status_code == 200 and again.json()["runs"] == r.json()["runs"]  # idempotent
    assert c.get("/v1/health").json()["queue"]["queued"] == queued
    assert c.delete(f"/v1/sweeps/{sid}").status_code == 204
    assert_problem(c.get(f"/v1/sweeps/{sid}"), 404)
    assert_problem(c.get(f"/v1/runs/{run['id']}"), 404)
    assert_problem(c.delete(f"/v1/sweeps/{sid}"), 404)
    assert_problem(c.post(f"/v1/sweeps/{sid}/cancel"), 404)
    # DELETE does not wait for a cancel: a sweep with queued runs goes at once, runs and all
    r = c.post("/v1/sweeps", json={"scenario": short_scenario(), "grid": small_grid()})
    sid = r.json()["id"]
    assert c.get("/v1/health").json()["queue"]["queued"] == queued + 6
    assert c.delete(f"/v1/sweeps/{sid}").status_code == 204
    assert_problem(c.get(f"/v1/sweeps/{sid}"), 404)
    assert c.get("/v1/health").json()["queue"]["queued"] == queued


def test_the_apollo_submission_is_accepted_whole(idle_client):
    """All 1,266 runs in one POST (how fast: bench/study.py's "submit (POST -> 202)", not a test)."""
    c = idle_client
    r = c.post("/v1/sweeps", json={"preset": "apollo-sm-jettison", "include_nominal": True})
    assert r.status_code == 202
    assert r.json()["runs"]["total"] == 1260 and r.json()["nominal"]["total"] == 6
    sid = r.json()["id"]
    nominal = all_runs(c, sid, path="nominal")
    assert sorted((n["factors"]["sequence"], n["factors"]["fill"]) for n in nominal) == sorted(
        (s, f) for s in ("original", "revised") for f in ("1", "2", "3")
    )
    c.post(f"/v1/sweeps/{sid}/cancel")


# ----- generic errors --------------------------------------------------------------------


def test_unknown_route_and_method_are_problems(anon):
    assert_problem(anon.get("/v1/nothing-here"), 404)
    assert_problem(anon.get("/nothing-here"), 404)  # `/` itself is the dashboard (test_plots.py)
    r = anon.put("/v1/health")
    assert_problem(r, 405)
