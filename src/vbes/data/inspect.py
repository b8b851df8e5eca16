"""``vbes data info`` and ``vbes data show``: what a store holds, and a picture of one scene."""

from __future__ import annotations

import io
import textwrap
from pathlib import Path
from typing import Any

import numpy as np

from vbes.config import ConfigError
from vbes.data.schema import SPLITS
from vbes.data.store import SceneStore, disk_usage
from vbes.stats import Rate


def info(path: str | Path) -> dict[str, Any]:
    """Counts, success rates (95% Wilson intervals) and sizes of the store at ``path``."""
    store = SceneStore.open(path)
    h = store.header
    committed = np.array(store.committed, dtype=np.int64)
    store.check_readable(committed)  # every chunk there at its size, not only the ones read here
    behavior = store.read("trials/behavior", committed).astype(np.int64)
    success = store.read("trials/success", committed).astype(np.int64)
    blowup = store.read("trials/blowup", committed).astype(np.int64)
    category = store.read("scenes/category", committed)
    split = store.read("scenes/split", committed)
    size, allocated = disk_usage(store.path)
    images = sum(disk_usage(store.path / name)[0] for name in ("scenes/rgb", "scenes/depth"))
    n_scenes = max(len(committed), 1)

    per_category = {}
    for c, name in enumerate(h["categories"]):
        rows = category == c
        if not rows.any():
            continue
        per_category[name] = {
            "scenes": int(rows.sum()),
            "trials": int(success[rows].size),
            "success": Rate(int(success[rows].sum()), int(success[rows].size)).as_dict(),
            "oracle": Rate(int(success[rows].max(axis=1).sum()), int(rows.sum())).as_dict(),
        }
    per_behavior = {}
    for b, name in enumerate(h["behaviors"]):
        tried = behavior == b
        per_behavior[name] = {
            "trials": int(tried.sum()),
            "scenes": int(tried.any(axis=1).sum()),
            "success": Rate(int(success[tried].sum()), int(tried.sum())).as_dict(),
        }
    collect = h["collect"]
    return {
        "path": str(store.path),
        "schema_version": h["schema_version"],
        "vbes_version": h["vbes_version"],
        "git_commit": h["git_commit"],
        "created": h["created"],
        "task": collect["task"],
        "catalogue": h["catalogue"]["name"],
        "library": h["library"]["name"],
        "split": collect["split"],
        "behaviors_per_scene": collect["behaviors_per_scene"],
        "trials_per_behavior": collect["trials_per_behavior"],
        "views": h["views"],
        "image_size": [h["height"], h["width"]],
        "scenes": {"committed": len(committed), "planned": h["scenes"]},
        "scenes_per_split": {s: int((split == i).sum()) for i, s in enumerate(SPLITS)},
        "trials": {"committed": int(success.size), "planned": h["scenes"] * h["trials_per_scene"]},
        "success": Rate(int(success.sum()), int(success.size)).as_dict(),
        "oracle": Rate(int(success.max(axis=1).sum()) if success.size else 0, len(committed)).as_dict(),
        "blowups": int(blowup.sum()),
        "bytes": size,
        "bytes_allocated": allocated,
        "bytes_per_scene": size / n_scenes,
        "image_bytes_per_scene": images / n_scenes,
        "per_category": per_category,
        "per_behavior": per_behavior,
        "sessions": h.get("sessions", []),
    }


def _rate(r: dict[str, Any]) -> str:
    if not r["n"]:
        return "   -                  (n=0)"
    return f"{r['rate']:.3f} [{r['ci95_low']:.3f}, {r['ci95_high']:.3f}] (n={r['n']})"


def _mb(n: float) -> str:
    return f"{n / 1e6:.2f} MB" if n >= 1e5 else f"{n / 1e3:.1f} kB"


def format_info(d: dict[str, Any]) -> str:
    """The ``vbes data info`` text of :func:`info`'s dict."""
    s, t = d["scenes"], d["trials"]
    k = d["behaviors_per_scene"] or "all"
    w = max([12, *(len(name) for name in d["per_category"])])
    lines = [
        f"store {d['path']} (schema {d['schema_version']}, vbes {d['vbes_version']}, commit {d['git_commit']})",
        f"task {d['task']}, catalogue {d['catalogue']} ({d['split']}), library {d['library']} "
        f"({len(d['per_behavior'])} behaviors), {k} behaviors per scene x {d['trials_per_behavior']} trial(s)",
        f"scenes {s['committed']}/{s['planned']} committed "
        f"({', '.join(f'{n} {k}' for k, n in d['scenes_per_split'].items() if n)}), "
        f"trials {t['committed']}/{t['planned']}, {d['views']} views of {d['image_size'][0]}x{d['image_size'][1]}",
        f"disk {_mb(d['bytes'])} ({_mb(d['bytes_allocated'])} allocated), {_mb(d['bytes_per_scene'])} per scene "
        f"(images {_mb(d['image_bytes_per_scene'])})",
        f"success {_rate(d['success'])}, oracle {_rate(d['oracle'])}, blow-ups {d['blowups']}",
        "",
        f"{'category':<{w}} {'scenes':>6} {'trials':>6}  {'success [95% CI]':<30} oracle (any behavior succeeded)",
    ]
    for name, c in d["per_category"].items():
        lines.append(f"{name:<{w}} {c['scenes']:>6} {c['trials']:>6}  {_rate(c['success']):<30} {_rate(c['oracle'])}")
    lines += ["", f"{'behavior':<24} {'scenes':>6} {'trials':>6}  success [95% CI]"]
    for name, b in d["per_behavior"].items():
        lines.append(f"{name:<24} {b['scenes']:>6} {b['trials']:>6}  {_rate(b['success'])}")
    return "\n".join(lines)


def show(path: str | Path, scene: int, out: str | Path, columns: int = 10, depth: bool = False) -> Path:
    """A PNG of every view of store scene ``scene`` with the GT box projected into each
    (its image rectangle in yellow, its 8 corners in red), titled with the trial outcomes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vbes import geometry
    from vbes.files import atomic_write_bytes

    store = SceneStore.open(path)
    h = store.header
    if scene not in set(store.committed):
        done = store.committed
        span = f"{done[0]}..{done[-1]}" if done else "none yet"
        raise ConfigError(f"--scene: expected a committed scene of {store.path} ({len(done)}: {span}), got {scene}")
    store.check_readable([scene], full=True)
    rgb = store.read("scenes/rgb", scene)
    dep = store.read("scenes/depth", scene)
    K = store.read("scenes/intrinsics", scene).astype(np.float64)
    T = store.read("scenes/world_T_cam", scene).astype(np.float64)
    center = store.read("scenes/box_center", scene).astype(np.float64)
    half = store.read("scenes/box_half_extents", scene).astype(np.float64)
    behavior = store.read("trials/behavior", scene)
    success = store.read("trials/success", scene)
    obj = h["objects"][int(store.read("scenes/object", scene))]
    cat = h["categories"][int(store.read("scenes/category", scene))]
    v = len(rgb)
    cols = min(columns, v)
    rows = -(-v // cols) * (2 if depth else 1)
    fig, axes = plt.subplots(rows, cols, figsize=(1.6 * cols, 1.75 * rows + 0.6), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    corners = geometry.box_corners(center, half)
    for i in range(v):
        r, c = divmod(i, cols)
        ax = axes[r * (2 if depth else 1), c]
        ax.imshow(rgb[i])
        u0, v0, u1, v1 = geometry.project_box(K[i], T[i], center, half)
        ax.add_patch(plt.Rectangle((u0, v0), u1 - u0, v1 - v0, fill=False, edgecolor="yellow", linewidth=1))
        uvz = geometry.project(K[i], T[i], corners)
        ax.scatter(uvz[:, 0], uvz[:, 1], s=2, c="red")
        ax.set_xlim(0, rgb.shape[2])
        ax.set_ylim(rgb.shape[1], 0)
        ax.set_title(h["cameras"][i], fontsize=6)
        if depth:
            axes[r * 2 + 1, c].imshow(dep[i], cmap="gray_r", vmin=0.2, vmax=1.2)
    outcomes = ", ".join(f"{h['behaviors'][int(b)]}: {int(s)}" for b, s in zip(behavior, success, strict=True))
    text = textwrap.fill(f"trials: {outcomes}", width=30 * cols)
    fig.suptitle(
        f"scene {scene}: {obj} ({cat}), {h['splits'][int(store.read('scenes/split', scene))]}\n{text}", fontsize=7
    )
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    out = Path(out)
    atomic_write_bytes(out, buf.getvalue())
    return out
