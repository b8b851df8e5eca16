"""Why plates are the grasp selector's largest miss: per plate instance of each store, its
procedural parameters (scaled to the drawn size, metres) and the share of top and of side
grasps that succeeded on its scenes, so a reader can see whether the test plates behave like
the training ones, and its box (the half extents of ``box_half_extents``, which a selector
could be given) with, over all plates listed, how well the box tells top-grasp success. An
analysis of stored labels; it regenerates each plate's parameters from the catalogue seed
(`vbes.objects.families`).

    python scripts/analysis/grasp_plates.py STORE [STORE ...]
"""

import sys
from collections import defaultdict

import numpy as np

from vbes.data.dataset import SceneDataset
from vbes.data.store import SceneStore
from vbes.objects.catalogue import _instance_rng
from vbes.objects.families import FAMILIES

SIZES = ("radius", "rim_height", "thickness", "foot_height")


def plates(path: str) -> dict[str, list[list[float]]]:
    """Object name -> one row per scene: scale, scaled sizes, well fraction, top, side success,
    box half extent in x and in z."""
    data = SceneDataset(path)
    seed = data.header["catalogue"]["seed"]
    store = SceneStore.open(path)
    scales = store.read("scenes/scale", data.scenes)
    halves = store.read("scenes/box_half_extents", data.scenes)
    top = np.array([b.startswith("top") for b in data.behaviors])
    out: dict[str, list[list[float]]] = defaultdict(list)
    params_of: dict[str, dict[str, float]] = {}
    for name, scale, half, won, tried in zip(
        data.objects, scales, halves, data.labels, data.label_mask > 0, strict=True
    ):
        if not name.startswith("plate-"):
            continue
        if name not in params_of:
            rng = _instance_rng(seed, "plate", int(name.rsplit("-", 1)[1]))
            params_of[name] = FAMILIES["plate"].generate(rng)[1]
        params = params_of[name]
        sizes = [params[k] * float(scale) for k in SIZES]
        shares = [won[top & tried].mean(), won[~top & tried].mean()]
        out[name].append([float(scale), *sizes, params["well_fraction"], *shares, float(half[0]), float(half[2])])
    return out


if __name__ == "__main__":
    print("store object scenes | scale " + " ".join(SIZES) + " well_fraction | top side (success share) | box hx hz")
    means = []
    for store in sys.argv[1:]:
        for name, rows in plates(store).items():
            m = np.mean(rows, 0)
            means.append(m)
            print(
                f"{store} {name} {len(rows)} | " + " ".join(f"{v:.3f}" for v in m[:6]) + f" | {m[6]:.2f} {m[7]:.2f}"
                f" | {m[8]:.3f} {m[9]:.4f}"
            )
    if len(means) > 2:
        m = np.array(means)
        r_hz, r_hx = (np.corrcoef(m[:, k], m[:, 6])[0, 1] for k in (9, 8))
        print(f"{len(m)} plates: top-grasp share against box half-height r = {r_hz:.2f}, half-width r = {r_hx:.2f}")
