"""Progress reports yielded by long core entry points.

Long jobs are generators: they ``yield Progress(...)`` as they go and ``return`` their result
(available as ``StopIteration.value``). :func:`drain` runs one to the end.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Generator, TypeVar

__all__ = ["Progress", "Job", "drain", "collect"]

R = TypeVar("R")


@dataclass(frozen=True)
class Progress:
    """``done`` of ``total`` units of ``stage`` finished (total 0 = unknown)."""

    stage: str
    done: int
    total: int

    @property
    def fraction(self) -> float:
        return min(1.0, self.done / self.total) if self.total > 0 else 0.0


Job = Generator[Progress, None, R]


def drain(job: "Job[R]", on_progress: Callable[[Progress], None] | None = None) -> R:
    """Run ``job`` to completion, passing each progress report to ``on_progress``; return its result."""
    while True:
        try:
            p = next(job)
        except StopIteration as stop:
            return stop.value
        if on_progress is not None:
            on_progress(p)


def collect(job: "Job[R]") -> tuple[list, R]:
    """Run ``job`` to completion; return (every item it yielded, its result)."""
    items: list = []
    result = drain(job, items.append)
    return items, result
