"""How noisy are one-trial labels, and would pooling a pose's scenes make better ones? Given a
store with one trial per behavior and scene and a store of the same plan collected with more
trials (``--trials-per-behavior 3``: the same scenes, the first trial seed shared), this scores
label estimates of each scene's success probability against the repeated store's *other*
trials (those with a seed the one-trial store did not use):

- the scene's own trial;
- the mean of the other scenes of its configuration (same object, scale, yaw; another table
  position), and blends ``(1 - w) own + w others``.

An analysis of stored outcomes, no network:

    python scripts/analysis/label_noise.py ONE_TRIAL_STORE REPEATED_STORE
"""

import argparse

import numpy as np
from blend_labels import others_mean

from vbes.data.dataset import SceneDataset
from vbes.data.store import SceneStore


def fresh_trials(one: str, repeated: str) -> tuple[SceneDataset, np.ndarray, np.ndarray]:
    """The one-trial dataset, and per scene and behavior the mean and count of the repeated
    store's trials whose seed differs from the one-trial store's."""
    data = SceneDataset(one)
    again = SceneDataset(repeated)
    if list(again.scenes) != list(data.scenes) or again.objects != data.objects:
        raise SystemExit(f"{repeated}: not the scenes of {one} (collect it with the same plan)")
    a, b = SceneStore.open(one), SceneStore.open(repeated)
    seed_a, beh_a = a.read("trials/seed", data.scenes), a.read("trials/behavior", data.scenes)
    seed_b, beh_b, won_b = (b.read(k, data.scenes) for k in ("trials/seed", "trials/behavior", "trials/success"))
    wins = np.zeros((len(data), len(data.behaviors)))
    count = np.zeros_like(wins)
    for i in range(len(data.scenes)):
        used = {(int(j), int(k)) for j, k in zip(beh_a[i], seed_a[i], strict=True)}
        for j, k, w in zip(beh_b[i], seed_b[i], won_b[i], strict=True):
            if (int(j), int(k)) not in used:
                wins[i, j] += w
                count[i, j] += 1
    return data, np.divide(wins, count, out=np.zeros_like(wins), where=count > 0), count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("one_trial")
    parser.add_argument("repeated")
    args = parser.parse_args()
    data, fresh, count = fresh_trials(args.one_trial, args.repeated)
    known = count > 0
    configuration = SceneStore.open(args.one_trial).read("scenes/configuration", data.scenes)
    own = data.labels
    others = others_mean(own, np.ones_like(own), configuration)
    agree = ((own > 0.5) == (fresh > 0.5))[known].mean()
    print(
        f"{len(own)} scenes, {int(known.sum())} (scene, behavior) cells with {int(count.sum())} fresh trials; "
        f"own trial agrees with (fresh mean > 0.5) on {agree:.3f}; success variance {fresh[known].var():.4f}"
    )
    for w in (0.0, 0.1, 0.2, 0.3, 0.5, 2 / 3, 1.0):
        estimate = (1 - w) * own + w * others
        mse = float(((estimate - fresh)[known] ** 2).mean())
        what = {0.0: " (own trial)", 2 / 3: " (pooled over the configuration)", 1.0: " (other scenes only)"}.get(w, "")
        print(f"  w {w:.2f}{what}: MSE against fresh trials {mse:.4f}")


if __name__ == "__main__":
    main()
