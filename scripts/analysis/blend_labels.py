"""Would a selector learn more from labels blended with the scene's pose? One trial per behavior
and scene is a noisy label; ``scripts/analysis/label_noise.py`` measured the blend
``(1 - w) own + w others`` (others: the mean of the other scenes of its configuration, the same
object, scale and yaw elsewhere on the table) a better estimate of fresh trials than the own
trial for w 0.2-0.3. This runs ``vbes train selector`` with the labels of the store named by
``--blend-store`` blended so (patched here, not an option), e.g.:

    python scripts/analysis/blend_labels.py --blend 0.25 --blend-store STORE train selector --data STORE ARGS...
"""

import argparse
import sys
from pathlib import Path

import numpy as np

from vbes.data.store import SceneStore


def others_mean(labels: np.ndarray, mask: np.ndarray, configuration: np.ndarray) -> np.ndarray:
    """Per scene and behavior the mean label of the *other* scenes of its configuration that
    tried the behavior; NaN where none did (the scene is its configuration's only one)."""
    out = np.full(labels.shape, np.nan)
    for c in np.unique(configuration):
        rows = np.flatnonzero(configuration == c)
        wins, tried = (labels[rows] * mask[rows]).sum(0), mask[rows].sum(0)
        for i in rows:
            n = tried - mask[i]
            np.divide(wins - labels[i] * mask[i], n, out=out[i], where=n > 0)
    return out


def blended(labels: np.ndarray, mask: np.ndarray, configuration: np.ndarray, w: float) -> np.ndarray:
    """``(1 - w) labels + w`` :func:`others_mean` (the own label where no other scene tried it)."""
    others = others_mean(labels, mask, configuration)
    others = np.where(np.isnan(others), labels, others)
    return ((1 - w) * labels + w * others).astype(labels.dtype)


if __name__ == "__main__":
    from vbes.cli import main
    from vbes.data import dataset

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--blend", type=float, required=True, help="w, the weight of the other scenes")
    parser.add_argument("--blend-store", required=True, help="the store whose labels are blended")
    args, rest = parser.parse_known_args()
    target = Path(args.blend_store).resolve()
    original = dataset.SceneDataset.__init__

    def init(self, path, *a, **k) -> None:
        original(self, path, *a, **k)
        if Path(path).resolve() == target:
            configuration = SceneStore.open(path).read("scenes/configuration", self.scenes)
            self.labels = blended(self.labels, self.label_mask, configuration, args.blend)
            print(f"labels of {len(self.scenes)} scenes of {path} blended, w {args.blend}")

    dataset.SceneDataset.__init__ = init
    sys.exit(main(rest))
