"""Every FastAPI dependency in one place: settings, store, API key, paging, ETags."""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
from typing import Annotated, Any

from fastapi import Depends, Query, Request
from fastapi.responses import Response
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from slosh.settings import Settings
from slosh.store import Store

from .problems import ApiError

_bearer = HTTPBearer(auto_error=False, description="Needed on mutating endpoints when SLOSH_API_KEY is set.")


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_store(request: Request) -> Store:
    return request.app.state.store


SettingsDep = Annotated[Settings, Depends(get_settings)]
StoreDep = Annotated[Store, Depends(get_store)]


def require_api_key(
    settings: SettingsDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """401 unless the configured key (if any) is presented as a Bearer token."""
    if not settings.api_key:
        return
    if credentials is None or credentials.scheme.lower() != "bearer":
        raise ApiError(
            401, "this endpoint needs Authorization: Bearer <key>", headers={"WWW-Authenticate": "Bearer"}
        )
    if not hmac.compare_digest(credentials.credentials.encode(), settings.api_key.encode()):
        raise ApiError(
            401, "the API key is wrong", headers={"WWW-Authenticate": 'Bearer error="invalid_token"'}
        )


ApiKey = Depends(require_api_key)


class Page:
    """`page_size` and an opaque `page_token` (a keyset position) from the query."""

    def __init__(
        self,
        page_size: Annotated[int, Query(ge=1, le=1000, description="Items per page.")] = 100,
        page_token: Annotated[
            str | None, Query(max_length=200, description="From `next_page_token`.")
        ] = None,
    ) -> None:
        self.size = page_size
        self.position: int | None = None
        if page_token:
            try:
                data = json.loads(base64.urlsafe_b64decode(page_token.encode() + b"==="))
                self.position = int(data["k"])
            except Exception:  # any malformed token is the client's error
                raise ApiError(
                    422,
                    "page_token is not a token this service issued",
                    slug="validation",
                    errors=[{"loc": ["query", "page_token"], "msg": "invalid page token"}],
                ) from None

    @staticmethod
    def token(position: int) -> str:
        return base64.urlsafe_b64encode(json.dumps({"k": position}).encode()).decode().rstrip("=")


PageDep = Annotated[Page, Depends(Page)]


def etag_json(request: Request, payload: Any, status_code: int = 200) -> Response:
    """JSON with an ETag over its bytes; 304 when If-None-Match already has it."""
    body = json.dumps(payload, separators=(",", ":"), allow_nan=False).encode()
    tag = 'W/"' + hashlib.sha256(body).hexdigest()[:32] + '"'
    wanted = request.headers.get("if-none-match")
    if wanted:
        candidates = {c.strip() for c in wanted.split(",")}
        if "*" in candidates or tag in candidates or tag[2:] in candidates:
            return Response(status_code=304, headers={"ETag": tag})
    return Response(
        content=body, status_code=status_code, media_type="application/json", headers={"ETag": tag}
    )
