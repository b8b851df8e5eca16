"""Active interaction labels, simulated on a pool of stored labels: which (scene, behavior)
trials are worth running, judged by the selector itself.

A store collected with ``--all-behaviors`` holds every behavior's outcome on every scene. An
active run sees a label only once it *queries* it, and pays one unit per query. Views cost
nothing: a scene can be rendered or photographed without the robot. Only trials are counted,
so the scenes' features are computed once, for all of them, by a frozen 3D encoder trained
without labels (a ``--mode pretrain`` selector: its features know nothing of the outcomes).

Each round then has three steps:

1. **Train** an ensemble of linear heads on the labels queried so far. Each head is the
   selector's keys, ``sigmoid(<F, kappa> + b)``, on the pool's features (whitened principal
   components). Heads are warm-started from the last round, and each trains on a bootstrap of
   the queried scenes.
2. **Score** every untried pair with the acquisition.
3. **Query** the best ones up to the round's budget.

The acquisitions:

* ``random-k``: the paper's K random behaviors per scene, K growing with the budget.
* ``uncertainty``: the pairs whose mean probability is closest to 0.5.
* ``disagreement``: the pairs on which the ensemble disagrees most (the std of its probabilities).
* ``decision``: the pairs that could change a scene's choice. A behavior's upper bound (mean +
  std) is set against the current choice's lower bound; the choice itself scores by how far the
  best rival's upper bound passes its lower bound.

Validation scores the heads on held-out objects' scenes with every behavior tried: selection
success (the stored outcome of each scene's argmax) and ROC-AUC. ``vbes bench active`` runs it.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import torch

from vbes.config import ConfigError, require
from vbes.selector.batches import collate, to_batch
from vbes.selector.config import TrainConfig
from vbes.selector.metrics import roc_auc
from vbes.selector.model import SelectorNet

Acquisition = Literal["random-k", "uncertainty", "disagreement", "decision"]
ACQUISITIONS: tuple[str, ...] = ("random-k", "uncertainty", "disagreement", "decision")


@dataclass
class ActiveConfig:
    """One simulated active run."""

    acquisition: Acquisition = "random-k"
    fractions: tuple[float, ...] = (0.1, 0.2, 1 / 3, 0.5, 1.0)
    """The share of the pool's labels queried by the end of each round (increasing, <= 1)."""
    start_fraction: float = 0.05
    """Labels drawn as random-k before the first acquisition (every acquisition starts alike)."""
    ensemble: int = 5
    dims: int = 256
    """Principal components of the frozen features the heads read."""
    steps: int = 300
    """Adam steps per round (full batches of the queried pairs)."""
    lr: float = 0.01
    weight_decay: float = 1e-3
    seed: int = 0

    def validate(self) -> None:
        require(self.acquisition in ACQUISITIONS, "acquisition", f"one of {', '.join(ACQUISITIONS)}", self.acquisition)
        f = list(self.fractions)
        require(
            bool(f) and all(a < b for a, b in zip([0.0, *f], f, strict=False)),
            "fractions",
            "increasing shares in (0, 1]",
            f,
        )
        require(f[-1] <= 1.0, "fractions", "shares <= 1", f)
        require(0 < self.start_fraction <= f[0], "start_fraction", f"a share in (0, {f[0]}]", self.start_fraction)
        require(self.ensemble >= 1, "ensemble", "an integer >= 1", self.ensemble)
        require(self.dims >= 1 and self.steps >= 1, "dims", "positive dims and steps", (self.dims, self.steps))


@dataclass
class Pool:
    """Frozen features of scenes with their stored outcomes."""

    features: np.ndarray  # N x D float32
    labels: np.ndarray  # N x K in {0, 1}
    tried: np.ndarray  # N x K bool: the label exists (all of them in an all-behaviors store)
    objects: list[str]
    behaviors: list[str]

    def __len__(self) -> int:
        return len(self.features)


@torch.no_grad()
def pool_features(net: SelectorNet, config: TrainConfig, source: Any, limit: int | None = None) -> Pool:
    """The crop features at each scene's true box (one fixed draw of ``config.input_views``
    views per scene), its labels, and its object."""
    net.eval()
    n = len(source) if limit is None else min(limit, len(source))
    feats, labels, masks, objects = [], [], [], []
    for start in range(0, n, 4):
        collated = collate([source[i] for i in range(start, min(n, start + 4))])
        batch = to_batch(
            collated, config.input_views, config.target_views, np.random.default_rng([config.seed, 7, start])
        )
        scene = net.encode(batch.inputs)
        feats.append(net.object_features(scene, batch.box_center).flatten(1).float().numpy())
        labels.append(batch.labels.numpy() > 0.5)
        masks.append(batch.label_mask.numpy() > 0.5)
        objects += list(collated.get("object") or ["?"] * len(batch.box_center))
    return Pool(np.concatenate(feats), np.concatenate(labels), np.concatenate(masks), objects, list(net.behaviors))


def whiten(pool: Pool, others: Sequence[Pool], dims: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """The pool's features (and ``others``') projected on the pool's top ``dims`` principal
    components and scaled to unit variance. The projection uses the pool's features alone:
    views are free, labels are not."""
    x = torch.as_tensor(pool.features, dtype=torch.float32)
    mean = x.mean(0)
    q = min(dims, len(x) - 1, x.shape[1])
    _, s, v = torch.pca_lowrank(x - mean, q=q, center=False, niter=4)
    scale = s / np.sqrt(max(len(x) - 1, 1))

    def project(f: np.ndarray) -> np.ndarray:
        z = (torch.as_tensor(f, dtype=torch.float32) - mean) @ v
        return (z / scale.clamp_min(1e-6)).numpy()

    return project(pool.features), [project(o.features) for o in others]


class Heads:
    """An ensemble of logistic heads ``[E, K, D]`` (+ biases) on whitened features."""

    def __init__(self, members: int, behaviors: int, dims: int, seed: int):
        gen = torch.Generator().manual_seed(seed)
        self.w = (torch.randn(members, behaviors, dims, generator=gen) * 0.01).requires_grad_()
        self.b = torch.zeros(members, behaviors, requires_grad=True)
        self.gen = gen

    def probs(self, x: np.ndarray) -> np.ndarray:
        """``[E, N, K]`` success probabilities."""
        with torch.no_grad():
            return torch.sigmoid(self._logits(torch.as_tensor(x))).numpy()

    def _logits(self, x: torch.Tensor) -> torch.Tensor:
        return torch.einsum("nd,ekd->enk", x, self.w) + self.b[:, None]

    def fit(self, x: np.ndarray, labels: np.ndarray, queried: np.ndarray, config: ActiveConfig) -> None:
        """Adam on the masked cross-entropy of the queried pairs; each member weighs the
        queried scenes by its own bootstrap (Poisson(1) counts)."""
        xs = torch.as_tensor(x)
        y = torch.as_tensor(labels, dtype=torch.float32)
        m = torch.as_tensor(queried, dtype=torch.float32)
        e = self.w.shape[0]
        boot = torch.poisson(torch.ones(e, len(x)), generator=self.gen) if e > 1 else torch.ones(1, len(x))
        weight = boot[:, :, None] * m[None]
        opt = torch.optim.Adam([self.w, self.b], lr=config.lr, weight_decay=config.weight_decay)
        denom = weight.sum().clamp_min(1.0)
        for _ in range(config.steps):
            loss = torch.nn.functional.binary_cross_entropy_with_logits(
                self._logits(xs), y.expand(e, -1, -1), weight=weight, reduction="sum"
            )
            opt.zero_grad(set_to_none=True)
            (loss / denom).backward()
            opt.step()


def pair_scores(acquisition: str, probs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """How much each (scene, behavior) pair is worth querying, ``[N, K]``, from the ensemble's
    ``[E, N, K]`` probabilities (random-k: a random score; ties broken at random)."""
    mean, std = probs.mean(0), probs.std(0)
    if acquisition == "random-k":
        score = rng.random(mean.shape)
    elif acquisition == "uncertainty":
        score = -np.abs(mean - 0.5)
    elif acquisition == "disagreement":
        score = std
    elif acquisition == "decision":
        choice = mean.argmax(1)
        rows = np.arange(len(mean))
        lower = (mean - std)[rows, choice]
        upper = mean + std
        score = upper - lower[:, None]
        rival = upper.copy()
        rival[rows, choice] = -np.inf
        score[rows, choice] = rival.max(1) - lower
    else:
        raise ConfigError(f"acquisition: expected one of {', '.join(ACQUISITIONS)}, got {acquisition!r}")
    return score + 1e-9 * rng.random(score.shape)


def acquire(
    acquisition: str,
    probs: np.ndarray,
    queried: np.ndarray,
    available: np.ndarray,
    budget: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """The ``budget`` untried pairs to query (a boolean mask like ``queried``). ``probs``: the
    ensemble's ``[E, N, K]`` probabilities; ``available``: pairs whose label exists."""
    free = available & ~queried
    budget = int(min(budget, free.sum()))
    pick = np.zeros_like(queried)
    if budget <= 0:
        return pick
    if acquisition == "random-k":
        return _random_k(free, queried, budget, rng)
    score = np.where(free, pair_scores(acquisition, probs, rng), -np.inf)
    flat = np.argpartition(-score.ravel(), budget - 1)[:budget]
    pick.ravel()[flat] = True
    return pick


def acquire_scenes(score: np.ndarray, free: np.ndarray, scenes: int, per_scene: int) -> list[tuple[int, list[int]]]:
    """A round of a live collection, where each visited scene gets the same number of trials:
    the ``scenes`` scenes whose best ``per_scene`` free pairs score highest in sum, each with
    those behaviors (best first)."""
    ranked = np.argsort(-np.where(free, score, -np.inf), axis=1)[:, :per_scene]
    enough = free.sum(1) >= per_scene
    value = np.where(enough, np.take_along_axis(np.where(free, score, 0.0), ranked, 1).sum(1), -np.inf)
    order = [int(i) for i in np.argsort(-value) if np.isfinite(value[i])][:scenes]
    return [(i, [int(b) for b in ranked[i]]) for i in order]


def _random_k(free: np.ndarray, queried: np.ndarray, budget: int, rng: np.random.Generator) -> np.ndarray:
    """The paper's labels: every scene gets random untried behaviors, as evenly as the budget
    allows (scenes with the fewest queried labels first, ties at random)."""
    pick = np.zeros_like(queried)
    have = queried.sum(1).astype(np.int64)
    order = [rng.permutation(np.flatnonzero(row)) for row in free]
    taken = np.zeros(len(free), dtype=np.int64)
    left = budget
    while left > 0:
        room = np.array([taken[i] < len(order[i]) for i in range(len(free))])
        if not room.any():
            break
        level = (have + taken)[room].min()
        rows = np.flatnonzero(room & (have + taken == level))
        rows = rng.permutation(rows)[:left]
        for i in rows:
            pick[i, order[i][taken[i]]] = True
            taken[i] += 1
        left -= len(rows)
    return pick


@dataclass
class RoundResult:
    round: int
    labels: int
    fraction: float
    selection: float
    auc: float
    train_s: float
    acquire_s: float
    wins_by_object: dict[str, int] = field(default_factory=dict)


def score_heads(heads: Heads, x: np.ndarray, val: Pool) -> tuple[float, float, dict[str, int]]:
    """Validation selection (argmax of the ensemble mean, on scenes with every behavior tried),
    ROC-AUC on the tried pairs, and the selection wins per object."""
    mean = heads.probs(x).mean(0)
    full = val.tried.all(1)
    choice = mean.argmax(1)
    won = val.labels[np.arange(len(mean)), choice] & full
    wins: dict[str, int] = {}
    for obj, w, f in zip(val.objects, won, full, strict=True):
        if f:
            wins[obj] = wins.get(obj, 0) + int(w)
    sel = float(won[full].mean()) if full.any() else float("nan")
    return sel, roc_auc(mean[val.tried], val.labels[val.tried].astype(np.float64)), wins


def run_active(pool: Pool, x: np.ndarray, val: Pool, xv: np.ndarray, config: ActiveConfig) -> list[RoundResult]:
    """One active run on the pool: random-k up to ``start_fraction`` and a first fit, then per
    fraction one round: score the untried pairs with the heads as they are, query up to the
    fraction, train (warm) and validate."""
    config.validate()
    rng = np.random.default_rng([config.seed, 2027])
    available = pool.tried
    total = int(available.sum())
    queried = _random_k(available, np.zeros_like(available), round(config.start_fraction * total), rng)
    heads = Heads(config.ensemble, len(pool.behaviors), x.shape[1], config.seed)
    heads.fit(x, pool.labels, queried, config)
    results: list[RoundResult] = []
    for r, fraction in enumerate(config.fractions):
        start = time.perf_counter()
        probs = heads.probs(x) if config.acquisition != "random-k" else np.zeros((1, *queried.shape))
        budget = round(fraction * total) - int(queried.sum())
        queried |= acquire(config.acquisition, probs, queried, available, budget, rng)
        acquired = time.perf_counter()
        heads.fit(x, pool.labels, queried, config)
        trained = time.perf_counter()
        sel, auc, wins = score_heads(heads, xv, val)
        labels = int(queried.sum())
        results.append(RoundResult(r, labels, labels / total, sel, auc, trained - acquired, acquired - start, wins))
    return results
