"""What each scale of ``vbes reproduce`` decides, per task, as the configs its stages run.

tiny fits ``make demo`` (minutes on 2 cores); small is the CPU reference; paper needs a GPU.
The configs are built on demand (:func:`scale_of`), so importing the pipeline stays light.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

from vbes.config import ConfigError, deep_merge, from_dict, to_dict

if TYPE_CHECKING:
    from vbes.baselines.imitation import ImitationConfig
    from vbes.selector.config import TrainConfig
    from vbes.workflows.push_training import PushTrainConfig

C = TypeVar("C")


@dataclass(frozen=True)
class Scale:
    """Everything a scale decides for one task; the stages add the run folder's paths."""

    catalogue: str
    library: str
    behaviors_per_scene: int | None
    """Behaviors tried per training scene (None: all of them)."""
    scenes_per_configuration: int
    selector: TrainConfig
    ablations: TrainConfig
    """The selector's config for the ablation runs of the baselines stage."""
    imitation: ImitationConfig
    """The two BC + DAgger baselines (Abstract 3D + Image, Contextual 3D), without data or inputs."""
    episodes_per_configuration: int = 3
    max_test_configurations: int | None = None
    abstract_3d: PushTrainConfig | None = None
    """Grasp: the Abstract 3D baseline's training (push uses the zoo's generalist)."""


def override(config: C, **fields: Any) -> C:
    """``config`` with ``fields`` set (nested dicts merge), checked as its type's fields."""
    return from_dict(type(config), deep_merge(to_dict(config), fields))


def _selector(name: str, ablations: dict[str, Any] | None = None, **fields: Any) -> tuple[TrainConfig, TrainConfig]:
    """The selector's config (preset ``name`` with ``fields``) and the ablations' (with ``ablations`` too)."""
    from vbes.selector.config import preset

    selector = override(preset(name), **fields)
    return selector, override(selector, **(ablations or {}))


def _imitation(**fields: Any) -> ImitationConfig:
    from vbes.baselines.imitation import ImitationConfig

    return from_dict(ImitationConfig, fields, "imitation")


def _grasp_a3d(catalogue: str, **fields: Any) -> PushTrainConfig:
    """Grasp Abstract 3D learns from the demonstrations by an unfiltered BC term: with the
    Q-filter on (bc_alpha 2.5) it stayed at 0.0 success for 30k steps; without it (bc_alpha
    0.2) it reached 0.275 on its training configurations after 8k (BENCHMARKS.md)."""
    from vbes.workflows.push_training import PushTrainConfig

    base = {"name": "abstract-3d", "task": "grasp", "catalogue": catalogue, "q_filter": False, "bc_alpha": 0.2}
    return from_dict(PushTrainConfig, {**base, "keep": "best", **fields}, "abstract_3d")


#: Small scale trains by step budgets, not wall-clock limits, so a shared machine gives the
#: same networks, only later: the selector its preset's 6,000 steps, each ablation run 4,000
#: (push on an idle machine with 8^3 crops: 2D ~7 min, pretrain ~11 min, keys ~8 min; BENCHMARKS.md).
SMALL_SELECTOR: dict[str, Any] = {"time_limit_min": None}
SMALL_ABLATIONS: dict[str, Any] = {"steps": 4000}

#: The BC + DAgger baselines at tiny scale: a few scenes, one DAgger iteration.
TINY_IMITATION: dict[str, Any] = {"dagger_iterations": 1, "scenes_per_iteration": 8, "epochs": 2}
#: ... and at small scale: every training scene with an expert, one DAgger iteration, 20
#: epochs after each: on grasp, 8 epochs left the cloned learner at 0.036 on its training
#: scenes and 20 gave 0.293, while more DAgger iterations lowered it (BENCHMARKS.md).
SMALL_IMITATION: dict[str, Any] = {
    "dagger_iterations": 1,
    "epochs": 20,
    "batch_size": 256,
    "image_size": 48,
    "threads": 2,
}

#: The tiny selector: 300 steps, validated every 100; its ablation runs 100 steps each.
TINY_SELECTOR: dict[str, Any] = {"steps": 300, "val_every": 100}
TINY_ABLATIONS: dict[str, Any] = {"steps": 100}


def grasp_tiny() -> Scale:
    selector, ablations = _selector("tiny", TINY_ABLATIONS, **TINY_SELECTOR)
    budget = {"total_steps": 2000, "demonstrations": 20, "eval_every": 1000, "checkpoint_every": 1000}
    return Scale(
        "grasp-tiny",
        "grasp-30",
        behaviors_per_scene=10,
        scenes_per_configuration=2,
        selector=selector,
        ablations=ablations,
        imitation=_imitation(**TINY_IMITATION),
        episodes_per_configuration=2,
        abstract_3d=_grasp_a3d("grasp-tiny", **budget),
    )


def grasp_small() -> Scale:
    """Every grasp behavior on each scene: 10 random ones left the selector short of data (V-BEs
    0.717 on the recorded episodes, 0.883 with all); 90 training objects on 3 scenes per
    configuration, not 18 on 6, since objects, not scenes of them, lift selection on the
    unseen test objects (BENCHMARKS.md); 10% of them validate (9 objects, ~90 scenes)."""
    selector, ablations = _selector("small", SMALL_ABLATIONS, **SMALL_SELECTOR, val_fraction=0.1)
    budget = {"total_steps": 30_000, "demonstrations": 300, "eval_every": 5_000, "checkpoint_every": 5_000}
    return Scale(
        "grasp-small-plus",
        "grasp-30",
        behaviors_per_scene=None,
        scenes_per_configuration=3,
        selector=selector,
        ablations=ablations,
        imitation=_imitation(**SMALL_IMITATION),
        episodes_per_configuration=3,
        abstract_3d=_grasp_a3d("grasp-small-plus", **budget),
    )


def grasp_paper() -> Scale:
    selector, ablations = _selector("paper")
    return Scale(
        "grasp-paper",
        "grasp-30",
        behaviors_per_scene=10,
        scenes_per_configuration=3,
        selector=selector,
        ablations=ablations,
        imitation=_imitation(),
        episodes_per_configuration=3,
        abstract_3d=_grasp_a3d("grasp-paper", total_steps=1_000_000),
    )


def push_tiny() -> Scale:
    selector, ablations = _selector("tiny", TINY_ABLATIONS, **TINY_SELECTOR)
    return Scale(
        "push-tiny",
        "push-zoo",
        behaviors_per_scene=5,
        scenes_per_configuration=2,
        selector=selector,
        ablations=ablations,
        imitation=_imitation(**TINY_IMITATION),
        episodes_per_configuration=2,
    )


def push_small() -> Scale:
    """Every push behavior on 4 scenes per configuration: 5 random ones on 2 gave AUC 0.66 (BENCHMARKS.md)."""
    selector, ablations = _selector("small", SMALL_ABLATIONS, **SMALL_SELECTOR)
    return Scale(
        "push-small",
        "push-zoo",
        behaviors_per_scene=None,
        scenes_per_configuration=4,
        selector=selector,
        ablations=ablations,
        imitation=_imitation(**SMALL_IMITATION),
        episodes_per_configuration=3,
    )


def push_paper() -> Scale:
    selector, ablations = _selector("paper")
    return Scale(
        "push-paper",
        "push-zoo",
        behaviors_per_scene=5,
        scenes_per_configuration=3,
        selector=selector,
        ablations=ablations,
        imitation=_imitation(),
        episodes_per_configuration=3,
    )


#: (task, scale) -> the function that builds that Scale.
SCALES: dict[tuple[str, str], Callable[[], Scale]] = {
    ("grasp", "tiny"): grasp_tiny,
    ("grasp", "small"): grasp_small,
    ("grasp", "paper"): grasp_paper,
    ("push", "tiny"): push_tiny,
    ("push", "small"): push_small,
    ("push", "paper"): push_paper,
}


def scale_of(task: str, name: str) -> Scale:
    """The settings of ``task`` at scale ``name``; a ConfigError for a pair with none."""
    if (task, name) not in SCALES:
        raise ConfigError(f"reproduce: no preset for task {task!r} at scale {name!r}")
    return SCALES[task, name]()
