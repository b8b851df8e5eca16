"""Does an ensemble of selectors (e.g. the same recipe trained from several seeds) choose
better than its members? Every checkpoint scores the same views of every scene (drawn with one
seed, as ``vbes selector validate`` draws them), and a second, disjoint set of views for view
invariance; each subset of the checkpoints is scored with its members' probabilities averaged
and chosen by their mean prior and margin. Stores are pooled (``STORE`` or ``STORE:SPLIT``,
split ``val`` or ``all``, default ``all``):

    python scripts/analysis/seed_ensemble.py --store STORE[:SPLIT] ... CKPT CKPT ...
"""

import argparse
import itertools

import numpy as np
import torch

from vbes.selector.batches import Concat, collate, open_data, to_batch
from vbes.selector.checkpoint import load_net
from vbes.selector.metrics import choose, roc_auc, selection
from vbes.selector.validate import _other_views


def scores(nets: list, spec: str) -> dict[str, np.ndarray]:
    """Per checkpoint ``p, q [K, N, B]`` (input views, other views), labels and masks of a store."""
    store, _, split = spec.partition(":")
    config = nets[0][1]
    data = open_data(store, config.views_per_scene, config.val_fraction, 0, False)
    source = {"val": data.val, "all": Concat([data.train, data.val])}[split or "all"]
    p, q, y, m = [[] for _ in nets], [[] for _ in nets], [], []
    for start in range(0, len(source), 4):
        collated = collate([source[i] for i in range(start, min(len(source), start + 4))])
        rng = np.random.default_rng([0, 7, start])
        batch = to_batch(collated, config.input_views, config.target_views, rng, True)
        other = _other_views(collated, batch, config.input_views, rng)
        if other is None:
            raise SystemExit(f"{store}: too few views per scene for a disjoint second set")
        for k, (net, _) in enumerate(nets):
            with torch.no_grad():
                p[k].append(torch.sigmoid(net.score(net.encode(batch.inputs), batch.box_center)).numpy())
                q[k].append(torch.sigmoid(net.score(net.encode(other), batch.box_center)).numpy())
        y.append(batch.labels.numpy())
        m.append(batch.label_mask.numpy())
    stack = [np.stack([np.concatenate(r) for r in rows]) for rows in (p, q)]
    return {"p": stack[0], "q": stack[1], "y": np.concatenate(y), "m": np.concatenate(m)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoints", nargs="+")
    parser.add_argument("--store", action="append", required=True, help="STORE or STORE:SPLIT (repeatable)")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    nets = [load_net(c)[:2] for c in args.checkpoints]
    for net, _ in nets:
        net.eval()
        if net.behaviors != nets[0][0].behaviors:
            raise SystemExit(f"checkpoints: {args.checkpoints[0]} and another score different behaviors")
    parts = [scores(nets, s) for s in args.store]
    s = {k: np.concatenate([d[k] for d in parts], axis=1 if k in ("p", "q") else 0) for k in ("p", "q", "y", "m")}
    priors = np.stack([np.asarray(net.behavior_prior) for net, _ in nets])
    margins = np.array([config.choice_margin for _, config in nets])
    behaviors = nets[0][0].behaviors
    known = s["m"] > 0.5
    for size in range(1, len(nets) + 1):
        for members in itertools.combinations(range(len(nets)), size):
            pick = list(members)
            p, q = s["p"][pick].mean(0), s["q"][pick].mean(0)
            prior, margin = priors[pick].mean(0), float(margins[pick].mean())
            sel = selection(p, s["y"], s["m"], behaviors, prior, margin)
            n, won = sel["scenes"], round(sel["selection"] * sel["scenes"])
            same = float((choose(p, prior, margin) == choose(q, prior, margin)).mean())
            auc = roc_auc(p[known], s["y"][known])
            name = "+".join(str(i) for i in pick)
            print(
                f"{name}: selection {won}/{n} = {won / n:.3f}, x oracle {sel['selection_over_oracle']:.3f}, "
                f"view invariance {same:.3f}, AUC {auc:.3f}"
            )


if __name__ == "__main__":
    main()
