"""``vbes bench sim``: env step and 3-view RGB-D observation cost against bare MuJoCo (for the
transport task, on its default cup of grains: the step includes the Panda's IK)."""

from __future__ import annotations

import statistics
import time

import gymnasium as gym
import mujoco
import numpy as np

from vbes.bench.timing import Comparison, compare
from vbes.sim import ENV_IDS


def bench_sim(task: str = "push", steps: int = 200, renders: int = 30, rounds: int = 5) -> list[Comparison]:
    """Measure env control steps and multi-view observations against bare MuJoCo calls on
    the same compiled model, and the Python time of a step alone."""
    if task == "transport":  # a cup of grains: the particles are what the task's physics costs
        env = gym.make(ENV_IDS[task], max_episode_steps=10**9)
        env.reset(seed=0, options={"item": 1})
    else:
        env = gym.make(ENV_IDS[task], task={"max_episode_steps": 10**9})
        env.reset(seed=0)
    raw = env.unwrapped
    model = raw.scene.model
    substeps = raw.config.control.substeps
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    # One step before copying, so that what the timed steps command is in place (grasp: the
    # gripper turned to the action's pose, the fingers half open): the bare copy then
    # simulates the very trajectory env.step does, and the ratio is the env's own cost, not
    # a cheaper or dearer physics state.
    env.step(action)
    bare_data = mujoco.MjData(model)
    mujoco.mj_copyData(bare_data, model, raw.data)

    step = compare(
        f"{task} env.step (gym.make) vs mj_step x{substeps}",
        lambda: mujoco.mj_step(model, bare_data, nstep=substeps),
        lambda: env.step(action),
        calls=steps,
        rounds=rounds,
        unit="control step",
    )
    python = python_step_time(env, action, calls=5 * steps, rounds=rounds)
    results = [
        step,
        Comparison(f"{task} env.step Python alone (mj_step a no-op)", "python", step.baseline, python),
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


def python_step_time(env: gym.Env, action: np.ndarray, calls: int, rounds: int) -> float:
    """Seconds per ``env.step`` outside physics: the step timed with ``mujoco.mj_step``
    replaced by a no-op (median over rounds). Everything else runs as usual (the wrappers,
    the action, the observation, reward and info), on a state that stands still. Its caches
    stay warm, so this is a lower bound on what the step adds to the physics."""
    real = mujoco.mj_step
    stubbed = 0

    def no_physics(*args: object, **kwargs: object) -> None:
        nonlocal stubbed
        stubbed += 1

    times = []
    mujoco.mj_step = no_physics
    try:
        env.step(action)
        for _ in range(rounds):
            start = time.perf_counter()
            for _ in range(calls):
                env.step(action)
            times.append((time.perf_counter() - start) / calls)
    finally:
        mujoco.mj_step = real
    if stubbed != calls * rounds + 1:
        raise RuntimeError("bench sim: env.step did not call mujoco.mj_step, so its Python time cannot be isolated")
    return statistics.median(times)


def format_results(results: list[Comparison]) -> str:
    lines = [f"{'measurement':<52} {'baseline':>12} {'vbes':>12} {'ratio':>7}"]
    for r in results:
        if r.unit == "control step":
            b, c = f"{1 / r.baseline:8.0f} st/s", f"{1 / r.candidate:8.0f} st/s"
            ratio = f"{r.ratio:6.2f}x"
        elif r.unit == "python":  # baseline: the bare physics step; ratio: the share it adds
            b, c = f"{r.baseline * 1e6:8.0f} us", f"{r.candidate * 1e6:8.1f} us"
            ratio = f"{r.ratio:+6.2f}x"
        else:
            b, c = f"{r.baseline * 1e3:8.2f} ms", f"{r.candidate * 1e3:8.2f} ms"
            ratio = f"{r.ratio:6.2f}x"
        lines.append(f"{r.name:<52} {b:>12} {c:>12} {ratio}")
    return "\n".join(lines)
