"""``budget.minutes``: a plan (e.g. ``stage=all``) within a wall-clock budget.

The budget is split across the plan's steps by ``budget.shares``. When a step starts it gets its
share of the time that is left, ``left * share / (its share + the shares of the steps after it)``,
so what an earlier step leaves (a stage stopped by its stop rule, a fast evaluation) goes to the
later ones, and what it overran is taken from them. A training stage stops at its allotment
(``stop_<S> = "time"``); the evaluation starts no adversary after its allotment and stops the
gradient falsifier there. Steps without a share (the export) take what they take.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager


class TimeBudget:
    """The allotments of one invocation's plan.

    Args:
        minutes: the budget; ``None``: no limit (every allotment is ``None``).
        shares: step -> its share (any positive weights; only their ratios count).
        plan: the steps in the order they run.
    """

    def __init__(
        self, minutes: float | None, shares: Mapping[str, float], plan: Sequence[str], clock=time.monotonic
    ):
        if minutes is not None and not minutes > 0:
            raise ValueError(f"budget.minutes must be > 0 or null, got {minutes}")
        bad = {k: v for k, v in shares.items() if not v > 0}
        if bad:
            raise ValueError(f"budget.shares must be > 0, got {bad}")
        self.minutes, self.clock = minutes, clock
        self.shares = {step: float(shares[step]) for step in plan if step in shares}
        self.start = clock()
        self.allotted: dict[str, float] = {}
        self.spent: dict[str, float] = {}

    def used(self) -> float:
        """Seconds since the budget started."""
        return self.clock() - self.start

    def allot(self, step: str) -> float | None:
        """Seconds ``step`` may use from now; ``None`` without a budget or a share."""
        if self.minutes is None or step not in self.shares:
            return None
        steps = list(self.shares)
        rest = sum(self.shares[s] for s in steps[steps.index(step) :])
        seconds = max(self.minutes * 60 - self.used(), 0.0) * self.shares[step] / rest
        self.allotted[step] = seconds
        return seconds

    @contextmanager
    def step(self, step: str) -> Iterator[float | None]:
        """Run ``step`` under its allotment (:meth:`allot`, yielded) and record the seconds it
        took, share or not (``spent``)."""
        start = self.clock()
        try:
            yield self.allot(step)
        finally:
            self.spent[step] = self.clock() - start

    def metrics(self) -> dict:
        """What ``metrics.json`` records: the budget, each step's allotment
        (``budget_seconds_<step>``) and the seconds each finished step took
        (``budget_spent_<step>``, the export's included)."""
        if self.minutes is None:
            return {}
        return {
            "budget_minutes": self.minutes,
            **{f"budget_seconds_{step}": s for step, s in self.allotted.items()},
            **{f"budget_spent_{step}": s for step, s in self.spent.items()},
        }
