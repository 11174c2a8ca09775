"""What the service serves is what ran: the preset's scenario posted back as an inline
scenario gives the same runs, bit for bit, as the preset itself.

Before validation was idempotent it did not: the attitude DCM was re-orthonormalized at
every validation, so the served copy ran with other last bits, and the chaotic Apollo
runs came out differently (1,240 of the study's 1,260 summaries changed).
"""

from __future__ import annotations

from tests.service_helpers import all_runs, comparable, wait_for

GRID = {
    "factors": [
        {"name": "C_f", "path": "tanks.0.friction_coefficient", "values": [100.0, 600.0]},
        {"name": "fill", "path": "tanks.0.particle.mass", "values": [8600.0, 3300.0]},
    ]
}


def _finished(client, body: dict) -> list[dict]:
    r = client.post("/v1/sweeps", json=body)
    assert r.status_code == 202, r.text
    sweep = wait_for(client, r.json()["id"], timeout=120)
    assert sweep["status"] == "succeeded", sweep
    return all_runs(client, sweep["id"])


def test_a_served_preset_posted_back_runs_exactly_as_the_preset(client):
    served = client.get("/v1/presets/apollo-sm-jettison").json()["scenario"]
    common = {"grid": GRID, "include_nominal": False, "history": "summary"}
    by_preset = _finished(client, {"preset": "apollo-sm-jettison", **common})
    posted_back = _finished(client, {"scenario": served, **common})
    for a, b in zip(by_preset, posted_back, strict=True):
        ra, rb = client.get(f"/v1/runs/{a['id']}").json(), client.get(f"/v1/runs/{b['id']}").json()
        assert ra["scenario"] == rb["scenario"]  # what ran, as stored
        assert comparable(a["summary"]) == comparable(b["summary"])
    # and what a run serves, posted back, runs as that run did
    run = client.get(f"/v1/runs/{by_preset[0]['id']}").json()
    again = _finished(client, {"scenario": run["scenario"], "include_nominal": False, "history": "summary"})
    assert comparable(again[0]["summary"]) == comparable(by_preset[0]["summary"])


def test_a_sweeps_own_request_posted_again_reproduces_every_summary(client):
    """Provenance: the sweep keeps its request as submitted and what accepted it; every
    summary says what computed it; the request posted again gives the same summaries."""
    import subprocess

    from slosh.provenance import environment

    posted = {"preset": "apollo-sm-jettison", "grid": GRID, "history": "summary"}
    first = _finished(client, posted)
    sweep = client.get(f"/v1/sweeps/{first[0]['id'].rsplit('-', 1)[0]}").json()
    here = {k: v for k, v in environment().items() if k != "git_dirty"}  # the server's is its own moment's
    assert {k: v for k, v in sweep["provenance"].items() if k != "git_dirty"} == here
    assert sweep["request"] == posted  # as submitted: no default filled in, nothing reordered
    assert list(sweep["request"]) == list(posted)
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    assert sweep["provenance"]["git_commit"] in (commit, None)  # None: not run from a checkout
    assert sweep["provenance"]["git_dirty"] in ((True, False) if commit else (None,))
    provenance = first[0]["summary"]["provenance"]
    assert {k: provenance[k] for k in here} == here
    assert (provenance["engine"], provenance["rtol"], provenance["max_step"]) == ("fast", 1e-8, 0.1)
    again = _finished(client, sweep["request"])
    assert [comparable(r["summary"]) for r in again] == [comparable(r["summary"]) for r in first]
