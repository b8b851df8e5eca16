"""Running a behavior for one episode in a vbes env."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym

from vbes.behaviors.base import Behavior


@dataclass
class EpisodeResult:
    success: bool
    final_distance: float
    steps: int
    blowup: bool


def run_episode(
    env: gym.Env, behavior: Behavior, seed: int, options: dict[str, Any] | None = None, frames: list | None = None
) -> EpisodeResult:
    """Reset ``env`` with ``seed`` and ``options``, run ``behavior`` until the episode ends.
    With ``frames``, append ``env.render()`` after the reset and every step."""
    raw = env.unwrapped
    env.reset(seed=seed, options=options)
    full = behavior.needs_observation
    behavior.reset(raw.abstract_state(full), raw.config.control)
    if frames is not None:
        frames.append(env.render())
    steps, info = 0, {"is_success": 0.0, "distance": float("nan"), "blowup": False}
    while True:
        _, _, terminated, truncated, info = env.step(behavior.act(raw.abstract_state(full)))
        steps += 1
        if frames is not None:
            frames.append(env.render())
        if terminated or truncated:
            break
    return EpisodeResult(bool(info["is_success"]), float(info["distance"]), steps, bool(info["blowup"]))


def one_thread() -> None:
    """One torch thread per simulation worker: learned behaviors run tiny networks, and two
    threads per worker on shared cores made spawned workers ~3x slower (a forked child gets
    one thread from torch's fork handler, a spawned one does not)."""
    import torch

    torch.set_num_threads(1)
