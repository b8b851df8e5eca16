"""Validation of a selector on held-out scenes: every figure the selector issue asks for.

Views are drawn with a fixed seed per scene, so validations at different steps see the same
inputs. Where a scene has enough views, a second, disjoint draw measures view invariance
(does the same scene seen from other cameras get the same choice?).
"""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Any

import numpy as np
import torch
from torch import Tensor

from vbes.perception.detector import Boxes, box_from_depth, box_iou, decode, refine_with_depth
from vbes.perception.grnn import SceneFeatures
from vbes.perception.heads import occupancy_iou
from vbes.selector.batches import (
    SceneBatch,
    SceneSource,
    collate,
    corrupt_inputs,
    corrupt_view_batch,
    to_batch,
    view_batch,
)
from vbes.selector.config import TrainConfig
from vbes.selector.metrics import average_precision, choose, roc_auc, selection
from vbes.selector.model import SelectorNet, losses
from vbes.sim.sensors import SensorNoiseConfig
from vbes.stats import object_bootstrap

DETECTION_IOU = 0.25


def _other_views(collated: dict[str, Any], batch: SceneBatch, count: int, rng: np.random.Generator):
    """``count`` views per scene that the batch's inputs do not use, or None if too few."""
    views = view_batch(collated["rgb"], collated["depth"], collated["intrinsics"], collated["world_T_cam"])
    s = views.depth.shape[1]
    if s < 2 * count:
        return None
    used = batch.inputs.world_T_cam
    rows = []
    for b in range(views.depth.shape[0]):
        free = [i for i in range(s) if not any(torch.equal(views.world_T_cam[b, i], u) for u in used[b])]
        rows.append(rng.permutation(free)[:count])
    return views.select(torch.as_tensor(np.stack(rows)))


def _table_z(net: SelectorNet) -> float:
    return float(net.config.table_top_center[2])


def _iou_with(found: Boxes, center: Tensor, half: Tensor) -> Tensor:
    """3D IoU of each found box with one true box ``center, half [3]``."""
    return box_iou(torch.as_tensor(found.center), torch.as_tensor(found.half_extents), center[None], half[None])[:, 0]


def _boxes(net: SelectorNet, out: Any, batch: SceneBatch, sums: dict, detections: dict) -> dict[str, Tensor]:
    """IoU figures of the detector's best box (none without a detector), of it refined by the
    depth points, and of the classical box from the input views; their centres ``[B, 3]`` by
    source (the true centre where depth finds nothing)."""
    inp = batch.inputs
    boxes = decode(out.detector, out.scene.grid, net.config.detector) if out.detector is not None else None
    centers: dict[str, list[np.ndarray]] = defaultdict(list)
    for b in range(len(batch.box_center)):
        center, half = batch.box_center[b], batch.box_half_extents[b]
        views = (inp.depth[b], inp.K[b], inp.world_T_cam[b])
        if boxes is not None:
            iou = _iou_with(boxes[b], center, half)
            sums["detector_iou"].append(float(iou[0]))
            hit = (iou >= DETECTION_IOU).cpu().numpy()
            detections["hits"] += list(hit & (np.cumsum(hit) == 1))
            detections["scores"] += list(boxes[b].score)
            best = Boxes(boxes[b].center[:1], boxes[b].half_extents[:1], boxes[b].score[:1])
            refined = refine_with_depth(best, *views, net.memory, _table_z(net))
            sums["refined_iou"].append(float(_iou_with(refined, center, half)[0]))
            centers["detected"].append(boxes[b].center[0])
            centers["refined"].append(refined.center[0])
        classic = box_from_depth(*views, net.memory, _table_z(net))
        sums["depth_box_iou"].append(0.0 if classic is None else float(_iou_with(classic, center, half)[0]))
        centers["depth_box"].append(center.cpu().numpy() if classic is None else classic.center[0])
    device = inp.depth.device
    return {k: torch.as_tensor(np.stack(v), dtype=torch.float32, device=device) for k, v in centers.items()}


@torch.no_grad()
def validate(
    net: SelectorNet,
    data: SceneSource,
    config: TrainConfig,
    limit: int | None = None,
    sensor_noise: SensorNoiseConfig | None = None,
) -> dict[str, Any]:
    """Loss terms, ROC-AUC, selection success (GT, detected, detected + depth-refined and depth
    boxes) against oracle / best single / random, detector IoU and AP@0.25, occupancy IoU, view
    L2, view invariance (the same choice from a disjoint set of views; and the same stored
    outcome of it). Choices follow ``config.choice_margin`` and the net's prior; selection and
    view invariance of the plain argmax are reported beside them. ``sensor_noise``: the input
    views (both draws) as a real camera would give them, from a generator fixed per batch."""
    was_training = net.training
    device = next(net.parameters()).device
    net.eval()
    n = len(data) if limit is None else min(limit, len(data))
    step = max(config.batch_size, 4)
    sums: dict[str, list[float]] = defaultdict(list)
    probs: dict[str, list[np.ndarray]] = defaultdict(list)
    labels, masks, same, same_argmax, same_outcome, categories, objects = [], [], [], [], [], [], []
    prior = net.behavior_prior

    def rule(p: np.ndarray) -> np.ndarray:
        return choose(p, prior, config.choice_margin)

    detections: dict[str, list] = {"scores": [], "hits": []}
    for start in range(0, n, step):
        collated = collate([data[i] for i in range(start, min(n, start + step))])
        rng = np.random.default_rng([config.seed, 7, start])
        batch = to_batch(collated, config.input_views, config.target_views, rng, config.use_labels)
        other = _other_views(collated, batch, config.input_views, rng)  # views the inputs do not use
        noise_rng = np.random.default_rng([config.seed, 11, start])
        batch = corrupt_inputs(batch, sensor_noise, noise_rng).to(device)
        if other is not None:
            other = (other if sensor_noise is None else corrupt_view_batch(other, sensor_noise, noise_rng)).to(device)
        out = net.forward_batch(batch, "joint")
        for k, v in losses(net, out, batch, config.loss).items():
            sums[f"loss/{k}"].append(float(v))
        if isinstance(out.scene, SceneFeatures):
            sums["occupancy_iou"] += occupancy_iou(out.occupancy, out.occupied, out.free).tolist()
            above = out.scene.grid.centers()[..., 2] > _table_z(net) + out.scene.grid.voxel_size[2]
            sums["occupancy_iou_above_table"] += occupancy_iou(out.occupancy, out.occupied, out.free, above).tolist()
        if out.view is not None:
            sums["view_l2"] += ((out.view - out.view_target) ** 2).flatten(1).mean(1).tolist()
        gt_c = batch.box_center
        scene = out.scene
        probs["gt"].append(torch.sigmoid(out.logits).cpu().numpy())
        for source, at in _boxes(net, out, batch, sums, detections).items():
            probs[source].append(torch.sigmoid(net.score(scene, at)).cpu().numpy())
        if other is not None:
            again = torch.sigmoid(net.score(net.encode(other), gt_c)).cpu().numpy()
            first, second = rule(probs["gt"][-1]), rule(again)
            same += (second == first).tolist()
            same_argmax += (again.argmax(1) == probs["gt"][-1].argmax(1)).tolist()
            if batch.labels is not None and batch.label_mask is not None:
                y, m = batch.labels.cpu().numpy() > 0.5, batch.label_mask.cpu().numpy() > 0.5
                rows = np.arange(len(first))
                tried = m[rows, first] & m[rows, second]
                same_outcome += (y[rows, first] == y[rows, second])[tried].tolist()
        if batch.labels is not None and batch.label_mask is not None:
            labels.append(batch.labels.cpu().numpy())
            masks.append(batch.label_mask.cpu().numpy())
            categories += list(collated.get("category") or ["?"] * len(batch.labels))
            objects += list(collated.get("object") or ["?"] * len(batch.labels))
    net.train(was_training)
    result: dict[str, Any] = {"scenes": n, **{k: float(np.mean(v)) for k, v in sums.items()}}
    if detections["scores"]:
        result["detector_ap25"] = average_precision(np.array(detections["scores"]), np.array(detections["hits"]), n)
    result["view_invariance"] = float(np.mean(same)) if same else None
    result["view_invariance_argmax"] = float(np.mean(same_argmax)) if same_argmax else None
    # the same stored outcome of the two choices: many behaviors are equivalent on one object
    result["view_invariance_outcome"] = float(np.mean(same_outcome)) if same_outcome else None
    if labels:
        y, m = np.concatenate(labels), np.concatenate(masks)
        p = np.concatenate(probs["gt"])
        result["auc"] = roc_auc(p[m > 0.5], y[m > 0.5])
        sel = selection(p, y, m, net.behaviors, prior, config.choice_margin)
        result["selection_scenes"] = sel.pop("scenes")
        result.update(sel)
        result["selection_argmax"] = selection(p, y, m, net.behaviors).get("selection")
        rule = {"prior": prior, "margin": config.choice_margin}
        result["selection_by_category"] = _by_group(p, y, m, np.asarray(categories), net.behaviors, **rule)
        result["selection_by_object"] = _by_group(p, y, m, np.asarray(objects), net.behaviors, **rule)
        per_object = list(result["selection_by_object"].values())
        if len(per_object) > 1:
            wins = [round(v["selection"] * v["scenes"]) for v in per_object]
            result["selection_object_interval"] = object_bootstrap(wins, [v["scenes"] for v in per_object])
        for source in ("detected", "refined", "depth_box"):
            if not probs[source]:
                continue
            found = np.concatenate(probs[source])
            alt = selection(found, y, m, net.behaviors, prior, config.choice_margin)
            result[f"selection_{source}"] = alt.get("selection")
            groups = _by_group(found, y, m, np.asarray(objects), net.behaviors, **rule)
            result[f"selection_{source}_wins_by_object"] = {
                k: round(v["selection"] * v["scenes"]) for k, v in groups.items()
            }
    return result


def _by_group(p: np.ndarray, y: np.ndarray, m: np.ndarray, groups: np.ndarray, behaviors: list[str], **rule):
    """Selection, oracle, hindsight and deployed best single per group (object category or
    object: where the selector fails), on the scenes with every behavior tried (``rule``: the
    prior and margin of the choice)."""
    out = {}
    keys = ("scenes", "selection", "oracle", "best_single", "trained_single")
    for g in sorted(set(groups.tolist())):
        rows = groups == g
        sel = selection(p[rows], y[rows], m[rows], behaviors, **rule)
        if sel["scenes"]:
            out[g] = {k: sel[k] for k in keys if k in sel}
            out[g]["auc"] = roc_auc(p[rows][m[rows] > 0.5], y[rows][m[rows] > 0.5])
    return out


def headline(metrics: dict[str, Any], metric: str) -> list[float]:
    """What ranks checkpoints (compared as a list, higher is better): the chosen figure where it
    is defined, then the AUC (it breaks the many ties of selection success on few scenes), then
    minus the validation loss."""
    keys = [] if metric == "loss" else list(dict.fromkeys((metric, "auc")))
    values = [metrics.get(k) for k in keys]
    return [-math.inf if v is None else float(v) for v in values] + [-float(metrics["loss/total"])]
