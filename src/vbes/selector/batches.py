"""From scene items (the data contract of ``vbes.data.SceneDataset``) to network batches.

An item is a dict of numpy arrays: ``rgb`` uint8 [S, H, W, 3], ``depth`` float32 [S, H, W]
(z-depth, metres), ``intrinsics`` [S, 3, 3], ``world_T_cam`` [S, 4, 4] (OpenCV camera to
world), ``box_center`` [3], ``box_half_extents`` [3] (world axis-aligned box), ``labels`` [N]
(success per behavior), ``label_mask`` [N] (1 where the behavior was tried), and ``category``,
``object`` (str), ``scene`` (int). Every view is checked before use (sizes, finite depth,
rigid extrinsics): bad input is a one-line :class:`ConfigError` naming it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import Tensor

from vbes import geometry
from vbes.config import ConfigError
from vbes.selector.items import DataSplits, SceneSource, scene_center
from vbes.sim.sensors import SensorNoiseConfig, corrupt_views

if TYPE_CHECKING:
    pass

ARRAY_KEYS = ("rgb", "depth", "intrinsics", "world_T_cam", "box_center", "box_half_extents", "labels", "label_mask")


@dataclass
class ViewBatch:
    """Posed RGB-D views, ``B x S`` of them."""

    rgb: Tensor  # B x S x 3 x H x W float in [0, 1]
    depth: Tensor  # B x S x H x W
    K: Tensor  # B x S x 3 x 3
    world_T_cam: Tensor  # B x S x 4 x 4

    @property
    def image_size(self) -> tuple[int, int]:
        return int(self.depth.shape[-2]), int(self.depth.shape[-1])

    def select(self, index: Tensor) -> ViewBatch:
        """Views ``index [B, S']`` of each item."""

        def take(t: Tensor) -> Tensor:
            idx = index.reshape(*index.shape, *([1] * (t.dim() - 2))).expand(-1, -1, *t.shape[2:])
            return torch.gather(t, 1, idx)

        return ViewBatch(take(self.rgb), take(self.depth), take(self.K), take(self.world_T_cam))

    def to(self, device: torch.device | str) -> ViewBatch:
        return ViewBatch(*(t.to(device) for t in (self.rgb, self.depth, self.K, self.world_T_cam)))


@dataclass
class SceneBatch:
    """What one training or validation step needs."""

    inputs: ViewBatch
    query: ViewBatch | None
    """One held-out view per item (view prediction), when there are views to spare."""
    targets: ViewBatch
    """The views whose point clouds make the occupancy target."""
    box_center: Tensor  # B x 3
    box_half_extents: Tensor  # B x 3
    labels: Tensor | None  # B x N
    label_mask: Tensor | None  # B x N
    others: ViewBatch | None = None
    """A second set of input views per item, disjoint from the inputs and the query (for the
    view-consistency loss), where asked for."""

    def to(self, device: torch.device | str) -> SceneBatch:
        def move(t: Any) -> Any:
            return None if t is None else t.to(device)

        return SceneBatch(
            *(move(t) for t in (self.inputs, self.query, self.targets, self.box_center, self.box_half_extents)),
            move(self.labels),
            move(self.label_mask),
            move(self.others),
        )


def corrupt_view_batch(views: ViewBatch, noise: SensorNoiseConfig, rng: np.random.Generator) -> ViewBatch:
    """``views`` as a real camera would give them (:func:`vbes.sim.sensors.corrupt_views`),
    each item's views drawn from ``rng`` in order."""
    rgb = views.rgb.permute(0, 1, 3, 4, 2).cpu().numpy()
    depth, poses = views.depth.cpu().numpy(), views.world_T_cam.cpu().numpy()
    out = [corrupt_views(rgb[b], depth[b], poses[b], noise, rng) for b in range(len(depth))]
    new_rgb, new_depth, new_pose = (torch.from_numpy(np.stack(parts)) for parts in zip(*out, strict=True))
    new_rgb = new_rgb.permute(0, 1, 4, 2, 3).to(views.rgb)
    return ViewBatch(new_rgb, new_depth.to(views.depth), views.K, new_pose.to(views.world_T_cam))


def corrupt_inputs(batch: SceneBatch, noise: SensorNoiseConfig | None, rng: np.random.Generator) -> SceneBatch:
    """The batch with its input views (and the second input set) as a real camera would give
    them; the occupancy targets and the held-out query view stay as rendered."""
    if noise is None:
        return batch
    others = None if batch.others is None else corrupt_view_batch(batch.others, noise, rng)
    return replace(batch, inputs=corrupt_view_batch(batch.inputs, noise, rng), others=others)


def check_views(
    rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, world_T_cam: np.ndarray, where: str = "views"
) -> None:
    """One-line ConfigError unless the views are usable: S x H x W x 3 colour, S x H x W finite
    depth of the same size, S x 3 x 3 intrinsics, S x 4 x 4 rigid extrinsics."""
    rgb, depth, K, world_T_cam = (np.asarray(a) for a in (rgb, depth, K, world_T_cam))
    if rgb.ndim != 4 or rgb.shape[-1] != 3:
        raise ConfigError(f"{where}.rgb: expected S x H x W x 3 colour images, got shape {rgb.shape}")
    s = rgb.shape[0]
    if depth.shape != rgb.shape[:3]:
        raise ConfigError(f"{where}.depth: expected shape {rgb.shape[:3]} (one per colour image), got {depth.shape}")
    if K.shape != (s, 3, 3):
        raise ConfigError(f"{where}.intrinsics: expected shape {(s, 3, 3)}, got {K.shape}")
    if world_T_cam.shape != (s, 4, 4):
        raise ConfigError(f"{where}.world_T_cam: expected shape {(s, 4, 4)}, got {world_T_cam.shape}")
    for i in range(s):
        bad = int((~np.isfinite(depth[i])).sum())
        if bad:
            raise ConfigError(f"{where}[{i}].depth: expected finite depth, got {bad} NaN/inf pixels")
        if not np.all(np.isfinite(K[i])) or K[i, 0, 0] <= 0 or K[i, 1, 1] <= 0:
            raise ConfigError(f"{where}[{i}].intrinsics: expected finite focal lengths > 0, got {K[i].tolist()}")
        if not geometry.is_rigid(world_T_cam[i], tol=1e-4):
            raise ConfigError(
                f"{where}[{i}].world_T_cam: expected a rigid transform, got {np.round(world_T_cam[i], 4).tolist()}"
            )


def collate(items: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Stack items into tensors with a leading batch dimension (strings and ints as lists)."""
    shapes = {tuple(np.shape(it["rgb"])) for it in items}
    if len(shapes) > 1:
        raise ConfigError(f"batch: scenes have views of different sizes {sorted(shapes)}; use one image size")
    out: dict[str, Any] = {}
    for key in items[0]:
        values = [it[key] for it in items]
        if key in ARRAY_KEYS:
            out[key] = torch.from_numpy(np.stack([np.asarray(v) for v in values]))
        else:
            out[key] = list(values)
    return out


def view_batch(rgb: Tensor, depth: Tensor, K: Tensor, world_T_cam: Tensor) -> ViewBatch:
    """Network-ready views from collated arrays (``rgb`` uint8 B x S x H x W x 3)."""
    return ViewBatch(rgb.permute(0, 1, 4, 2, 3).float() / 255.0, depth.float(), K.float(), world_T_cam.float())


def choose_views(count: int, batch: int, input_views: int, target_views: int, rng: np.random.Generator) -> tuple:
    """Per item a random order of its ``count`` views: the inputs, the query (or None), the
    occupancy-target views (all of them up to ``target_views``) and a second input set after
    the query (None when there are too few views)."""
    if count < input_views:
        raise ConfigError(f"data: scenes have {count} views, the config lifts input_views={input_views}")
    order = torch.from_numpy(np.stack([rng.permutation(count) for _ in range(batch)]))
    inputs = order[:, :input_views]
    query = order[:, input_views : input_views + 1] if count > input_views else None
    targets = order[:, : max(input_views + 1, min(target_views, count))]
    others = order[:, input_views + 1 : 2 * input_views + 1] if count > 2 * input_views else None
    return inputs, query, targets, others


def to_batch(
    collated: dict[str, Any],
    input_views: int,
    target_views: int,
    rng: np.random.Generator,
    labels: bool = True,
    others: bool = False,
    rows: tuple[int, int] | None = None,
) -> SceneBatch:
    """A :class:`SceneBatch` from collated items, with the views of every item drawn by ``rng``;
    ``others``: with a second input set (the draw of the rest is the same either way).
    ``rows = (first, size)``: the items are rows ``first, first + 1, ...`` of a batch of ``size``,
    whose views are all drawn, so that every process of a data-parallel step, each collating
    its own rows, takes the views one process would (and leaves ``rng`` where it would)."""
    for b in range(collated["rgb"].shape[0]):
        check_views(
            collated["rgb"][b].numpy(),
            collated["depth"][b].numpy(),
            collated["intrinsics"][b].numpy(),
            collated["world_T_cam"][b].numpy(),
            where=f"scene {_scene_name(collated, b)} views",
        )
    views = view_batch(collated["rgb"], collated["depth"], collated["intrinsics"], collated["world_T_cam"])
    b, s = views.depth.shape[:2]
    first, size = (0, b) if rows is None else rows
    if not 0 <= first <= size - b:
        raise ConfigError(f"rows: expected {b} rows from {first} within a batch of {size}")
    drawn = choose_views(s, size, input_views, target_views, rng)
    inputs, query, targets, second = (None if v is None else v[first : first + b] for v in drawn)
    if others and second is None:
        raise ConfigError(f"data: scenes have {s} views, a second input set needs {2 * input_views + 1}")
    return SceneBatch(
        inputs=views.select(inputs),
        query=None if query is None else views.select(query),
        targets=views.select(targets),
        box_center=collated["box_center"].float(),
        box_half_extents=collated["box_half_extents"].float(),
        labels=collated["labels"].float() if labels and "labels" in collated else None,
        label_mask=collated["label_mask"].float() if labels and "label_mask" in collated else None,
        others=views.select(second) if others and second is not None else None,
    )


def _scene_name(collated: dict[str, Any], b: int) -> str:
    scene = collated.get("scene")
    return str(scene[b]) if scene is not None else str(b)


def split_by_object(objects: Sequence[str], fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """Item indices of training and held-out objects: a seeded ``fraction`` of the distinct
    object names (at least one, and at least one left to train on)."""
    names = sorted(set(objects))
    if len(names) < 2:
        raise ConfigError(f"data: validation holds out objects, but all scenes show one object ({names})")
    rng = np.random.default_rng(seed)
    held = set(rng.permutation(names)[: min(len(names) - 1, max(1, round(fraction * len(names))))])
    train = [i for i, o in enumerate(objects) if o not in held]
    val = [i for i, o in enumerate(objects) if o in held]
    return train, val


class Subset:
    """Items ``indices`` of a source."""

    def __init__(self, source: SceneSource, indices: Sequence[int]):
        self.source, self.indices = source, list(indices)

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, index: int) -> dict[str, Any]:
        return self.source[self.indices[index]]

    @property
    def objects(self) -> list[str]:
        """The object of each item, where the source lists them (AttributeError where not)."""
        names = self.source.objects
        return [names[i] for i in self.indices]


class Concat:
    """The items of several sources one after another (scene stores of one library, e.g.
    collected on different machines), with their ``objects`` where every source lists them."""

    def __init__(self, sources: Sequence[Any]):
        self.sources: list[Any] = list(sources)
        self.offsets = np.cumsum([0] + [len(s) for s in self.sources])

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def __getitem__(self, index: int) -> dict[str, Any]:
        if not 0 <= index < len(self):
            raise IndexError(f"item {index} of {len(self)}")
        k = int(np.searchsorted(self.offsets, index, side="right")) - 1
        return self.sources[k][index - int(self.offsets[k])]

    @property
    def objects(self) -> list[str]:
        return [o for s in self.sources for o in s.objects]

    def set_epoch(self, epoch: int) -> None:
        for s in self.sources:
            set_epoch(s, epoch)


def open_data(
    spec: str,
    views: int,
    val_fraction: float = 0.25,
    seed: int = 0,
    progress: bool = True,
    val_spec: str | None = None,
    test_set: bool = False,
) -> DataSplits:
    """Training data named on the command line: ``sim:CATALOGUE[:SCENES]`` renders scenes straight
    from the simulator (synthetic labels; for development and tests), anything else is a scene
    store written by ``vbes collect``, or several of one library separated by commas, read with
    ``views`` views drawn per item. ``val_spec``: other stores (held-out objects collected with
    every behavior) to validate on. The test split is sealed (docs/evaluation.md): validation
    stores holding test objects of the training catalogues, or test-only objects, are refused,
    and the training stores' own test scenes are left out, unless ``test_set``
    (``--i-know-this-is-the-test-set``)."""
    if spec.startswith("sim:"):
        if val_spec is not None:
            raise ConfigError("--val-data: validation stores go with scene stores in --data, not sim:")
        from vbes.selector.simdata import SimSceneConfig, sim_splits

        parts = spec.split(":")
        if len(parts) > 3 or (len(parts) == 3 and not parts[2].isdigit()):
            raise ConfigError(f"--data {spec!r}: expected sim:CATALOGUE or sim:CATALOGUE:SCENES")
        config = SimSceneConfig(catalogue=parts[1], seed=seed)
        if len(parts) == 3:
            config.train_scenes = int(parts[2])
            config.val_scenes = max(1, int(parts[2]) // 4)
        return sim_splits(config, progress=progress)
    train = _stores(spec, "--data")
    if val_spec is not None:
        val = _stores(val_spec, "--val-data", like=train[0])
        trained = {str(t.header.get("plan_digest")): t.path for t in train}
        for v in val:  # validating on the training scenes would inflate every figure
            same = trained.get(str(v.header.get("plan_digest")))
            if same is not None:
                raise ConfigError(
                    f"--val-data {v.path}: the same collection plan as --data {same} "
                    "(it would validate on the training scenes); collect the validation scenes apart"
                )
        if not test_set:
            refuse_sealed(train, val)
        count = min(views, *(int(s.header["views"]) for s in train + val))
        plans = {"train": _plans(train), "val": _plans(val)}
        train_set = _datasets(train, None if test_set else "train", count, seed)  # test scenes stay sealed
        splits = _splits(train_set, _datasets(val, None, count, seed + 1), train[0], plans)
        splits.use = data_use(train, val, "--val-data" + (f" ({TEST_SET_FLAG})" if test_set else ""))
        return splits
    count = min(views, *(int(s.header["views"]) for s in train))
    plans = {"train": _plans(train), "val": _plans(train)}
    train_set = _datasets(train, "train", count, seed)
    tests = _datasets(train, "test", count, seed + 1)
    if len(tests) and test_set:
        splits = _splits(train_set, tests, train[0], plans)
        splits.use = data_use(train, train, f"the test scenes of --data ({TEST_SET_FLAG})")
        return splits
    if len(tests) and progress:
        print(
            f"[train] --data holds {len(tests)} test-split scenes: sealed (docs/evaluation.md), left out; "
            f"validating on a held-out {val_fraction:g} of the training objects ({TEST_SET_FLAG} to use them)"
        )
    kept, held = split_by_object(train_set.objects, val_fraction, seed)
    # a dataset of its own: training's set_epoch must not redraw the validation views
    held_out = _datasets(train, "train", count, seed + 1)
    splits = _splits(Subset(train_set, kept), Subset(held_out, held), train[0], plans)
    splits.use = data_use(train, train, f"a held-out {val_fraction:g} of the training objects (by object)")
    return splits


#: The flag that lets a training run validate on test objects (docs/evaluation.md).
TEST_SET_FLAG = "--i-know-this-is-the-test-set"


def sealed_objects(store: Any) -> dict[str, str]:
    """The objects of ``store``'s catalogue that are sealed for tuning, by name: ``"test"`` (the
    catalogue's held-out instances) or ``"test-only"`` (its ``imported_test`` sets). Where the
    catalogue cannot be resolved here (an imported set on another machine), every object of
    the store's test scenes counts as sealed. ``store``: an opened scene store (its header, and
    its scenes' ``objects`` and ``splits``)."""
    from vbes.config import from_dict
    from vbes.objects.catalogue import CatalogueConfig, choose_split, object_specs

    try:
        config = from_dict(CatalogueConfig, store.header["catalogue"], "catalogue")
        specs = object_specs(config)
        split = choose_split(config, specs)
    except (ConfigError, OSError, KeyError, TypeError, ValueError):
        return dict.fromkeys((o for o, s in zip(store.objects, store.splits, strict=True) if s == "test"), "test")
    only = {s.name for s in specs if s.test_only}
    return {name: "test-only" if name in only else "test" for name, s in split.items() if s == "test"}


def refuse_sealed(train: list[Any], val: list[Any]) -> None:
    """One-line error for a validation store holding test objects of a training store's
    catalogue, or test-only objects of its own (the sealed test split: docs/evaluation.md)."""
    held: dict[str, str] = {}
    for t in train:
        held.update({n: f"a test object of {t.header['catalogue']['name']}" for n in sealed_objects(t)})
    for v in val:
        own = {
            n: f"test-only in {v.header['catalogue']['name']}" for n, k in sealed_objects(v).items() if k == "test-only"
        }
        seen = sorted(set(v.objects) & (held.keys() | own.keys()))
        if seen:
            why = {**held, **own}[seen[0]]
            raise ConfigError(
                f"--val-data {v.path}: {len(seen)} of its objects are sealed test objects ({seen[0]}: {why}); "
                "tune on held-out training objects or a validation catalogue seed (docs/evaluation.md), "
                f"or pass {TEST_SET_FLAG}"
            )


def data_use(train: list[Any], val: list[Any], how: str) -> dict[str, Any]:
    """What each store was used for (recorded in summary.json and the reports)."""

    def names(stores: list[Any]) -> list[dict[str, str]]:
        return [{"store": str(s.path), "catalogue": str(s.header["catalogue"]["name"])} for s in stores]

    return {"train": names(train), "validation": names(val), "validation_is": how}


def _stores(spec: str, flag: str, like: Any = None) -> list[Any]:
    """The scene stores named by ``spec`` (comma-separated paths), opened without views; one
    library and image size in all of them (and ``like``'s), no collection plan twice."""
    from vbes.data import SceneDataset

    paths = [Path(p) for p in spec.split(",") if p]
    if not paths:
        raise ConfigError(f"{flag} {spec!r}: expected a scene store path (or several, comma-separated)")
    stores = []
    for path in paths:
        if not path.exists():
            raise ConfigError(f"{flag} {path}: no such scene store (or use sim:CATALOGUE)")
        stores.append(SceneDataset(path, views=None))
    first = like if like is not None else stores[0]
    digests: dict[str, Path] = {}
    for path, store in zip(paths, stores, strict=True):
        h, ref = store.header, first.header
        if list(store.behaviors) != list(first.behaviors):
            raise ConfigError(
                f"{flag} {path}: library {store.library.name!r} ({len(store.behaviors)} behaviors) differs from "
                f"{first.path}'s {first.library.name!r} ({len(first.behaviors)} behaviors)"
            )
        diff = library_difference(h, ref)
        if diff:
            raise ConfigError(
                f"{flag} {path}: library {store.library.name!r} differs from {first.path}'s "
                f"{first.library.name!r}: {diff}"
            )
        if (h["height"], h["width"]) != (ref["height"], ref["width"]):
            raise ConfigError(
                f"{flag} {path}: views of {h['width']} x {h['height']}, expected {ref['width']} x {ref['height']} "
                f"like {first.path}"
            )
        digest = str(h.get("plan_digest"))
        if digest in digests:
            raise ConfigError(f"{flag} {path}: the same collection plan as {digests[digest]} (the same scenes twice)")
        digests[digest] = path
    return stores


def library_difference(have: dict[str, Any], want: dict[str, Any]) -> str | None:
    """How the libraries of two store headers differ (None: the same): by their
    ``library_digest`` where both carry one, else behavior by behavior from their library
    specs (the first behavior, by name, of another kind or other parameters)."""
    from vbes.behaviors.base import digest_difference

    if have.get("library_digest") and want.get("library_digest"):
        return digest_difference(have["library_digest"], want["library_digest"])
    mine, theirs = have.get("library") or {}, want.get("library") or {}
    others = {b.get("name"): b for b in theirs.get("behaviors", [])}
    for b in mine.get("behaviors", []):
        other = others.get(b.get("name"))
        if other is None:
            continue
        if b.get("kind") != other.get("kind"):
            return f"behavior {b.get('name')!r} is of kind {b.get('kind')!r}, not {other.get('kind')!r}"
        if _params(b) != _params(other):
            return f"behavior {b.get('name')!r} has other parameters"
    if mine.get("task") != theirs.get("task"):
        return f"task {mine.get('task')!r}, not {theirs.get('task')!r}"
    return None


def _params(behavior: dict[str, Any]) -> Any:
    """A behavior's parameters with its kind's defaults filled in (as given where the kind is unknown here)."""
    from vbes.behaviors.base import kinds
    from vbes.config import from_dict, to_dict

    params, cls = behavior.get("params") or {}, kinds().get(str(behavior.get("kind")))
    if cls is None:
        return params
    try:
        return to_dict(from_dict(cls.Params, params, "params"))
    except ConfigError:
        return params


def _datasets(stores: list[Any], split: str | None, views: int, seed: int) -> SceneSource:
    from vbes.data import SceneDataset

    sets = [SceneDataset(s.path, split=split, views=views, seed=seed) for s in stores]
    return sets[0] if len(sets) == 1 else Concat(sets)


def _splits(train: SceneSource, val: SceneSource, first: Any, plans: dict[str, list[str]]) -> DataSplits:
    digest = first.header.get("library_digest")
    center = scene_center(first.header)
    return DataSplits(
        train, val, list(first.behaviors), first.library.name, first.library, digest, plans, scene_center=center
    )


def _plans(stores: list[Any]) -> list[str]:
    return sorted(str(s.header.get("plan_digest")) for s in stores)


def mirror_item(item: dict[str, Any], y0: float, perm: Sequence[int]) -> dict[str, Any]:
    """The scene item mirrored through the vertical plane ``y = y0``: its views exactly
    (:func:`vbes.geometry.mirror_views_y`), its box, and as labels those of each behavior's
    mirror image (``perm`` from :func:`vbes.behaviors.base.mirror_permutation`): the mirrored
    scene is a new, equally real scene of a mirrored object."""
    rgb, depth, K, world_T_cam = geometry.mirror_views_y(
        item["rgb"], item["depth"], item["intrinsics"], item["world_T_cam"], y0
    )
    center = np.array(item["box_center"], copy=True)
    center[1] = 2.0 * y0 - center[1]
    out = {**item, "rgb": rgb, "depth": depth, "intrinsics": K, "world_T_cam": world_T_cam, "box_center": center}
    for key in ("labels", "label_mask"):
        if key in item:
            out[key] = np.asarray(item[key])[np.asarray(perm)]
    return out


def turn_item(item: dict[str, Any], quarter_turns: int, sources: Sequence[int]) -> dict[str, Any]:
    """The scene item turned by ``quarter_turns`` x 90 degrees about the vertical through its box
    centre: the same images as views from the turned poses (:func:`vbes.geometry.turn_views_z`),
    the box's x and y extents swapped on odd turns, and as labels those of the behavior that
    does what each does on the turned scene (``sources`` from
    :func:`vbes.behaviors.base.turn_sources`; masked where there is none)."""
    center = np.asarray(item["box_center"])
    poses = geometry.turn_views_z(item["world_T_cam"], center, quarter_turns)
    half = np.array(item["box_half_extents"], copy=True)
    if quarter_turns % 2:
        half[[0, 1]] = half[[1, 0]]
    out = {**item, "world_T_cam": poses, "box_half_extents": half}
    src = np.asarray(sources)
    known = src >= 0
    if "labels" in item:  # a label without a source is masked, so an item with labels gets a mask
        labels = np.asarray(item["labels"])
        out["labels"] = np.where(known, labels[np.maximum(src, 0)], 0).astype(labels.dtype)
        mask = np.asarray(item.get("label_mask", np.ones(len(labels), dtype=np.float32)))
        out["label_mask"] = np.where(known, mask[np.maximum(src, 0)], 0).astype(mask.dtype)
    return out


def label_table(source: SceneSource) -> tuple[np.ndarray, np.ndarray]:
    """Labels and label masks ``[N, B]`` of every item of ``source``, read from the stores'
    tables without loading views where the source has them (scene stores, subsets, concats)."""
    if isinstance(source, Subset):
        labels, mask = label_table(source.source)
        return labels[source.indices], mask[source.indices]
    if isinstance(source, Concat):
        parts = [label_table(s) for s in source.sources]
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
    if hasattr(source, "labels") and hasattr(source, "label_mask"):
        return np.asarray(source.labels, dtype=np.float32), np.asarray(source.label_mask, dtype=np.float32)
    items = [source[i] for i in range(len(source))]
    return np.stack([it["labels"] for it in items]), np.stack([it["label_mask"] for it in items])


def behavior_prior(source: SceneSource) -> list[float]:
    """Each behavior's success rate over the items where it was tried (0 where never)."""
    labels, mask = label_table(source)
    tried = mask.sum(0)
    rate = np.divide((labels * mask).sum(0), tried, out=np.zeros(labels.shape[1]), where=tried > 0)
    return [float(v) for v in rate]


def object_weights(source: SceneSource) -> np.ndarray:
    """Per item, the probability that draws every object equally often (then one of its
    scenes uniformly): 1 / (objects x scenes of the item's object)."""
    objects = getattr(source, "objects", None)
    if objects is None:
        raise ConfigError("sample: objects needs training data that names each scene's object (an objects list)")
    names, inverse, counts = np.unique(np.asarray(objects), return_inverse=True, return_counts=True)
    return 1.0 / (len(names) * counts[inverse])


def set_epoch(source: SceneSource, epoch: int) -> None:
    """Let a store draw other views for its items (``SceneDataset.set_epoch``), through subsets."""
    inner = source.source if isinstance(source, Subset) else source
    if hasattr(inner, "set_epoch"):
        inner.set_epoch(epoch)
