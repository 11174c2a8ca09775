"""Worker processes (claim -> simulate -> store) and the supervisor that keeps N of them alive."""

from .process import Worker
from .supervisor import Supervisor

__all__ = ["Supervisor", "Worker"]
