"""``vbes bench push-training``: env and gradient steps per second of the push-policy recipe
(4 envs, 2 gradient steps per vector step, goal features, Q-filtered BC term) against plain
single-env, one-gradient-step-per-env-step DDPG+HER (the ~50 env steps/s reference),
both measured in this process on the same catalogue."""

from __future__ import annotations

import tempfile
from dataclasses import replace

from vbes.workflows.push_training import PushTrainConfig, train_push


def bench_push_training(steps: int = 3000, catalogue: str = "push-small") -> list[tuple[str, dict]]:
    ours = PushTrainConfig(
        catalogue=catalogue,
        total_steps=steps,
        learning_starts=500,
        eval_every=10**9,
        checkpoint_every=10**9,
        eval_episodes=1,
        demonstrations=20,  # the BC term's cost is in every gradient step; collecting them is not timed
    )
    baseline = replace(ours, n_envs=1, gradient_steps=1, demonstrations=0, features="flat")
    results = []
    with tempfile.TemporaryDirectory(prefix="vbes-bench-push-") as tmp:
        for label, config in (("baseline: 1 env, 1 grad step / env step", baseline), ("vbes default", ours)):
            summary = train_push(replace(config, name=label.split(":")[0].replace(" ", "-"), out=tmp), progress=False)
            results.append((label, summary))
    return results


def format_results(results: list[tuple[str, dict]]) -> str:
    lines = [f"{'configuration':<42} {'env steps/s':>11} {'grad steps/s':>12}"]
    for label, s in results:
        lines.append(f"{label:<42} {s['env_steps_per_s']:>11.1f} {s['gradient_steps_per_s']:>12.1f}")
    base, ours = results[0][1], results[1][1]
    lines.append(f"env steps/s ratio vbes/baseline: {ours['env_steps_per_s'] / base['env_steps_per_s']:.2f}x")
    return "\n".join(lines)
