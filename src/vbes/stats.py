"""Success rates with their episode counts and 95% Wilson score intervals."""

from __future__ import annotations

import math
from dataclasses import dataclass

Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (sensible at 0, 1 and small n)."""
    if n <= 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)  # exact at the ends, not float noise
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return (lo, hi)


@dataclass(frozen=True)
class Rate:
    successes: int
    n: int

    @property
    def value(self) -> float:
        return self.successes / self.n if self.n else float("nan")

    @property
    def interval(self) -> tuple[float, float]:
        return wilson_interval(self.successes, self.n)

    def __str__(self) -> str:
        lo, hi = self.interval
        return f"{self.value:.3f} [{lo:.3f}, {hi:.3f}] (n={self.n})"

    def as_dict(self) -> dict[str, float | int]:
        lo, hi = self.interval
        return {"rate": self.value, "successes": self.successes, "n": self.n, "ci95_low": lo, "ci95_high": hi}


def object_bootstrap(
    successes: list[int] | tuple[int, ...],
    counts: list[int] | tuple[int, ...],
    draws: int = 10000,
    seed: int = 0,
) -> tuple[float, float]:
    """95% percentile interval of a success rate when episodes come in objects: objects are
    resampled with replacement, each with all of its episodes (``successes[i]`` of
    ``counts[i]`` for object i), so the interval is as wide as the objects make it, not the
    episodes (which share an object and are not independent)."""
    import numpy as np

    s, n = np.asarray(successes, dtype=np.float64), np.asarray(counts, dtype=np.float64)
    if s.shape != n.shape or s.ndim != 1 or not len(n) or np.any(n <= 0) or np.any(s < 0) or np.any(s > n):
        raise ValueError("object_bootstrap: expected one success count per object, 0 <= successes <= counts > 0")
    idx = np.random.default_rng(seed).integers(0, len(n), size=(draws, len(n)))
    rates = s[idx].sum(1) / n[idx].sum(1)
    lo, hi = np.quantile(rates, [0.025, 0.975])
    return (float(lo), float(hi))


def paired_object_bootstrap(
    a: list[int] | tuple[int, ...],
    b: list[int] | tuple[int, ...],
    counts: list[int] | tuple[int, ...],
    draws: int = 10000,
    seed: int = 0,
) -> tuple[float, float, float]:
    """Difference of two success rates scored on the same objects' episodes (``a[i]`` and
    ``b[i]`` successes of ``counts[i]`` for object i): the observed difference a - b and its 95%
    percentile interval from resampling objects, both rows together, so what the objects
    share (some are easy for every row) cancels."""
    import numpy as np

    x, y, n = (np.asarray(v, dtype=np.float64) for v in (a, b, counts))
    if not (x.shape == y.shape == n.shape) or x.ndim != 1 or not len(n) or np.any(n <= 0):
        raise ValueError("paired_object_bootstrap: expected one count per object in a, b and counts (> 0)")
    if np.any((x < 0) | (x > n) | (y < 0) | (y > n)):
        raise ValueError("paired_object_bootstrap: successes must lie in 0..counts")
    idx = np.random.default_rng(seed).integers(0, len(n), size=(draws, len(n)))
    diff = (x[idx].sum(1) - y[idx].sum(1)) / n[idx].sum(1)
    lo, hi = np.quantile(diff, [0.025, 0.975])
    return (float((x.sum() - y.sum()) / n.sum()), float(lo), float(hi))
