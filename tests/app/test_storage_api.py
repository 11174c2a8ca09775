"""Bounded storage through a real `slosh serve`: history modes, the estimate's 413, plots of a
spec'd sweep, DELETE that gives the file back, retention at start."""

from __future__ import annotations

import copy
import re
from pathlib import Path

import pytest

from slosh.store import NewRun, Store
from tests.app.test_api_contract import assert_problem, locs
from tests.service_helpers import Service, db_rows, short_scenario, small_grid, wait_for

LIMIT = 5_000_000  # bytes; a 6-run sweep at a 1 ms grid (about 2.3 MB estimated) fits, at 0.1 ms not
SPEC = {"channels": ["separation_distance", "separation_speed"], "interval": 0.5}


def _scenario(interval: float) -> dict:
    scenario = short_scenario(3.0)
    scenario["output"] = {"interval": interval}
    return scenario


@pytest.fixture(scope="module")
def small_disk(tmp_path_factory):
    """Two workers and a small SLOSH_MAX_SWEEP_BYTES."""
    db = tmp_path_factory.mktemp("storage") / "slosh.db"
    svc = Service(db, workers=2, SLOSH_MAX_SWEEP_BYTES=str(LIMIT)).start()
    yield svc
    svc.stop()


def _sweeps(db: Path) -> int:
    return db_rows(db, "SELECT COUNT(*) FROM sweeps")[0][0]


def test_history_modes_show_on_the_sweep(idle_client):
    c = idle_client
    shown = {}
    for history in ("full", "none", "summary", SPEC, {"channels": ["hill_r"]}, {}):
        body = {"scenario": short_scenario(), "history": history}
        r = c.post("/v1/sweeps", json=body)
        assert r.status_code == 202, r.text
        shown[str(history)] = r.json()["history"]
        assert c.get(f"/v1/sweeps/{r.json()['id']}").json()["history"] == r.json()["history"]
        assert c.delete(f"/v1/sweeps/{r.json()['id']}").status_code == 204
    assert list(shown.values()) == ["full", "summary", "summary", SPEC, {"channels": ["hill_r"]}, "full"]


@pytest.mark.parametrize(
    ("history", "loc", "words"),
    [
        ({"channels": ["sloshiness"]}, ["body", "history", "channels", 0], "separation_distance"),
        ({"interval": -1}, ["body", "history", "interval"], "greater than 0"),
        (
            {"interval": 0.75},
            ["body", "history", "interval"],
            "whole multiple of every run's output.interval",
        ),
        ({"interval": 0.25}, ["body", "history", "interval"], "run 0 has output.interval 0.5"),
        ("some", ["body", "history"], "'full', 'summary'"),
    ],
)
def test_bad_history_is_a_422_naming_the_field_and_stores_nothing(idle, idle_client, history, loc, words):
    before = _sweeps(idle.db)
    r = idle_client.post("/v1/sweeps", json={"scenario": short_scenario(), "history": history})
    problem = assert_problem(r, 422)
    assert locs(problem) == [loc] and words in problem["errors"][0]["msg"]
    assert _sweeps(idle.db) == before


def test_a_sweep_over_the_storage_limit_is_a_413_and_stores_nothing(small_disk):
    with small_disk.client() as c:
        body = {"scenario": _scenario(0.0001), "grid": small_grid()}
        r = c.post("/v1/sweeps", json=body)
        problem = assert_problem(r, 413)
        detail = problem["detail"]
        estimate = int(
            re.search(r"would store about [\d.]+ MB \((\d+) bytes, 6 runs with history", detail)[1]
        )
        assert estimate > LIMIT
        assert "the limit is 5 MB (5000000 bytes, SLOSH_MAX_SWEEP_BYTES)" in detail
        assert '"history": "summary"' in detail and '"channels"' in detail and '"interval"' in detail
        assert locs(problem) == [["body", "history"]]
        assert _sweeps(small_disk.db) == 0 and db_rows(small_disk.db, "SELECT COUNT(*) FROM runs")[0][0] == 0
        # the same grid fits when it stores less of each history
        for history in ("summary", {"channels": ["separation_distance"]}, {"interval": 0.01}):
            r = c.post("/v1/sweeps", json={**body, "history": history})
            assert r.status_code == 202, r.text
            assert c.delete(f"/v1/sweeps/{r.json()['id']}").status_code == 204


def _file(db: Path) -> tuple[int, int]:
    wal = Path(f"{db}-wal")
    return db.stat().st_size, wal.stat().st_size if wal.exists() else 0


def test_deleting_one_of_two_sweeps_gives_the_file_back(small_disk):
    """Two finished sweeps with 1 ms histories (about 270 kB a run); deleting one shrinks the
    file by about half, and the WAL is not left holding what was deleted."""
    with small_disk.client() as c:
        ids = []
        for name in ("keep", "drop"):
            r = c.post("/v1/sweeps", json={"name": name, "scenario": _scenario(0.001), "grid": small_grid()})
            assert r.status_code == 202, r.text
            ids.append(r.json()["id"])
        for sid in ids:
            assert wait_for(c, sid)["status"] == "succeeded"
        blobs = db_rows(small_disk.db, "SELECT SUM(LENGTH(blob)) FROM histories")[0][0]
        assert blobs > 2_000_000
        size, wal = _file(small_disk.db)
        assert c.delete(f"/v1/sweeps/{ids[1]}").status_code == 204
        after, wal_after = _file(small_disk.db)
        assert after + wal_after < size + wal - blobs / 3, (size, wal, after, wal_after, blobs)
        assert wal_after < 1_000_000
        assert db_rows(small_disk.db, "PRAGMA freelist_count")[0][0] == 0
        assert c.get(f"/v1/sweeps/{ids[0]}").json()["status"] == "succeeded"
        assert c.delete(f"/v1/sweeps/{ids[0]}").status_code == 204


def test_plots_of_a_sweep_that_kept_some_channels(small_disk):
    with small_disk.client() as c:
        r = c.post("/v1/sweeps", json={"scenario": short_scenario(), "grid": small_grid(), "history": SPEC})
        sid = r.json()["id"]
        assert wait_for(c, sid)["status"] == "succeeded"
        r = c.get(f"/v1/sweeps/{sid}/plots/separation_speed")
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        problem = assert_problem(c.get(f"/v1/sweeps/{sid}/plots/hill"), 409)
        assert "hill_r" in problem["detail"] and "separation_distance" in problem["detail"]
        run = c.get(f"/v1/sweeps/{sid}/runs", params={"page_size": 1}).json()["runs"][0]
        assert_problem(c.get(f"/v1/runs/{run['id']}/plots/particle_x"), 409)
        assert c.get(f"/v1/runs/{run['id']}/plots/separation_distance").status_code == 200
        c.delete(f"/v1/sweeps/{sid}")


def test_workers_store_what_the_spec_says(small_disk):
    with small_disk.client() as c:
        body = {"scenario": _scenario(0.001), "grid": small_grid(), "history": SPEC}
        sid = c.post("/v1/sweeps", json=body).json()["id"]
        assert wait_for(c, sid)["status"] == "succeeded"
        run = c.get(f"/v1/sweeps/{sid}/runs", params={"page_size": 1}).json()["runs"][0]
        history = c.get(f"/v1/runs/{run['id']}/history").json()
        assert set(history["channels"]) == set(SPEC["channels"])
        assert history["t"] == [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
        c.delete(f"/v1/sweeps/{sid}")


def test_retention_removes_old_finished_sweeps_at_start(tmp_path):
    db = tmp_path / "slosh.db"
    store = Store(str(db))
    for sweep_id in ("old", "recent", "queued"):
        store.create_sweep(
            sweep_id=sweep_id,
            name=sweep_id,
            request={},
            factors=[],
            store_history=True,
            engine="fast",
            runs=[NewRun(0, False, {}, [], copy.deepcopy(short_scenario()))],
        )
    claims = store.claim("W", batch=3, lease_seconds=60, max_attempts=3)
    assert store.complete_many([(c, {"retrograde": False}, None) for c in claims[:2]], "W") == [True, True]
    assert store.release(claims[2], "W")
    with store._write() as conn:  # "old" finished long ago; the queued one was made long ago
        conn.execute("UPDATE sweeps SET finished_at = '2001-01-01T00:00:00.000000Z' WHERE id = 'old'")
        conn.execute("UPDATE sweeps SET created_at = '2001-01-01T00:00:00.000000Z' WHERE id = 'queued'")
    store.close()
    service = Service(db, workers=0, SLOSH_RETENTION_DAYS="2").start()
    try:
        with service.client() as c:  # the first pass runs before the API answers
            assert_problem(c.get("/v1/sweeps/old"), 404)
            assert c.get("/v1/sweeps/recent").json()["status"] == "succeeded"
            assert c.get("/v1/sweeps/queued").json()["status"] == "queued"
    finally:
        service.stop()
