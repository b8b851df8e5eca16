"""``vbes scenes``: build each task's scene, render the camera rig, run one scripted episode.

Writes under ``out``: ``<task>/views.png`` (all rig views: RGB over depth, the object's
projected 3D box drawn in each), ``<task>/episode.mp4`` (overview camera, goal shown) and
``summary.json``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import imageio.v3 as iio
import numpy as np

from vbes import geometry
from vbes.behaviors import build_library, grasp_library_spec, run_episode, scripted_push_library_spec
from vbes.files import atomic_write_bytes
from vbes.sim import ENV_IDS
from vbes.sim.render import View


def depth_to_rgb(depth: np.ndarray, lo: float = 0.2, hi: float = 1.2) -> np.ndarray:
    """Grey-scale picture of a depth image (near = bright)."""
    t = np.clip((hi - depth) / (hi - lo), 0.0, 1.0)
    return np.repeat((t * 255).astype(np.uint8)[..., None], 3, axis=2)


def draw_rect(img: np.ndarray, rect: np.ndarray, color: tuple[int, int, int] = (255, 255, 0)) -> np.ndarray:
    """Draw the outline of ``[u_min, v_min, u_max, v_max]`` on a copy of ``img``."""
    out = img.copy()
    h, w = out.shape[:2]
    u0, v0, u1, v1 = np.clip(np.round(rect).astype(int), 0, [w - 1, h - 1, w - 1, h - 1])
    out[v0, u0 : u1 + 1] = color
    out[v1, u0 : u1 + 1] = color
    out[v0 : v1 + 1, u0] = color
    out[v0 : v1 + 1, u1] = color
    return out


def view_sheet(views: list[View], box_center: np.ndarray, box_half: np.ndarray, columns: int = 10) -> np.ndarray:
    """A contact sheet: each view's RGB (with the projected object box) above its depth."""
    tiles = []
    for v in views:
        rect = geometry.project_box(v.K, v.world_T_cam, box_center, box_half)
        tiles.append(np.concatenate([draw_rect(v.rgb, rect), depth_to_rgb(v.depth)], axis=0))
    while len(tiles) % columns:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[i : i + columns], axis=1) for i in range(0, len(tiles), columns)]
    return np.concatenate(rows, axis=0)


#: Library members the demo runs on the embedded block.
DEMO_BEHAVIORS = {"grasp": "top-y030-d10", "push": "pusher-h25-m20"}


def run_task(task: str, out: Path, seed: int) -> dict[str, Any]:
    env = gym.make(ENV_IDS[task], render_mode="rgb_array", task={"max_episode_steps": 160})
    raw = env.unwrapped
    env.reset(seed=seed, options={"object": 0})  # the embedded 5 cm block
    state = raw.abstract_state()
    views = raw.render_views(camera_ids=list(range(len(raw.rig))))
    sheet = view_sheet(views, state.box_center, state.box_half_extents)
    atomic_write_bytes(out / task / "views.png", iio.imwrite("<bytes>", sheet, extension=".png"))
    library = grasp_library_spec() if task == "grasp" else scripted_push_library_spec()
    behavior = {b.name: b for b in build_library(library)}[DEMO_BEHAVIORS[task]]
    frames: list[np.ndarray] = []
    start = time.perf_counter()
    result = run_episode(env, behavior, seed, {"object": 0}, frames=frames)
    elapsed = time.perf_counter() - start
    video = iio.imwrite("<bytes>", np.stack(frames), extension=".mp4", fps=25, codec="libx264")
    atomic_write_bytes(out / task / "episode.mp4", video)
    env.close()
    return {
        "task": task,
        "object": raw.scene.obj.name,
        "seed": seed,
        "behavior": behavior.name,
        "steps": result.steps,
        "success": result.success,
        "final_distance_m": round(result.final_distance, 4),
        "blowup": result.blowup,
        "seconds": round(elapsed, 2),
        "views": str(out / task / "views.png"),
        "video": str(out / task / "episode.mp4"),
    }


def run_demo(out: Path, seed: int = 0, tasks: tuple[str, ...] = ("grasp", "push")) -> list[dict[str, Any]]:
    results = [run_task(task, out, seed) for task in tasks]
    atomic_write_bytes(out / "summary.json", json.dumps(results, indent=2).encode())
    return results
