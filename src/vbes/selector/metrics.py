"""Validation figures of the selector: success-prediction ROC-AUC, selection success against
the oracle / best single behavior / random, and average precision of 3D boxes."""

from __future__ import annotations

from typing import Any

import numpy as np


def roc_auc(scores: np.ndarray, labels: np.ndarray) -> float | None:
    """Area under the ROC curve (the Mann-Whitney statistic, ties counted half); None when the
    labels hold one class only."""
    from scipy.stats import rankdata

    scores, labels = np.asarray(scores, dtype=np.float64).ravel(), np.asarray(labels).ravel() > 0.5
    n_pos, n_neg = int(labels.sum()), int((~labels).sum())
    if n_pos == 0 or n_neg == 0:
        return None
    ranks = rankdata(scores)
    return float((ranks[labels].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def choose(probs: np.ndarray, prior: np.ndarray | None = None, margin: float = 0.0) -> np.ndarray:
    """The behavior chosen per row of ``probs [N, B]``: among the behaviors whose probability is
    within ``margin`` of the row's highest, the first in a fixed order, by ``prior [B]`` (the
    success rate on the training data) and then library order. Many behaviors are equivalent on
    one object, and the argmax among near-equal probabilities flips with the views; a fixed
    preference among them does not (ties broken by probability would flip again). Without a
    prior, or with margin 0: the argmax."""
    p = np.asarray(probs, dtype=np.float64)
    if prior is None or margin <= 0:
        return p.argmax(1)
    prior = np.asarray(prior, dtype=np.float64)
    if prior.shape != p.shape[1:]:
        raise ValueError(f"prior: expected {p.shape[1]} values (one per behavior), got shape {prior.shape}")
    order = np.lexsort((np.arange(len(prior)), -prior))  # most preferred first
    preference = np.empty(len(prior))
    preference[order] = np.arange(len(prior), 0, -1)
    near = p >= p.max(1, keepdims=True) - margin
    return np.where(near, preference[None], 0.0).argmax(1)


def selection(
    probs: np.ndarray,
    labels: np.ndarray,
    mask: np.ndarray,
    behaviors: list[str],
    prior: np.ndarray | None = None,
    margin: float = 0.0,
) -> dict[str, Any]:
    """On the scenes where every behavior was tried: the stored success of the chosen behavior
    (selection; :func:`choose` with ``prior`` and ``margin``), of the best behavior per scene
    (oracle), of the single behavior best on these scenes (best single, in hindsight), of the
    one best on the training data (``prior``'s argmax: the single behavior a user without a
    selector would deploy) and of a uniformly random behavior (random, in expectation)."""
    full = np.all(np.asarray(mask) > 0.5, axis=1)
    n = int(full.sum())
    if n == 0:
        return {"scenes": 0}
    p, y = np.asarray(probs)[full], np.asarray(labels)[full] > 0.5
    chosen = y[np.arange(n), choose(p, prior, margin)]
    per_behavior = y.mean(0)
    best = int(per_behavior.argmax())
    oracle = float(y.any(1).mean())
    picked = float(chosen.mean())
    out = {
        "scenes": n,
        "selection": picked,
        "oracle": oracle,
        "best_single": float(per_behavior[best]),
        "best_single_name": behaviors[best],
        "random": float(y.mean()),
        "selection_over_oracle": picked / oracle if oracle > 0 else None,
    }
    if prior is not None:
        deployed = int(np.argmax(prior))
        out["trained_single"] = float(per_behavior[deployed])
        out["trained_single_name"] = behaviors[deployed]
    return out


def best_elsewhere(won: np.ndarray, groups: np.ndarray) -> tuple[int, int]:
    """A chooser that knows more than a selector may, to judge the oracle by: per scene (row of
    ``won [N, B]``, success per behavior) the behavior most successful on the *other* scenes of
    its group (ties: library order), e.g. the same object, or the same object pose. Returns its
    successes and the number of scenes scored (those with another scene in their group)."""
    won = np.asarray(won) > 0.5
    groups = np.asarray(groups)
    if won.ndim != 2 or groups.shape != won.shape[:1]:
        raise ValueError(f"groups: expected one per scene ({won.shape[:1]}), got shape {groups.shape}")
    total = scored = 0
    for g in np.unique(groups):
        rows = np.flatnonzero(groups == g)
        if len(rows) < 2:
            continue
        sums = won[rows].sum(0)
        for i in rows:
            total += int(won[i, np.argmax(sums - won[i])])
            scored += 1
    return total, scored


def average_precision(scores: np.ndarray, matched: np.ndarray, n_objects: int) -> float:
    """AP of ranked detections (``matched``: the detection is the first to hit an object above
    the IoU threshold), all-point interpolated, over ``n_objects`` ground-truth objects."""
    if n_objects == 0:
        return float("nan")
    order = np.argsort(-np.asarray(scores), kind="stable")
    tp = np.asarray(matched, dtype=np.float64)[order]
    if len(tp) == 0:
        return 0.0
    recall = np.cumsum(tp) / n_objects
    precision = np.cumsum(tp) / np.arange(1, len(tp) + 1)
    envelope = np.maximum.accumulate(precision[::-1])[::-1]
    steps = np.diff(np.concatenate([[0.0], recall]))
    return float((steps * envelope).sum())
