"""Interleaved timing of a candidate against a baseline, robust to a noisy shared machine."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass


@dataclass
class Comparison:
    name: str
    unit: str
    baseline: float  # seconds per call (median over rounds)
    candidate: float

    @property
    def ratio(self) -> float:
        """candidate time / baseline time (1.0 = no overhead)."""
        return self.candidate / self.baseline


def interleave(fns: Mapping[str, Callable[[], None]], calls: int, rounds: int = 5) -> dict[str, float]:
    """Median seconds per call of each of ``fns``: ``calls`` calls of each in turn, for
    ``rounds`` rounds (after one warm-up call each), so a slow spell of a shared machine
    falls on all of them alike."""
    times: dict[str, list[float]] = {name: [] for name in fns}
    for fn in fns.values():
        fn()
    for _ in range(rounds):
        for name, fn in fns.items():
            start = time.perf_counter()
            for _ in range(calls):
                fn()
            times[name].append((time.perf_counter() - start) / calls)
    return {name: statistics.median(t) for name, t in times.items()}


def compare(
    name: str,
    baseline: Callable[[], None],
    candidate: Callable[[], None],
    calls: int,
    rounds: int = 5,
    unit: str = "call",
) -> Comparison:
    """Time ``calls`` calls of each, alternating baseline and candidate for ``rounds`` rounds,
    and keep the median seconds per call of each."""
    t = interleave({"baseline": baseline, "candidate": candidate}, calls, rounds)
    return Comparison(name, unit, t["baseline"], t["candidate"])
