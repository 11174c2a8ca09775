"""Property-based checks of the whole API against its own /openapi.json (schemathesis).

Runs in-process (ASGI) on a real SQLite file with no workers: queued runs stay queued.
Checks: no 5xx ever, responses conform to the documented schemas, status codes and
content types.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from slosh.app import create_app
from slosh.settings import Settings

_db = Path(tempfile.mkdtemp(prefix="slosh-schemathesis-")) / "slosh.db"
app = create_app(Settings(db=str(_db), workers=0, max_runs_per_sweep=200, max_history_points=1000))
schema = schemathesis.openapi.from_asgi("/openapi.json", app)


@schema.parametrize()
@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
def test_api_conforms(case):
    case.call_and_validate(
        checks=[
            not_a_server_error,
            response_schema_conformance,
            status_code_conformance,
            content_type_conformance,
        ],
        excluded_checks=[],
    )
