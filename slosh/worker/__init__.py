"""Worker processes: claim -> simulate -> store (slosh.executors.supervisor keeps N alive)."""

from .process import Worker

__all__ = ["Worker"]
