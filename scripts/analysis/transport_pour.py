"""A strip of frames of one transport episode (the overview camera), for the README and docs:
by default ``pour-right-e00`` on the env's default cup of grains.

    MUJOCO_GL=egl python scripts/analysis/transport_pour.py docs/transport-pour.png [--behavior B] [--item I]
"""

import argparse
import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from vbes.behaviors.base import build_library
from vbes.behaviors.library import library_spec
from vbes.behaviors.runner import run_episode
from vbes.files import atomic_write_bytes
from vbes.sim.transport import TransportEnv


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out")
    parser.add_argument("--behavior", default="pour-right-e00")
    parser.add_argument("--item", type=int, default=1, help="index into the env's default items (1: cup of grains)")
    parser.add_argument("--frames", type=int, default=6)
    args = parser.parse_args()
    env = TransportEnv(render_mode="rgb_array", max_episode_steps=330)
    behavior = {b.name: b for b in build_library(library_spec("transport-26"))}[args.behavior]
    frames: list = []
    result = run_episode(env, behavior, seed=0, options={"item": args.item, "pose": (0.5, -0.1, 0.0)}, frames=frames)
    picks = [round(i * (len(frames) - 1) / (args.frames - 1)) for i in range(args.frames)]
    fig, axes = plt.subplots(1, args.frames, figsize=(2.6 * args.frames, 2.2))
    for ax, i in zip(axes, picks, strict=True):
        ax.imshow(frames[i])
        ax.set_title(f"step {i}", fontsize=8)
        ax.axis("off")
    outcome = f"{env.on_plate():.0%} of the grains on the plate, success {int(result.success)}"
    fig.suptitle(f"{args.behavior}: {outcome}", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    atomic_write_bytes(args.out, buf.getvalue())
    print(f"{args.out}: {outcome}")


if __name__ == "__main__":
    main()
