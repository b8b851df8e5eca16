"""Interaction-label data: scenes rendered once from every camera, trials of behaviors run
from them, collected in parallel into a resumable zarr store and read by a lazy Dataset.

``SceneDataset`` and ``collate`` need PyTorch and are imported on first use, so collecting
does not load it; collections run through :func:`vbes.data.collect.collect`.
"""

from __future__ import annotations

from typing import Any

from vbes.data.plan import CollectConfig, ScenePlan, make_plan
from vbes.data.schema import SCHEMA_VERSION
from vbes.data.store import SceneStore

__all__ = [
    "SCHEMA_VERSION",
    "CollectConfig",
    "SceneDataset",
    "ScenePlan",
    "SceneStore",
    "collate",
    "make_plan",
]


def __getattr__(name: str) -> Any:
    if name in ("SceneDataset", "collate"):
        from vbes.data import dataset

        return getattr(dataset, name)
    raise AttributeError(f"module 'vbes.data' has no attribute {name!r}")
