"""Sweep requests and grid expansion: the domain layer between the API and the store."""

from .grid import ExpandedRun, Expansion, GridError, expand
from .models import ENGINES, Factor, Grid, SweepRequest

__all__ = ["ENGINES", "ExpandedRun", "Expansion", "Factor", "Grid", "GridError", "SweepRequest", "expand"]
