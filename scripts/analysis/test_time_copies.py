"""Does a grasp selector gain from test-time copies of each scene? Every scene of a store is
scored as it is, mirrored through the table's x-z plane and turned by 1-3 quarter turns about
its object (the transforms of training's ``--mirror`` / ``--turn``); each copy's scores are
mapped back to the original behaviors (``mirror_permutation`` / ``turn_sources``) and averaged
where defined, then chosen as ``vbes selector validate`` chooses. Prints selection per average,
and with ``--object`` the top-grasp labels and scores of that object's scenes (where it misses).

    python scripts/analysis/test_time_copies.py CKPT STORE [--split all] [--object car-s1-001]
"""

import argparse

import numpy as np
import torch

from vbes.behaviors.base import mirror_permutation, turn_sources
from vbes.selector.batches import Concat, collate, mirror_item, open_data, to_batch, turn_item
from vbes.selector.checkpoint import load_net
from vbes.selector.metrics import selection

#: copy index v: v % 4 quarter turns, mirrored first where v >= 4
AVERAGES = {"plain": [0], "mirror": [0, 4], "turns": [0, 1, 2, 3], "half turn": [0, 2], "all eight": list(range(8))}


def copy_scores(ckpt: str, store: str, split: str) -> dict:
    """Per scene ``p [N, 8, B]`` (NaN where a copy says nothing of a behavior), labels, masks,
    objects, and the checkpoint's choice prior and margin."""
    net, config, _ = load_net(ckpt)
    data = open_data(store, config.views_per_scene, config.val_fraction, config.seed, False)
    source = {"val": data.val, "all": Concat([data.train, data.val])}[split]
    perm = np.asarray(mirror_permutation(data.spec))
    turns = {k: np.asarray(turn_sources(data.spec, k)) for k in (1, 2, 3)}
    y0 = float(config.model.table_top_center[1])
    n_b = len(net.behaviors)
    scores, labels, masks, objects = [], [], [], []
    for start in range(0, len(source), 8):
        items = [source[i] for i in range(start, min(len(source), start + 8))]
        out = np.full((len(items), 8, n_b), np.nan)
        for v in range(8):
            k, mirrored = v % 4, v >= 4
            copies = [mirror_item(s, y0, perm) for s in items] if mirrored else items
            copies = [turn_item(s, k, turns[k]) for s in copies] if k else copies
            rng = np.random.default_rng([config.seed, 7, start])
            batch = to_batch(collate(copies), config.input_views, config.target_views, rng, config.use_labels)
            with torch.no_grad():
                p = torch.sigmoid(net.forward_batch(batch, "joint").logits).numpy()
            # copy behavior j does what behavior back[j] does on the original scene
            back = turns[k] if k else np.arange(n_b)
            if mirrored:
                back = np.where(back >= 0, perm[np.maximum(back, 0)], -1)
            known = back >= 0
            out[:, v, back[known]] = p[:, known]
        scores.append(out)
        labels += [s["labels"] for s in items]
        masks += [s["label_mask"] for s in items]
        objects += [s["object"] for s in items]
    return {
        "p": np.concatenate(scores),
        "y": np.asarray(labels) > 0.5,
        "m": np.asarray(masks) > 0.5,
        "objects": np.asarray(objects),
        "behaviors": net.behaviors,
        "prior": net.behavior_prior,
        "margin": config.choice_margin,
    }


def selections(s: dict) -> dict[str, tuple[int, int, int]]:
    """Average name -> (selected successes, oracle successes, scenes with every behavior tried)."""
    out = {}
    for name, copies in AVERAGES.items():
        q = np.nan_to_num(np.nanmean(s["p"][:, copies], axis=1), nan=0.0)
        sel = selection(q, s["y"], s["m"], s["behaviors"], s["prior"], s["margin"])
        n = sel["scenes"]
        out[name] = (round(sel.get("selection", 0.0) * n), round(sel.get("oracle", 0.0) * n), n)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint")
    parser.add_argument("store")
    parser.add_argument("--split", choices=["val", "all"], default="all")
    parser.add_argument("--object", default=None, help="also print this object's top-grasp labels and scores")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    s = copy_scores(args.checkpoint, args.store, args.split)
    for name, (won, oracle, n) in selections(s).items():
        print(f"{name}: selection {won / n:.3f} ({won}/{n}), x oracle {won / max(oracle, 1):.3f}")
    if args.object:
        top = [i for i, b in enumerate(s["behaviors"]) if b.startswith("top")]
        print("top grasps: " + " ".join(s["behaviors"][i] for i in top))
        for row in np.flatnonzero(s["objects"] == args.object):
            won = "".join(str(int(v)) for v in s["y"][row, top])
            print(f"  labels {won} scores " + " ".join(f"{v:.2f}" for v in s["p"][row, 0, top]))


if __name__ == "__main__":
    main()
