"""What each scale of ``vbes reproduce`` decides, per task, as the configs its stages run.

tiny fits ``make demo`` (minutes on 2 cores); small is the CPU reference; paper-objects is
small's networks and budgets on the paper's catalogues (grasp-paper: 207 train / 67 test objects,
push-paper: 75 / 25; every behavior on every scene, one episode per test configuration, so each
cell has 200 episodes); paper needs a GPU.
The configs are built on demand (:func:`scale_of`), so importing the pipeline stays light.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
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
    real_rows: tuple[str, ...] = ()
    """Real-mesh sets scored as extra test rows (``vbes objects import-real`` names; never trained on)."""
    real_episodes_per_configuration: int = 2
    """Episodes per configuration of each real-mesh row (their catalogues have few configurations)."""


def override(config: C, **fields: Any) -> C:
    """``config`` with ``fields`` set (nested dicts merge), checked as its type's fields."""
    return from_dict(type(config), deep_merge(to_dict(config), fields))


#: Per scale, either task: the selector preset of that name with these fields, and the ablation
#: runs' changes to it. Tiny: 300 steps, validated every 100, 100 per ablation run. Small trains
#: by step budgets, not wall-clock limits, so a shared machine gives the same networks, only
#: later: the preset's 6,000 steps, 4,000 per ablation run (push on an idle machine with 8^3
#: crops: 2D ~7 min, pretrain ~11 min, keys ~8 min; BENCHMARKS.md).
SELECTOR: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {
    "tiny": ({"steps": 300, "val_every": 100}, {"steps": 100}),
    "small": ({"time_limit_min": None}, {"steps": 4000}),
    "paper": ({}, {}),
}
#: The BC + DAgger baselines per scale. Tiny: a few scenes, one DAgger iteration. Small: every
#: training scene with an expert, one DAgger iteration, 20 epochs after each: on grasp, 8 epochs
#: left the cloned learner at 0.036 on its training scenes and 20 gave 0.293, while more DAgger
#: iterations lowered it (BENCHMARKS.md).
IMITATION: dict[str, dict[str, Any]] = {
    "tiny": {"dagger_iterations": 1, "scenes_per_iteration": 8, "epochs": 2},
    "small": {"dagger_iterations": 1, "epochs": 20, "batch_size": 256, "image_size": 48, "threads": 2},
    "paper": {},
}
#: Tasks whose imitation baselines are behavior cloning alone, the paper's Image baseline: the
#: transport behaviors have no teacher that labels states a learner visits (their
#: ``feedback`` refuses), so DAgger has nothing to aggregate.
BC_ONLY: frozenset[str] = frozenset({"transport"})
#: Grasp's Abstract 3D budget per scale. It learns from the demonstrations by an unfiltered BC
#: term: with the Q-filter on (bc_alpha 2.5) it stayed at 0.0 success for 30k steps; without it
#: (bc_alpha 0.2) it reached 0.275 on its training configurations after 8k (BENCHMARKS.md).
GRASP_A3D: dict[str, dict[str, Any]] = {
    "tiny": {"total_steps": 2000, "demonstrations": 20, "eval_every": 1000, "checkpoint_every": 1000},
    "small": {"total_steps": 30_000, "demonstrations": 300, "eval_every": 5_000, "checkpoint_every": 5_000},
    "paper": {"total_steps": 1_000_000},
}
LIBRARIES = {"grasp": "grasp-30", "push": "push-zoo", "transport": "transport-26"}
#: (task, scale) -> catalogue, behaviors per training scene (None: all), training scenes and
#: test episodes per configuration, and the selector's fields beyond SELECTOR's. Small tries
#: every behavior: grasp with 10 random ones left the selector short of data (V-BEs 0.717 on the
#: recorded episodes, 0.883 with all), push with 5 random ones on 2 scenes gave AUC 0.66. Grasp
#: small has 90 training objects on 3 scenes each, not 18 on 6, since objects, not scenes of
#: them, lift selection on the unseen test objects; 10% of them validate (9 objects, ~90 scenes).
#: Transport tries every behavior on 2 scenes of each training configuration (tiny: 24 scenes,
#: small: 152 scenes, ~4,000 trials at ~2 s); its validation objects are training items.
PLANS: dict[tuple[str, str], tuple[str, int | None, int, int, dict[str, Any]]] = {
    ("grasp", "tiny"): ("grasp-tiny", 10, 2, 2, {}),
    ("grasp", "small"): ("grasp-small-plus", None, 3, 3, {"val_fraction": 0.1}),
    ("grasp", "paper"): ("grasp-paper", 10, 3, 3, {}),
    ("push", "tiny"): ("push-tiny", 5, 2, 2, {}),
    ("push", "small"): ("push-small", None, 4, 3, {}),
    ("push", "paper"): ("push-paper", 5, 3, 3, {}),
    ("grasp", "paper-objects"): ("grasp-paper", None, 3, 1, {"val_fraction": 0.1}),
    ("push", "paper-objects"): ("push-paper", None, 3, 1, {"val_fraction": 0.1}),
    ("transport", "tiny"): ("transport-tiny", None, 2, 1, {"val_fraction": 0.34}),
    ("transport", "small"): ("transport-small", None, 2, 2, {"val_fraction": 0.15}),
}
#: (task, scale) -> the real-mesh sets scored beside the test split (the grasp categories' meshes).
REAL_ROWS: dict[tuple[str, str], tuple[str, ...]] = {("grasp", "paper-objects"): ("pybullet", "robosuite")}
#: Scales that take the selector preset and the SELECTOR / IMITATION / GRASP_A3D rows of another.
BASE: dict[str, str] = {"paper-objects": "small"}
#: Every scale name, in the order PLANS first names them.
SCALE_NAMES: tuple[str, ...] = tuple(dict.fromkeys(name for _, name in PLANS))


def build(task: str, name: str) -> Scale:
    """The Scale of ``task`` at scale ``name``, from the tables above."""
    from vbes.baselines.imitation import ImitationConfig
    from vbes.selector.config import preset

    catalogue, behaviors, scenes, episodes, fields = PLANS[task, name]
    base = BASE.get(name, name)
    selector = override(preset(base), **SELECTOR[base][0], **fields)
    bc_only = {"dagger_iterations": 0} if task in BC_ONLY else {}
    abstract_3d = None
    if task == "grasp":
        from vbes.workflows.push_training import PushTrainConfig

        a3d = {"name": "abstract-3d", "task": "grasp", "catalogue": catalogue, "q_filter": False, "bc_alpha": 0.2}
        abstract_3d = from_dict(PushTrainConfig, {**a3d, "keep": "best", **GRASP_A3D[base]}, "abstract_3d")
    return Scale(
        catalogue,
        LIBRARIES[task],
        behaviors_per_scene=behaviors,
        scenes_per_configuration=scenes,
        selector=selector,
        ablations=override(selector, **SELECTOR[base][1]),
        imitation=from_dict(ImitationConfig, {**IMITATION[base], **bc_only}, "imitation"),
        episodes_per_configuration=episodes,
        abstract_3d=abstract_3d,
        real_rows=REAL_ROWS.get((task, name), ()),
    )


#: (task, scale) -> the function that builds that Scale.
SCALES: dict[tuple[str, str], Callable[[], Scale]] = {key: partial(build, *key) for key in PLANS}


def scale_of(task: str, name: str) -> Scale:
    """The settings of ``task`` at scale ``name``; a ConfigError for a pair with none."""
    if (task, name) not in SCALES:
        raise ConfigError(f"reproduce: no preset for task {task!r} at scale {name!r}")
    return SCALES[task, name]()
