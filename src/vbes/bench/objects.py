"""``vbes bench objects``: building catalogues from scratch against rebuilding them from the cache.

The baseline is the cold build (an empty cache: every concave object decomposed by CoACD and
every object settle-checked); the measured case is the same build again, served from the
cache. Both run in this process on a fresh temporary cache folder.
"""

from __future__ import annotations

import os
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass

from vbes.objects.catalogue import build_catalogue, catalogue_config
from vbes.sim.settle import SettleCheck


@dataclass
class BuildTiming:
    presets: tuple[str, ...]
    workers: int
    objects: int
    rejected: int
    cold_s: float
    warm_s: float

    @property
    def speedup(self) -> float:
        return self.cold_s / self.warm_s


@contextmanager
def _cache_at(path: str):
    old = os.environ.get("VBES_CACHE_DIR")
    os.environ["VBES_CACHE_DIR"] = path
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("VBES_CACHE_DIR", None)
        else:
            os.environ["VBES_CACHE_DIR"] = old


def bench_objects(presets: tuple[str, ...] = ("grasp-small", "push-small"), workers: int = 2) -> BuildTiming:
    configs = [catalogue_config(p) for p in presets]
    times = []
    with tempfile.TemporaryDirectory(prefix="vbes-bench-cache-") as tmp, _cache_at(tmp):
        for _ in ("cold", "warm"):
            start = time.perf_counter()
            cats = [build_catalogue(c, validator=SettleCheck(), workers=workers) for c in configs]
            times.append(time.perf_counter() - start)
    names = {n for c in cats for n in list(c.objects) + list(c.rejected)}
    return BuildTiming(tuple(presets), workers, len(names), sum(len(c.rejected) for c in cats), times[0], times[1])


def format_timing(t: BuildTiming) -> str:
    return "\n".join(
        [
            f"{'measurement':<52} {'baseline':>10} {'vbes':>10} {'ratio':>7}",
            f"{'build ' + ' + '.join(t.presets) + f' ({t.workers} workers)':<52} "
            f"{t.cold_s:>8.1f} s {t.warm_s:>8.1f} s {t.warm_s / t.cold_s:>6.3f}x",
            f"baseline: empty cache; vbes: the same build from the cache "
            f"({t.objects} distinct objects, {t.rejected} rejected; {t.speedup:.0f}x faster)",
        ]
    )
