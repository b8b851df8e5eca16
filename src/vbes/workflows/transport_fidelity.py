"""``vbes bench transport-fidelity``: do a preset's few particles give the outcomes many would?

Each sampled trial (a filled item's configuration and a pour behavior, from one seed) runs twice:
once with the catalogue's fill, once with the same quantity as ``fine_count`` particles (the same
total volume and mass: the radius shrinks by the cube root of the count ratio). The figure is the
agreement of the two outcomes, with its Wilson interval. Beside it are the agreement among trials
where either run succeeded (a library that always fails agrees trivially) and the time ratio.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from vbes.behaviors.base import build_library
from vbes.behaviors.library import library_spec
from vbes.behaviors.runner import run_episode
from vbes.config import ConfigError, require
from vbes.objects.containers import Contents, TransportItem
from vbes.objects.transport_items import build_transport_catalogue, transport_catalogue_config
from vbes.sim.settle import SettleCheck
from vbes.sim.transport import TransportEnv
from vbes.stats import Rate


def fine_item(item: TransportItem, count: int) -> TransportItem:
    """``item`` with its contents as ``count`` particles of the same total volume and mass."""
    if item.contents is None:
        raise ConfigError(f"items[{item.name}]: a rigid item has no particles to refine")
    c = item.contents
    ratio = c.count / count
    fine = Contents(c.kind, count, radius=c.radius * ratio ** (1 / 3), mass=c.mass * ratio)
    return dataclasses.replace(item, name=f"{item.name}~{count}", contents=fine)


@dataclass
class FidelityResult:
    rows: list[dict[str, Any]]
    coarse_s: float
    fine_s: float

    def summary(self) -> dict[str, Any]:
        agree = sum(r["coarse"] == r["fine"] for r in self.rows)
        either = [r for r in self.rows if r["coarse"] or r["fine"]]
        agree_either = sum(r["coarse"] == r["fine"] for r in either)
        return {
            "trials": len(self.rows),
            "agreement": Rate(agree, len(self.rows)).as_dict(),
            "agreement_where_either_succeeded": Rate(agree_either, len(either)).as_dict(),
            "coarse_success": Rate(sum(r["coarse"] for r in self.rows), len(self.rows)).as_dict(),
            "fine_success": Rate(sum(r["fine"] for r in self.rows), len(self.rows)).as_dict(),
            "seconds": {"coarse": round(self.coarse_s, 1), "fine": round(self.fine_s, 1)},
            "time_ratio": round(self.fine_s / max(self.coarse_s, 1e-9), 2),
        }


def transport_fidelity(
    catalogue: str = "transport-small", trials: int = 100, fine_count: int = 1000, seed: int = 0, split: str = "train"
) -> FidelityResult:
    """Run ``trials`` sampled (filled configuration, pour behavior) pairs coarse and fine."""
    require(trials >= 1, "trials", "an integer >= 1", trials)
    require(fine_count >= 1, "fine_count", "an integer >= 1", fine_count)
    cat = build_transport_catalogue(transport_catalogue_config(catalogue), SettleCheck())
    confs = [c for c in cat.configurations[split] if cat.items[c.object].contents is not None]
    if not confs:
        raise ConfigError(f"catalogue {catalogue!r}: no granular or liquid configurations in split {split!r}")
    pours = [b for b in build_library(library_spec("transport-26")) if b.params.mode == "pour"]
    rng = np.random.default_rng(seed)
    env = TransportEnv(max_episode_steps=420)
    rows, coarse_s, fine_s = [], 0.0, 0.0
    for _ in range(trials):
        conf = confs[int(rng.integers(len(confs)))]
        behavior = pours[int(rng.integers(len(pours)))]
        episode = int(rng.integers(2**31 - 1))
        item = cat.items[conf.object]
        outcomes = []
        for variant in (item, fine_item(item, fine_count)):
            start = time.perf_counter()
            result = run_episode(env, behavior, episode, {"item": variant, "yaw": conf.yaw})
            outcomes.append(int(result.success))
            elapsed = time.perf_counter() - start
            if variant is item:
                coarse_s += elapsed
            else:
                fine_s += elapsed
        rows.append(
            {
                "item": conf.object,
                "behavior": behavior.name,
                "seed": episode,
                "coarse": outcomes[0],
                "fine": outcomes[1],
            }
        )
    env.close()
    return FidelityResult(rows, coarse_s, fine_s)
