"""The stop rule (request `stop_when`): the shortest index-ordered prefix whose interval is narrow enough.

Pure: the store reads the outcomes and writes the stop (slosh.store.sweeps), the worker
calls this in between (slosh.execution.leases.apply_stop_rules). Definitions:

- The *prefix of length n* is the grid runs of index < n. With dispersions run
  i = s * C + c is sample s in grid cell c, so a prefix of k * C runs is k whole replicas
  of the grid; the rule's `step` is C (1 without a grid), and only the lengths n that are
  multiples of `step` are checked, never more than the sweep's grid runs.
- A length n is *checked* once every grid run of its prefix has finished: n is at most
  the *finished prefix*, the lowest index of a grid run still queued or running (the
  sweep's grid run count when there is none).
- It is *eligible* when n >= `min_runs`: min_runs counts the grid runs in the prefix,
  whatever became of them, so it bounds what is spent before a stop; the intervals count
  the succeeded and failed ones (a failed run is unknown in them).
- It *meets* the rule when, in every grid cell, the interval of the cell's counts over
  the prefix (retrograde, not_retrograde, unknown over its succeeded and failed grid runs
  of index < n, as the tally counts them: slosh.sweeps.intervals.retrograde_interval with
  the rule's method and confidence) has `half_width <= interval_half_width`. Run i is in
  cell i mod `step`. Per cell, not pooled: the cells share their draws (common random
  numbers), so a pooled interval would treat correlated runs as independent, and what an
  engineer quotes is each configuration's probability.
- The sweep stops at the first eligible length that meets the rule (`stopped_at`); the
  runs of index >= n are then not needed.

Whether a length meets the rule depends on the outcomes of runs 0..n-1 alone, and the
lengths are checked in order, so the stop is the same whoever computed which run and in
what order they finished. The lengths are checked incrementally, each once: the store
keeps the last length checked (`stop_checked`) and the counts below it are carried in
(`Counts`), so that a check looks at the new runs only.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from .intervals import DEFAULT_CONFIDENCE, DEFAULT_METHOD, Interval, retrograde_interval

SUCCEEDED, FAILED = "succeeded", "failed"  # slosh.store.RunStatus (the store is not imported here)


@dataclass(frozen=True)
class StopRule:
    """A sweep's stored stop rule: the request's stop_when plus the prefix `step`."""

    interval_half_width: float
    method: str = DEFAULT_METHOD
    confidence: float = DEFAULT_CONFIDENCE
    min_runs: int = 30
    step: int = 1

    @classmethod
    def from_dict(cls, rule: Mapping) -> StopRule:
        return cls(
            interval_half_width=float(rule["interval_half_width"]),
            method=rule.get("method", DEFAULT_METHOD),
            confidence=float(rule.get("confidence", DEFAULT_CONFIDENCE)),
            min_runs=int(rule.get("min_runs", 30)),
            step=max(1, int(rule.get("step", 1))),
        )

    def lengths(self, checked: int, finished: int, total: int) -> range:
        """The prefix lengths to check now: the multiples of `step` above `checked` (the last
        length checked) and at most `finished` (the finished prefix) and `total`."""
        first = (checked // self.step + 1) * self.step
        return range(first, min(finished, total) + 1, self.step)

    def met(self, cells: Sequence[Counts]) -> bool:
        """Whether every cell's interval is narrow enough (eligibility aside)."""
        for counts in cells:
            interval = counts.interval(self.method, self.confidence)
            if interval is None or interval.half_width > self.interval_half_width:
                return False
        return True


@dataclass(frozen=True)
class Counts:
    """Grid runs of a prefix by outcome, as the tally counts them: `retrograde` (flagged,
    incomplete ones included), `not_retrograde` (complete, not flagged), `unknown`
    (incomplete and not flagged, or failed: no answer). Cancelled runs are in none."""

    retrograde: int = 0
    not_retrograde: int = 0
    unknown: int = 0

    @property
    def counted(self) -> int:
        """The runs in these counts: succeeded and failed."""
        return self.retrograde + self.not_retrograde + self.unknown

    def add(self, status: str, retrograde: bool | None, incomplete: bool | None) -> Counts:
        """These counts with one more grid run (its status and result's flags)."""
        if status == FAILED:
            return Counts(self.retrograde, self.not_retrograde, self.unknown + 1)
        if status != SUCCEEDED:
            return self
        if retrograde:
            return Counts(self.retrograde + 1, self.not_retrograde, self.unknown)
        if incomplete:
            return Counts(self.retrograde, self.not_retrograde, self.unknown + 1)
        return Counts(self.retrograde, self.not_retrograde + 1, self.unknown)

    def interval(self, method: str, confidence: float) -> Interval | None:
        return retrograde_interval(
            self.retrograde, self.not_retrograde, self.unknown, method=method, confidence=confidence
        )


def first_stop(
    rule: StopRule,
    outcomes: Iterable[Mapping],
    *,
    checked: int = 0,
    before: Sequence[Counts] | None = None,
    finished: int | None = None,
    total: int | None = None,
) -> tuple[int | None, int]:
    """The first prefix length above `checked` that stops the sweep, and the last length checked.

    `outcomes` are the grid runs from index `checked` on, in index order and without gaps,
    each a mapping with "status", "retrograde" and "incomplete" (None without a result);
    `before` the counts of the runs below `checked`, one per grid cell (index mod `step`;
    default: none). The lengths checked go up to `finished` and `total` (default: as far
    as `outcomes` go). Returns (n, n) when length n stops the sweep, else (None, the last
    length checked, or `checked` if none was). Checking in pieces, each from where the
    last left off, gives the same n as checking all at once.
    """
    rows = list(outcomes)
    end = checked + len(rows)
    finished = end if finished is None else min(finished, end)
    lengths = rule.lengths(checked, finished, end if total is None else total)
    cells = list(before) if before is not None else [Counts()] * rule.step
    if len(cells) != rule.step:
        raise ValueError(f"{len(cells)} cells of counts for a rule of step {rule.step}")
    at, last = checked, checked
    for n in lengths:
        for i in range(at, n):
            row = rows[i - checked]
            cells[i % rule.step] = cells[i % rule.step].add(
                row["status"], row["retrograde"], row["incomplete"]
            )
        at = last = n
        if n >= rule.min_runs and rule.met(cells):
            return n, n
    return None, last
