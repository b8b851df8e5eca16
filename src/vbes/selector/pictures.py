"""A picture of what the selector sees and predicts for one scene: the input views, predicted
vs true occupancy (top-down above the table, and a vertical slice through the object),
predicted vs real held-out view, and the behavior scores against the stored outcomes."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vbes.files import atomic_write_bytes
from vbes.perception.geometry import VoxelGrid
from vbes.selector.batches import collate, to_batch
from vbes.selector.config import TrainConfig
from vbes.selector.metrics import choose
from vbes.selector.model import SelectorNet


def _cell(grid: VoxelGrid, point: np.ndarray) -> tuple[int, int, int]:
    """(k, j, i) of the cell holding a world point (clamped to the grid)."""
    size = np.array(grid.voxel_size)
    ijk = np.floor((np.asarray(point) - np.array(grid.lo)) / size).astype(int)
    ijk = np.clip(ijk, 0, np.array(grid.counts_xyz) - 1)
    return int(ijk[2]), int(ijk[1]), int(ijk[0])


@torch.no_grad()
def scene_picture(net: SelectorNet, config: TrainConfig, item: dict[str, Any], seed: int = 0) -> bytes:
    """PNG bytes of the picture of one scene item."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    net.eval()
    batch = to_batch(collate([item]), config.input_views, config.target_views, np.random.default_rng(seed))
    out = net.forward_batch(batch.to(next(net.parameters()).device), "joint")
    batch = batch.to("cpu")
    grid = out.scene.grid
    occ_pred = torch.sigmoid(out.occupancy[0, 0]).cpu().numpy()
    occ_true = out.occupied[0, 0].cpu().numpy()
    known = np.clip(occ_true + out.free[0, 0].cpu().numpy(), 0, 1)
    k0 = _cell(grid, np.array(net.config.table_top_center))[0] + 1
    _, j, _ = _cell(grid, batch.box_center[0].numpy())
    probs = torch.sigmoid(out.logits[0]).cpu().numpy()

    n_in = batch.inputs.rgb.shape[1]
    cols = max(n_in, 4)
    fig = plt.figure(figsize=(2.3 * cols, 9.5))
    spec = fig.add_gridspec(4, cols, height_ratios=[1, 1, 1, 1.3])
    for i in range(n_in):
        ax = fig.add_subplot(spec[0, i])
        ax.imshow(batch.inputs.rgb[0, i].permute(1, 2, 0).numpy())
        ax.set_title(f"input view {i}", fontsize=8)
        ax.axis("off")
    seen_above = known[k0:].max(0) > 0
    panels = [
        ("occupancy above table, predicted", occ_pred[k0:].max(0)),
        ("occupancy above table, true (grey: unseen)", np.where(seen_above, occ_true[k0:].max(0), 0.5)),
        (f"x-z slice at y cell {j}, predicted", occ_pred[:, j, :]),
        (f"x-z slice at y cell {j}, true (grey: unseen)", np.where(known[:, j, :] > 0, occ_true[:, j, :], 0.5)),
    ]
    for i, (title, image) in enumerate(panels):
        ax = fig.add_subplot(spec[1, i])
        ax.imshow(image, origin="lower", vmin=0, vmax=1, cmap="gray")
        ax.set_title(title, fontsize=7)
        ax.axis("off")
    if out.view is not None:
        shown = [
            ("held-out view, predicted", out.view[0]),
            ("held-out view, real (downsampled)", out.view_target[0]),
            ("held-out view, real", batch.query.rgb[0, 0]),
        ]
        for i, (title, image) in enumerate(shown):
            ax = fig.add_subplot(spec[2, i])
            ax.imshow(image.permute(1, 2, 0).clamp(0, 1).cpu().numpy())
            ax.set_title(title, fontsize=8)
            ax.axis("off")
    ax = fig.add_subplot(spec[3, :])
    labels, mask = item.get("labels"), item.get("label_mask")
    colors = ["0.6"] * len(probs)
    if labels is not None and mask is not None:
        colors = [
            "0.6" if m < 0.5 else ("tab:green" if y > 0.5 else "tab:red") for y, m in zip(labels, mask, strict=True)
        ]
    pick = int(choose(np.asarray(probs)[None], net.behavior_prior, config.choice_margin)[0])
    ax.bar(range(len(probs)), probs, color=colors)
    ax.axhline(0.5, color="k", linewidth=0.5)
    ax.set_xticks(range(len(probs)), net.behaviors, rotation=90, fontsize=6)
    ax.set_ylim(0, 1)
    ax.set_ylabel("predicted success")
    ax.set_title(
        f"behavior scores (green: succeeded, red: failed, grey: not tried); pick: {net.behaviors[pick]}",
        fontsize=8,
    )
    fig.suptitle(f"scene {item.get('scene', '?')}: {item.get('category', '?')} {item.get('object', '')}", fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def write_pictures(net: SelectorNet, config: TrainConfig, items: list[dict[str, Any]], out: Path) -> list[Path]:
    """One PNG per scene item under ``out``."""
    paths = []
    for n, item in enumerate(items):
        path = Path(out) / f"scene-{item.get('scene', n)}.png"
        atomic_write_bytes(path, scene_picture(net, config, item, seed=n))
        paths.append(path)
    return paths


def prediction_picture(item: dict[str, Any], pred: Any, top: int = 10) -> bytes:
    """PNG bytes: each input view with the found box drawn on it (its 12 projected edges) and
    the ``top`` behaviors' success probabilities, the choice marked. ``item`` holds the views
    (rgb, intrinsics, world_T_cam) in the frame of ``pred``'s box (a
    :class:`vbes.selector.inference.Prediction`: ``world_T_box`` or else an axis-aligned box)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vbes import geometry

    half = np.asarray(pred.box_half_extents, dtype=np.float64)
    pose = pred.world_T_box if pred.world_T_box is not None else geometry.make_transform(np.eye(3), pred.box_center)
    corners = geometry.transform_points(pose, geometry.box_corners(np.zeros(3), half))
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    views = len(item["rgb"])
    fig, axes = plt.subplots(1, views + 1, figsize=(3.0 * views + 5.0, 3.2), squeeze=False)
    for ax, rgb, K, world_T_cam in zip(axes[0], item["rgb"], item["intrinsics"], item["world_T_cam"], strict=False):
        ax.imshow(rgb)
        uvz = geometry.project(np.asarray(K, float), np.asarray(world_T_cam, float), corners)
        if np.all(uvz[:, 2] > 0) and half.any():
            for a, b in edges:
                ax.plot(uvz[[a, b], 0] - 0.5, uvz[[a, b], 1] - 0.5, color="yellow", linewidth=1.2)
        ax.set_xlim(-0.5, rgb.shape[1] - 0.5)
        ax.set_ylim(rgb.shape[0] - 0.5, -0.5)
        ax.axis("off")
    ax = axes[0, -1]
    shown = pred.ranking[:top]
    if pred.choice not in {name for name, _ in shown}:  # chosen within the margin, below the top
        shown = shown + [r for r in pred.ranking if r[0] == pred.choice]
    shown = shown[::-1]
    colours = ["tab:green" if name == pred.choice else "tab:grey" for name, _ in shown]
    ax.barh([name for name, _ in shown], [p for _, p in shown], color=colours)
    ax.set_xlim(0, 1)
    ax.tick_params(labelsize=7)
    ax.set_title(f"success probability (choice: {pred.choice})", fontsize=8)
    fig.suptitle(f"box from {pred.box_source}; {pred.latency_ms:.0f} ms", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()
