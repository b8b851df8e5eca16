"""Policies under test, stage two of the evaluation: each names a behavior per episode and rig.

A policy sees an episode's drawn views (RGB-D, intrinsics, ``world_T_cam``) and, only where
its name says so, the ground-truth box; its success is the outcome of the named behavior in
that episode (:mod:`vbes.evaluation.online`). Always reported alongside: ``random`` (a
behavior drawn uniformly, seeded by the episode), ``best-single`` (the library behavior with
the highest success on the *training* data, the same for every episode) and ``oracle`` (any
behavior that succeeded). Users and the baselines add policies with :func:`register_policy`:

    @register_policy("my-policy")
    def make(context: PolicyContext) -> Policy: ...
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from vbes.config import ConfigError
from vbes.evaluation.online import Episode, Rollouts


class Policy(Protocol):
    name: str
    """Row label in the tables."""

    def choose(self, episode: Episode, rig: str) -> int:
        """Index of the library behavior to run in ``episode``, from what ``rig`` saw."""
        ...


@dataclass
class PolicyContext:
    """What a policy factory may use: the rollouts' library and the run's inputs."""

    behaviors: list[str]
    task: str
    library: str
    seed: int = 0
    selector: Path | None = None
    """Trained selector checkpoint (best.pt)."""
    training_success: dict[str, float] | None = None
    """Success per behavior on the training data (picks best-single)."""
    checkpoints: dict[str, Path] = field(default_factory=dict)
    """Further trained models by policy name (the ablations: ``vbes-2d``, ``vbes-no-finetune``)."""
    baselines: list[str] = field(default_factory=list)
    """Baseline behaviors of the rollouts; choosing ``len(behaviors) + j`` runs baseline j."""


Factory = Callable[[PolicyContext], Policy]
_REGISTRY: dict[str, Factory] = {}


def register_policy(name: str) -> Callable[[Factory], Factory]:
    """Decorator: make a policy factory available to ``vbes evaluate --policies NAME``."""

    def wrap(factory: Factory) -> Factory:
        if name in _REGISTRY and _REGISTRY[name] is not factory:
            raise ConfigError(f"policy {name!r}: already registered")
        _REGISTRY[name] = factory
        return factory

    return wrap


def policy_names() -> list[str]:
    return list(_REGISTRY)


def make_policy(name: str, context: PolicyContext) -> Policy:
    if name not in _REGISTRY:
        raise ConfigError(f"policies: unknown policy {name!r}; expected one of {', '.join(_REGISTRY)}")
    return _REGISTRY[name](context)


@dataclass
class RandomPolicy:
    """A behavior drawn uniformly at random, from a stream fixed by (seed, episode, rig)."""

    n: int
    seed: int
    name: str = "Random behavior"

    def choose(self, episode: Episode, rig: str) -> int:
        seq = np.random.SeedSequence([self.seed, episode.index, sum(map(ord, rig))])
        return int(np.random.default_rng(seq).integers(self.n))


@dataclass
class FixedPolicy:
    """Always the same behavior."""

    index: int
    name: str

    def choose(self, episode: Episode, rig: str) -> int:
        return self.index


@dataclass
class OraclePolicy:
    """A behavior that succeeded, if any did (the library's upper bound)."""

    prior: np.ndarray
    """Tie-break: the behavior with the highest training success among those that succeeded."""
    name: str = "Oracle"

    def choose(self, episode: Episode, rig: str) -> int:
        scores = episode.success * 10.0 + self.prior
        return int(np.argmax(scores))


class SelectorPolicy:
    """The trained visually-grounded selector: views -> 3D features -> box -> best behavior."""

    def __init__(self, checkpoint: Path, behaviors: list[str], box: str, name: str):
        from vbes.selector.inference import Selector

        self.selector = Selector.load(checkpoint, library=behaviors)  # refuses another library's keys
        self.index = {b: behaviors.index(b) for b in self.selector.behaviors}
        self.box, self.name = box, name
        self.latency_ms: list[float] = []
        self.detected: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    def choose(self, episode: Episode, rig: str) -> int:
        views = {k: episode.views[rig][k] for k in ("rgb", "depth", "intrinsics", "world_T_cam")}
        if self.box == "gt":
            pred = self.selector.predict(views, box=(episode.box_center, episode.box_half_extents))
        else:
            pred = self.selector.predict(views, box_source=self.box)  # type: ignore[arg-type]
            self.detected.append((pred.box_center, pred.box_half_extents, episode.box_center, episode.box_half_extents))
        self.latency_ms.append(pred.latency_ms)
        return self.index[pred.best]


def _prior(context: PolicyContext) -> np.ndarray:
    if context.training_success is None:
        return np.zeros(len(context.behaviors))
    return np.asarray([context.training_success.get(b, 0.0) for b in context.behaviors], dtype=np.float64)


@register_policy("random")
def _random(context: PolicyContext) -> Policy:
    return RandomPolicy(len(context.behaviors), context.seed)


@register_policy("best-single")
def _best_single(context: PolicyContext) -> Policy:
    if context.training_success is None:
        raise ConfigError("best-single: needs the training data's success per behavior (--train-data)")
    index = int(np.argmax(_prior(context)))
    return FixedPolicy(index, f"Best single behavior ({context.behaviors[index]})")


@register_policy("abstract-3d")
def _abstract_3d(context: PolicyContext) -> Policy:
    """Table 1's "Abstract 3D": one policy on the GT box and gripper state for every object: a
    rollout baseline named ``abstract-3d`` (grasp: ``vbes library train-push --task grasp``),
    else the push library's generalist (DDPG/TD3 + HER on all training objects)."""
    if "abstract-3d" in context.baselines:
        index = len(context.behaviors) + context.baselines.index("abstract-3d")
        return FixedPolicy(index, "Abstract 3D (TD3 + HER + demonstrations)")
    if "generalist" not in context.behaviors:
        raise ConfigError(
            f"abstract-3d: library {context.library} has no behavior named 'generalist' and the rollouts no "
            "baseline named abstract-3d (--baseline abstract-3d=policy.zip)"
        )
    return FixedPolicy(context.behaviors.index("generalist"), "Abstract 3D (the generalist)")


def _rollout_baseline(name: str, label: str) -> Factory:
    """A closed-loop baseline run in every episode of the rollouts under ``name`` (``vbes
    evaluate --baseline NAME=policy.pt``): its row is that baseline's own outcome."""

    def make(context: PolicyContext) -> Policy:
        if name not in context.baselines:
            raise ConfigError(f"{name}: the rollouts have no baseline named {name} (--baseline {name}=policy.pt)")
        return FixedPolicy(len(context.behaviors) + context.baselines.index(name), label)

    return make


register_policy("abstract-3d-image")(_rollout_baseline("abstract-3d-image", "Abstract 3D + Image (BC + DAgger)"))
register_policy("contextual-3d")(_rollout_baseline("contextual-3d", "Contextual 3D (BC + DAgger)"))


@register_policy("oracle")
def _oracle(context: PolicyContext) -> Policy:
    return OraclePolicy(_prior(context))


def _selector(box: str, label: str) -> Factory:
    def make(context: PolicyContext) -> Policy:
        if context.selector is None:
            raise ConfigError("policies: the V-BEs selector needs a checkpoint (--selector best.pt)")
        return SelectorPolicy(context.selector, context.behaviors, box, label)

    return make


register_policy("vbes")(_selector("detector+depth", "V-BEs (ours)"))
register_policy("vbes-raw-detector")(_selector("detector", "V-BEs, detector box not refined"))
register_policy("vbes-gt-box")(_selector("gt", "V-BEs, ground-truth box"))
register_policy("vbes-depth-box")(_selector("depth", "V-BEs, box from depth"))


def _ablation(name: str, label: str) -> Factory:
    """A selector ablation with its own checkpoint; box from depth, as the row it is compared
    with (``vbes-depth-box``), since the ablations train no detector."""

    def make(context: PolicyContext) -> Policy:
        if name not in context.checkpoints:
            raise ConfigError(f"policies: {name} needs its checkpoint (--checkpoint {name}=best.pt)")
        return SelectorPolicy(context.checkpoints[name], context.behaviors, "depth", label)

    return make


register_policy("vbes-2d")(_ablation("vbes-2d", "V-BEs w/ 2D features, box from depth"))
register_policy("vbes-no-finetune")(_ablation("vbes-no-finetune", "V-BEs w/o fine-tuning, box from depth"))

#: What ``vbes evaluate`` runs unless told otherwise (those whose inputs are given).
DEFAULT_POLICIES = ("random", "best-single", "vbes", "vbes-gt-box", "oracle")


@dataclass
class Scores:
    """Every (episode, rig, policy): the behavior chosen and whether it succeeded."""

    policies: list[str]
    """Policy keys, in table order."""
    labels: dict[str, str]
    rigs: list[str]
    choice: dict[tuple[str, str], np.ndarray]
    """(policy, rig) -> behavior index per episode."""
    success: dict[tuple[str, str], np.ndarray]
    extras: dict[str, Any] = field(default_factory=dict)


def score(rollouts: Rollouts, policies: dict[str, Policy], progress: bool = True) -> Scores:
    """Let every policy choose on every episode seen by every rig."""
    from tqdm import tqdm

    rigs = rollouts.rigs
    episodes = rollouts.episodes
    choice, success = {}, {}
    total = len(policies) * len(rigs) * len(episodes)
    with tqdm(total=total, desc="policies choose", unit="choice", disable=not progress) as bar:
        for key, policy in policies.items():
            for rig in rigs:
                picks = np.zeros(len(episodes), np.int64)
                for e, ep in enumerate(episodes):
                    picks[e] = policy.choose(ep, rig)
                    bar.update()
                choice[key, rig] = picks
                success[key, rig] = np.asarray([ep.outcome(p, rig) for ep, p in zip(episodes, picks, strict=True)])
    extras: dict[str, Any] = {}
    for key, policy in policies.items():
        if isinstance(policy, SelectorPolicy):
            extras[key] = selector_extras(policy)
    labels = {k: p.name for k, p in policies.items()}
    return Scores(list(policies), labels, rigs, choice, success, extras)


def selector_extras(policy: SelectorPolicy) -> dict[str, Any]:
    """Latency and, for found boxes, their IoU with the ground truth."""
    import torch

    from vbes.perception.detector import box_iou

    out: dict[str, Any] = {"latency_ms_median": float(np.median(policy.latency_ms)) if policy.latency_ms else None}
    if policy.detected:

        def iou(*box: np.ndarray) -> float:
            c, h, gc, gh = (torch.as_tensor(np.asarray(b, np.float32).reshape(1, 3)) for b in box)
            return float(box_iou(c, h, gc, gh)[0, 0])

        ious = [iou(*d) for d in policy.detected]
        out["box_iou_mean"] = float(np.mean(ious))
        out["box_iou_at_0.25"] = float(np.mean(np.asarray(ious) >= 0.25))
    return out
