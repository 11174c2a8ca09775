"""OpenAPI `links`: from the answers that carry ids to the operations that take them.

A client (or a test generator such as schemathesis) reading the document learns that the
`id` of `POST /v1/sweeps`'s 202 is the `sweep_id` of every `/v1/sweeps/{sweep_id}/…`
operation, and a run list's first `id` the `run_id` of `/v1/runs/{run_id}/…`, instead of
guessing ids that only ever give 404s.
"""

from __future__ import annotations

from typing import Any

# (path, method, status) of an answer -> (path parameter it fills, JSON pointer to the value)
SOURCES: dict[tuple[str, str, str], tuple[str, str]] = {
    ("/v1/sweeps", "post", "202"): ("sweep_id", "/id"),
    ("/v1/sweeps", "get", "200"): ("sweep_id", "/sweeps/0/id"),
    ("/v1/sweeps/{sweep_id}", "get", "200"): ("sweep_id", "/id"),
    ("/v1/sweeps/{sweep_id}/runs", "get", "200"): ("run_id", "/runs/0/id"),
    ("/v1/sweeps/{sweep_id}/nominal", "get", "200"): ("run_id", "/runs/0/id"),
    ("/v1/sweeps/{sweep_id}/verify", "get", "200"): ("run_id", "/runs/0/id"),
    ("/v1/presets", "get", "200"): ("name", "/presets/0/name"),
}
# Operations a path parameter `name` means something else in (a plot's name, not a preset's).
NOT_LINKED = {("name", "/v1/sweeps/{sweep_id}/plots/{name}"), ("name", "/v1/runs/{run_id}/plots/{name}")}


def add_links(schema: dict[str, Any]) -> None:
    """Add a `links` entry to every SOURCES answer of `schema`, in place: one link per
    operation whose path takes that parameter (bar NOT_LINKED), by operationId."""
    paths = schema.get("paths", {})
    for (path, method, status), (parameter, pointer) in SOURCES.items():
        response = paths.get(path, {}).get(method, {}).get("responses", {}).get(status)
        if response is None:
            raise RuntimeError(f"openapi_links: no {status} answer of {method.upper()} {path}")
        links = {}
        for target, operations in paths.items():
            if "{" + parameter + "}" not in target or (parameter, target) in NOT_LINKED:
                continue
            for target_method, operation in operations.items():
                if (target, target_method) == (path, method) or "operationId" not in operation:
                    continue
                links[operation["operationId"]] = {
                    "operationId": operation["operationId"],
                    "parameters": {parameter: f"$response.body#{pointer}"},
                }
        response["links"] = links
