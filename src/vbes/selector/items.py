"""What a source of scene items is, and the training and held-out sources of a run: the
contract between the scene stores, the simulator's scenes (:mod:`vbes.selector.simdata`) and
the selector's batches (:mod:`vbes.selector.batches`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from vbes.config import ConfigError

if TYPE_CHECKING:
    from vbes.behaviors.base import LibrarySpec


class SceneSource(Protocol):
    """A map-style dataset of scene items."""

    def __len__(self) -> int: ...

    def __getitem__(self, index: int) -> dict[str, Any]: ...


@dataclass
class DataSplits:
    """Training and held-out scenes, and the behavior library their labels refer to."""

    train: SceneSource
    val: SceneSource
    behaviors: list[str]
    library: str
    """Name of the library spec the labels were collected with."""
    spec: LibrarySpec | None = None
    """That library spec itself, where known (mirroring scenes needs its behaviors' mirror images)."""
    digest: dict[str, Any] | None = None
    """The library's identity by content (:func:`vbes.behaviors.base.library_digest`): the stores'
    own where they carry one, else computed from ``spec`` (None where neither can be had)."""
    plans: dict[str, list[str]] | None = None
    """The collection plan digests of the ``train`` and ``val`` stores (None for scenes from
    the simulator): a resumed run must train on the same data."""
    use: dict[str, Any] | None = None
    """Which stores trained and which validated, and what the validation scenes are (held-out
    training objects, another store, or test scenes let in by the flag): recorded in summary.json."""
    scene_center: tuple[float, float, float] | None = None
    """Where the data's scenes are (their env's table-top centre, or the transport task's start
    region on its table): the grid belongs around it. None where unknown."""

    def __post_init__(self) -> None:
        if self.digest is None and self.spec is not None:
            self.digest = spec_digest(self.spec)


def spec_digest(spec: LibrarySpec) -> dict[str, Any] | None:
    """``library_digest(spec)``, or None where it cannot be computed here (a model file of a
    behavior missing on this machine): checks then fall back to the behavior names."""
    from vbes.behaviors.base import library_digest

    try:
        return library_digest(spec, f"library {spec.name!r}")
    except ConfigError:
        return None


def views_from_list(views: Sequence[Any], where: str = "views") -> dict[str, np.ndarray]:
    """Stack :class:`vbes.sim.View`-like objects (rgb, depth, K, world_T_cam) into item arrays,
    refusing views of different sizes."""
    if not views:
        raise ConfigError(f"{where}: expected at least one view")
    first = np.asarray(views[0].rgb).shape
    for i, v in enumerate(views):
        if np.asarray(v.rgb).shape != first or np.asarray(v.depth).shape != first[:2]:
            raise ConfigError(
                f"{where}[{i}]: expected a {first[1]} x {first[0]} view like views[0], "
                f"got rgb {np.asarray(v.rgb).shape} and depth {np.asarray(v.depth).shape}"
            )
    return {
        "rgb": np.stack([np.asarray(v.rgb) for v in views]),
        "depth": np.stack([np.asarray(v.depth, dtype=np.float32) for v in views]),
        "intrinsics": np.stack([np.asarray(v.K, dtype=np.float32) for v in views]),
        "world_T_cam": np.stack([np.asarray(v.world_T_cam, dtype=np.float32) for v in views]),
    }


def scene_center(header: dict[str, Any]) -> tuple[float, float, float] | None:
    """The scene centre a store's env header describes (see :attr:`DataSplits.scene_center`)."""
    scene = (header.get("env") or {}).get("scene") or {}
    xy = scene.get("region_center_xy", scene.get("table_center_xy"))
    if xy is None or "table_height" not in scene:
        return None
    return float(xy[0]), float(xy[1]), float(scene["table_height"])
