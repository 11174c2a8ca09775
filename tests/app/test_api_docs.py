"""/docs works offline: the Swagger UI page and its assets come from the package; docs/api.md's
examples of whole answers are the answers."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from slosh.app import create_app
from slosh.settings import Settings
from tests.service_helpers import InProcess


@pytest.fixture
def local(tmp_path) -> InProcess:
    return InProcess(create_app(Settings(db=str(tmp_path / "slosh.db"), workers=0)))


def test_the_swagger_ui_references_no_external_host(local):
    page = local.get("/docs")
    assert page.status_code == 200 and "swagger-ui" in page.text
    assert "://" not in page.text and not re.search(r'(?:src|href)="//', page.text)  # no host at all
    assert '"validatorUrl": null' in page.text
    assets = re.findall(r'(?:src|href)="([^"]+)"', page.text)
    assert len(assets) == 3 and all(a.startswith("/docs-assets/") for a in assets)
    for asset in assets:
        r = local.get(asset)
        assert r.status_code == 200 and len(r.content) > 500, asset
    assert local.get("/openapi.json").json()["info"]["title"] == "slosh sweep service"
    assert local.get("/redoc").status_code == 404  # no packaged ReDoc: off


def test_the_presets_example_of_api_md_is_the_answer(local):
    """docs/api.md shows GET /v1/presets' answer in full: every preset, as served."""
    text = (Path(__file__).parents[2] / "docs" / "api.md").read_text()
    shown = re.search(r"curl -s localhost:8000/v1/presets\n```\n\n```json\n(.*?)```", text, re.S)
    assert shown is not None
    assert json.loads(shown[1]) == local.get("/v1/presets").json()
