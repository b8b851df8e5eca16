"""``vbes bench sim``: env step and 3-view RGB-D observation cost against bare MuJoCo."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np

from vbes.bench.timing import Comparison, compare
from vbes.sim import ENV_IDS


def bench_sim(task: str = "push", steps: int = 200, renders: int = 30, rounds: int = 5) -> list[Comparison]:
    """Measure env control steps and multi-view observations against bare MuJoCo calls on
    the same compiled model."""
    env = gym.make(ENV_IDS[task], task={"max_episode_steps": 10**9})
    env.reset(seed=0)
    raw = env.unwrapped
    model = raw.scene.model
    substeps = raw.config.control.substeps
    bare_data = mujoco.MjData(model)
    mujoco.mj_copyData(bare_data, model, raw.data)
    action = np.zeros(env.action_space.shape, dtype=np.float32)

    results = [
        compare(
            f"{task} env.step (gym.make) vs mj_step x{substeps}",
            lambda: mujoco.mj_step(model, bare_data, nstep=substeps),
            lambda: env.step(action),
            calls=steps,
            rounds=rounds,
            unit="control step",
        )
    ]

    drawn = [(int(raw.scene.rig_cameras[i]), cam) for i, cam in raw._episode_views]
    renderer = mujoco.Renderer(model, height=drawn[0][1].height, width=drawn[0][1].width)

    def bare_views() -> None:
        for cam_id, _ in drawn:
            renderer.update_scene(raw.data, camera=cam_id)
            renderer.render()
            renderer.enable_depth_rendering()
            renderer.render()
            renderer.disable_depth_rendering()

    results.append(
        compare(
            f"{len(drawn)}-view RGB-D observation vs mujoco.Renderer",
            bare_views,
            raw.render_views,
            calls=renders,
            rounds=rounds,
            unit="observation",
        )
    )
    renderer.close()
    env.close()
    return results


def format_results(results: list[Comparison]) -> str:
    lines = [f"{'measurement':<52} {'baseline':>12} {'vbes':>12} {'ratio':>7}"]
    for r in results:
        if r.unit == "control step":
            b, c = f"{1 / r.baseline:8.0f} st/s", f"{1 / r.candidate:8.0f} st/s"
        else:
            b, c = f"{r.baseline * 1e3:8.2f} ms", f"{r.candidate * 1e3:8.2f} ms"
        lines.append(f"{r.name:<52} {b:>12} {c:>12} {r.ratio:6.2f}x")
    return "\n".join(lines)
