"""One router per resource; `data_router` makes the routers of the API's data."""

from fastapi import APIRouter

from ..deps import ReadKey
from ..problems import problem_responses
from ..strict_json import StrictRoute


def data_router(**options) -> APIRouter:
    """A router whose bodies are strict JSON and whose reads, too, need the key under
    SLOSH_PROTECT_READS (every router but health's and the dashboard's)."""
    return APIRouter(
        dependencies=[ReadKey], responses=problem_responses(401), route_class=StrictRoute, **options
    )
