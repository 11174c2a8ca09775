"""The OpenAPI document links the ids an answer carries to the operations that take them,
and following each link from a real answer reaches a real resource (not a 404)."""

from __future__ import annotations

import pytest

from slosh.app import create_app
from slosh.settings import Settings
from tests.service_helpers import InProcess, short_scenario


@pytest.fixture
def local(tmp_path) -> InProcess:
    return InProcess(create_app(Settings(db=str(tmp_path / "slosh.db"), workers=0)))


def _operations(spec: dict) -> dict[str, tuple[str, str]]:
    return {
        op["operationId"]: (path, method) for path, ops in spec["paths"].items() for method, op in ops.items()
    }


def _pointer(body, pointer: str):
    for part in pointer.strip("/").split("/"):
        body = body[int(part)] if isinstance(body, list) else body[part]
    return body


def test_every_operation_taking_an_id_is_linked_from_where_the_id_comes_from(local):
    spec = local.get("/openapi.json").json()
    created = spec["paths"]["/v1/sweeps"]["post"]["responses"]["202"]["links"]
    takes_sweep = {
        op["operationId"]
        for path, ops in spec["paths"].items()
        if "{sweep_id}" in path
        for op in ops.values()
    }
    assert set(created) == takes_sweep and len(takes_sweep) >= 15
    listed = spec["paths"]["/v1/sweeps/{sweep_id}/runs"]["get"]["responses"]["200"]["links"]
    takes_run = {
        op["operationId"] for path, ops in spec["paths"].items() if "{run_id}" in path for op in ops.values()
    }
    assert set(listed) == takes_run and len(takes_run) >= 3
    assert all(link["parameters"] == {"run_id": "$response.body#/runs/0/id"} for link in listed.values())


def test_following_the_links_of_real_answers_reaches_real_resources(local):
    spec = local.get("/openapi.json").json()
    operations = _operations(spec)
    r = local.post("/v1/sweeps", json={"scenario": short_scenario(), "include_nominal": False})
    assert r.status_code == 202, r.text
    answers = {("/v1/sweeps", "post", "202"): r.json()}
    answers[("/v1/sweeps/{sweep_id}/runs", "get", "200")] = local.get(
        f"/v1/sweeps/{r.json()['id']}/runs"
    ).json()
    answers[("/v1/presets", "get", "200")] = local.get("/v1/presets").json()
    followed = 0
    for (path, method, status), body in answers.items():
        for operation_id, link in spec["paths"][path][method]["responses"][status]["links"].items():
            target, target_method = operations[link["operationId"]]
            if target_method != "get" or ("{name}" in target and "plots" in target):
                continue
            answers_200 = spec["paths"][target]["get"]["responses"]["200"].get("content", {})
            if "text/event-stream" in answers_200:  # a stream of an unfinished sweep never ends
                continue
            url = target
            for name, expression in link["parameters"].items():
                url = url.replace("{" + name + "}", str(_pointer(body, expression.split("#", 1)[1])))
            assert "{" not in url, (operation_id, url)
            answer = local.get(url)
            assert answer.status_code in (200, 409), (url, answer.status_code, answer.text)  # 409: not run
            followed += 1
    assert followed >= 12
