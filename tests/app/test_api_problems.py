"""Unexpected failures are problem documents too (in-process app on a real SQLite file)."""

from __future__ import annotations

import asyncio

import httpx

from slosh.app import create_app
from slosh.settings import Settings


def test_unexpected_error_is_a_logged_500_problem(tmp_path, caplog):
    app = create_app(Settings(db=str(tmp_path / "slosh.db")))

    @app.get("/v1/boom")
    def boom() -> None:
        raise RuntimeError("kaboom")

    async def call() -> httpx.Response:
        transport = httpx.ASGITransport(app=app, raise_app_exceptions=False)
        async with httpx.AsyncClient(transport=transport, base_url="http://test") as client:
            return await client.get("/v1/boom")

    r = asyncio.run(call())
    assert r.status_code == 500
    assert r.headers["content-type"].startswith("application/problem+json")
    body = r.json()
    assert body["status"] == 500 and "kaboom" not in body["detail"]
    assert any("unexpected error" in rec.getMessage() for rec in caplog.records)


def test_openapi_documents_problems(tmp_path):
    app = create_app(Settings(db=str(tmp_path / "slosh.db")))
    doc = app.openapi()
    assert "Problem" in doc["components"]["schemas"]
    post = doc["paths"]["/v1/sweeps"]["post"]
    assert "application/problem+json" in post["responses"]["422"]["content"]
    assert {"202", "401", "413", "422"} <= set(post["responses"])
