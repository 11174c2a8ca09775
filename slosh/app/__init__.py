"""The HTTP API (FastAPI): `create_app()` builds it on a store and settings."""

from .factory import create_app

__all__ = ["create_app"]
