"""Interleaved timing of a candidate against a baseline, robust to a noisy shared machine."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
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
    base_t, cand_t = [], []
    baseline()
    candidate()
    for _ in range(rounds):
        for fn, out in ((baseline, base_t), (candidate, cand_t)):
            start = time.perf_counter()
            for _ in range(calls):
                fn()
            out.append((time.perf_counter() - start) / calls)
    return Comparison(name, unit, statistics.median(base_t), statistics.median(cand_t))
