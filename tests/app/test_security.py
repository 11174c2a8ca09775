"""Security: protected reads, JSON-only bodies (415), nosniff, and a refused empty API key.

In-process (ASGI) app on a real SQLite file for the HTTP rules; `slosh serve` / `slosh
worker` subprocesses for the start-up refusals.
"""

from __future__ import annotations

import subprocess
import sys

import pytest
from pydantic import ValidationError

from slosh.app import create_app
from slosh.settings import Settings
from slosh.store import Store
from tests.app.test_strict_json import Local, problem
from tests.service_helpers import ROOT, _clean_env, short_scenario, small_grid

KEY = "s3cret"
AUTH = {"Authorization": f"Bearer {KEY}"}
JSON = {"Content-Type": "application/json"}


@pytest.fixture
def protected(tmp_path) -> Local:
    """SLOSH_PROTECT_READS=true with a key; no workers."""
    db = tmp_path / "slosh.db"
    return Local(create_app(Settings(db=str(db), workers=0, api_key=KEY, protect_reads=True)), db)


@pytest.fixture
def open_reads(tmp_path) -> Local:
    """A key for mutations only (the default), no workers."""
    db = tmp_path / "slosh.db"
    return Local(create_app(Settings(db=str(db), workers=0, api_key=KEY)), db)


def _every_get(app, sweep: str, run: str) -> list[str]:
    """Every GET path of the OpenAPI document, with real ids (and plot names) filled in."""
    values = {"sweep_id": sweep, "run_id": run, "name": "hill"}
    paths = []
    for path, methods in app.openapi()["paths"].items():
        if "get" in methods:
            for key, value in values.items():
                path = path.replace("{" + key + "}", value)
            assert "{" not in path, path
            paths.append(path)
    return paths


# ----- SLOSH_PROTECT_READS ------------------------------------------------------------------


def test_protected_reads_need_the_key_on_every_endpoint_but_health(protected):
    r = protected.post("/v1/sweeps", json={"scenario": short_scenario(), "grid": small_grid()}, headers=AUTH)
    assert r.status_code == 202, r.text
    sweep = r.json()["id"]
    run = protected.get(f"/v1/sweeps/{sweep}/runs", headers=AUTH).json()["runs"][0]["id"]
    assert protected.post(f"/v1/sweeps/{sweep}/cancel", headers=AUTH).status_code == 200  # streams end
    paths = _every_get(protected.app, sweep, run)
    assert {"/v1/health", f"/v1/sweeps/{sweep}/events", f"/v1/runs/{run}/history"} <= set(paths)
    for path in paths:
        if path == "/v1/health":
            continue
        body = problem(protected.get(path), 401)
        assert "Bearer" in body["detail"], path
        assert problem(protected.get(path, headers={"Authorization": "Bearer wrong"}), 401), path
        assert protected.get(path, headers=AUTH).status_code != 401, path
    assert protected.get("/v1/health").status_code == 200
    # the page and its assets hold no data: open, so that the key can be entered in it
    for path in ("/", "/static/dashboard.js", "/static/dashboard.css", "/openapi.json"):
        assert protected.get(path).status_code == 200, path


def test_reads_are_open_by_default(open_reads):
    r = open_reads.post("/v1/sweeps", json={"scenario": short_scenario()}, headers=AUTH)
    sweep = r.json()["id"]
    problem(open_reads.post(f"/v1/sweeps/{sweep}/cancel"), 401)
    assert open_reads.get(f"/v1/sweeps/{sweep}").status_code == 200
    assert open_reads.get("/v1/presets").status_code == 200


def test_protected_reads_without_a_key_is_refused():
    with pytest.raises(ValidationError, match="SLOSH_PROTECT_READS is true but SLOSH_API_KEY is not set"):
        Settings(protect_reads=True)


# ----- JSON bodies only: 415 --------------------------------------------------------------------


FORMS = [
    {"content": b"name=x", "headers": {"Content-Type": "application/x-www-form-urlencoded"}},
    {"files": {"f": ("a.json", b"{}")}},  # multipart/form-data
    {"content": b'{"preset": "apollo-sm-jettison"}', "headers": {"Content-Type": "text/plain"}},
    {"content": b'{"preset": "apollo-sm-jettison"}'},  # a body and no Content-Type at all
]


@pytest.mark.parametrize("form", FORMS, ids=["urlencoded", "multipart", "text-plain", "no-type"])
def test_a_body_that_is_not_json_is_415_and_changes_nothing(open_reads, form):
    sweep = open_reads.post("/v1/sweeps", json={"scenario": short_scenario()}, headers=AUTH).json()["id"]
    before = open_reads.stored()
    targets = [("POST", "/v1/sweeps"), ("POST", f"/v1/sweeps/{sweep}/cancel")]
    targets.append(("DELETE", f"/v1/sweeps/{sweep}"))
    for method, path in targets:
        r = open_reads.request(method, path, headers={**AUTH, **form.get("headers", {})}, **_body(form))
        body = problem(r, 415)
        assert body["errors"] == [{"loc": ["header", "Content-Type"], "msg": "must be application/json"}]
        assert "application/json" in body["detail"]
    assert open_reads.stored() == before
    assert open_reads.get(f"/v1/sweeps/{sweep}").json()["status"] == "queued"  # not cancelled


def _body(form: dict) -> dict:
    return {k: v for k, v in form.items() if k != "headers"}


def test_a_bodiless_post_and_json_media_types_are_taken(open_reads):
    sweep = open_reads.post("/v1/sweeps", json={"scenario": short_scenario()}, headers=AUTH).json()["id"]
    r = open_reads.post(f"/v1/sweeps/{sweep}/cancel", headers=AUTH)  # no body, no Content-Type
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    r = open_reads.post(
        "/v1/sweeps",
        content=b'{"preset": "apollo-sm-jettison", "grid": {"factors": []}}',
        headers={**AUTH, "Content-Type": "application/vnd.slosh+json; charset=utf-8"},
    )
    assert r.status_code == 202, r.text


# ----- nosniff ------------------------------------------------------------------------------


def test_every_kind_of_answer_says_nosniff(open_reads):
    app = open_reads.app

    @app.get("/v1/boom")
    def boom() -> None:
        raise RuntimeError("kaboom")

    sweep = open_reads.post("/v1/sweeps", json={"scenario": short_scenario()}, headers=AUTH).json()["id"]
    open_reads.post(f"/v1/sweeps/{sweep}/cancel", headers=AUTH)
    answers = {
        "json": open_reads.get(f"/v1/sweeps/{sweep}"),
        "etag 304": open_reads.get(
            f"/v1/sweeps/{sweep}",
            headers={"If-None-Match": open_reads.get(f"/v1/sweeps/{sweep}").headers["etag"]},
        ),
        "event stream": open_reads.get(f"/v1/sweeps/{sweep}/events"),
        "dashboard": open_reads.get("/"),
        "static": open_reads.get("/static/dashboard.js"),
        "static 404": open_reads.get("/static/nope.js"),
        "404": open_reads.get("/v1/nope"),
        "405": open_reads.request("PUT", "/v1/health"),
        "401": open_reads.post(f"/v1/sweeps/{sweep}/cancel"),
        "415": open_reads.post("/v1/sweeps", content=b"a=b", headers={"Content-Type": "text/plain"}),
        "422": open_reads.post("/v1/sweeps", content=b"{", headers={**AUTH, **JSON}),
        "plot problem": open_reads.get(f"/v1/runs/{sweep}-0/plots/hill"),
        "500": open_reads.get("/v1/boom"),
    }
    assert answers["500"].status_code == 500 and answers["event stream"].status_code == 200
    for what, r in answers.items():
        assert r.headers.get("x-content-type-options") == "nosniff", (what, r.status_code, r.headers)


# ----- an empty key stops the commands at start -------------------------------------------------------


@pytest.mark.parametrize("command", ["serve", "worker"])
@pytest.mark.parametrize(
    ("env", "names"),
    [
        ({"SLOSH_API_KEY": ""}, "SLOSH_API_KEY"),
        ({"SLOSH_API_KEY": "   "}, "SLOSH_API_KEY"),
        ({"SLOSH_PROTECT_READS": "true"}, "SLOSH_PROTECT_READS"),
    ],
    ids=["empty", "blank", "protect-without-key"],
)
def test_a_refused_setting_exits_2_with_one_line(tmp_path, command, env, names):
    done = subprocess.run(
        [sys.executable, "-m", "slosh.cli", command, "--db", str(tmp_path / "slosh.db"), "--workers", "0"],
        env={**_clean_env(), **env},
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2, (done.stdout, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and names in lines[0] and "Traceback" not in done.stderr, done.stderr
    assert lines[0].startswith(f"slosh {command}: ")
    assert not (tmp_path / "slosh.db").exists()  # refused before anything was opened


def test_health_names_no_worker_host_or_run_when_reads_are_protected(protected, open_reads):
    """Health is open to all: under SLOSH_PROTECT_READS its worker states say what each does
    and for how long, not which run or where."""
    for local, hidden in ((protected, True), (open_reads, False)):
        store = Store(str(local.db))
        store.register_worker("host-a:42:abcd", 42, "host-a")
        store.heartbeat("host-a:42:abcd", [], lease_seconds=30, activity=("computing", "s1-7", 3.5))
        [w] = local.get("/v1/health").json()["worker_states"]
        assert (w["state"], w["compute_seconds"]) == ("computing", 3.5)
        named = (w["id"], w["host"], w["pid"], w["run_id"])
        assert named == ((None,) * 4 if hidden else ("host-a:42:abcd", "host-a", 42, "s1-7")), named
