"""``vbes reproduce --task grasp|push --scale tiny|small|paper``: the whole pipeline.

Stages, in order: objects (the catalogue, validated in simulation) -> library (the behavior
spec; push uses the model zoo's trained policies) -> collection (the training scene store)
-> selector (GRNN features, detector and behavior keys, validated on a held-out share of the
*training* objects, so the test objects stay unseen until the evaluation) -> baselines (the
selector ablations of Table 1 on the same data: 2D features; no fine-tuning; for grasp the
Abstract 3D policy, TD3 + HER from the grasp controllers' demonstrations) -> imitation (the
BC + DAgger baselines Abstract 3D + Image and Contextual 3D, the latter on the self-supervised
GRNN features of the no-fine-tuning ablation) -> evaluation
(rollouts on the test objects from the training rig and an unseen rig) -> report. Each stage
writes ``stages/<name>.json`` with the digest of its config and inputs; a rerun skips a stage
whose record matches and whose outputs exist, and the collection, selector training and
rollouts resume inside a stage after an interruption.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vbes.config import ConfigError, deep_merge, from_dict, read_json, to_dict
from vbes.files import atomic_write_bytes, claim_folder, mark_folder

#: The kind of a run folder (see :func:`vbes.files.claim_folder`).
RUN_KIND = "reproduce run"
#: What a run folder holds.
RUN_ENTRIES = {"stages", "library.json", "data", "selector", "baselines", "report"}


@dataclass
class Scale:
    """Everything a scale decides, per task."""

    catalogue: str
    library: str
    behaviors_per_scene: int | None
    """Behaviors tried per training scene (None: all of them)."""
    scenes_per_configuration: int
    selector_preset: str
    selector: dict[str, Any] = field(default_factory=dict)
    """TrainConfig fields over the preset."""
    episodes_per_configuration: int = 3
    max_test_configurations: int | None = None
    ablations: dict[str, Any] = field(default_factory=dict)
    """TrainConfig fields over the selector's for the ablation runs of the baselines stage."""
    abstract_3d: dict[str, Any] = field(default_factory=dict)
    """Grasp: train-push config fields of the Abstract 3D baseline (push uses the generalist)."""
    imitation: dict[str, Any] = field(default_factory=dict)
    """ImitationConfig fields of the two BC + DAgger baselines (Abstract 3D + Image, Contextual 3D)."""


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

#: Grasp Abstract 3D learns from the demonstrations by an unfiltered BC term: with the
#: Q-filter on (bc_alpha 2.5) it stayed at 0.0 success for 30k steps; without it (bc_alpha
#: 0.2) it reached 0.275 on its training configurations after 8k (BENCHMARKS.md).
GRASP_A3D: dict[str, Any] = {"q_filter": False, "bc_alpha": 0.2, "keep": "best"}

#: tiny fits `make demo` (minutes on 2 cores); small is the CPU reference; paper needs a GPU.
SCALES: dict[tuple[str, str], Scale] = {
    ("grasp", "tiny"): Scale(
        "grasp-tiny",
        "grasp-30",
        10,
        2,
        "tiny",
        {"steps": 300, "val_every": 100},
        2,
        ablations={"steps": 100},
        imitation=TINY_IMITATION,
        abstract_3d={
            **GRASP_A3D,
            "total_steps": 2000,
            "demonstrations": 20,
            "eval_every": 1000,
            "checkpoint_every": 1000,
        },
    ),
    # every grasp behavior on each scene: 10 random ones left the selector short of data (V-BEs
    # 0.717 on the recorded episodes, 0.883 with all); 90 training objects on 3 scenes per
    # configuration, not 18 on 6, since objects, not scenes of them, lift selection on the
    # unseen test objects (BENCHMARKS.md); 10% of them validate (9 objects, ~90 scenes)
    ("grasp", "small"): Scale(
        "grasp-small-plus",
        "grasp-30",
        None,
        3,
        "small",
        {**SMALL_SELECTOR, "val_fraction": 0.1},
        3,
        ablations=SMALL_ABLATIONS,
        imitation=SMALL_IMITATION,
        abstract_3d={
            **GRASP_A3D,
            "total_steps": 30_000,
            "demonstrations": 300,
            "eval_every": 5_000,
            "checkpoint_every": 5_000,
        },
    ),
    ("grasp", "paper"): Scale(
        "grasp-paper", "grasp-30", 10, 3, "paper", {}, 3, abstract_3d={**GRASP_A3D, "total_steps": 1_000_000}
    ),
    ("push", "tiny"): Scale(
        "push-tiny",
        "push-zoo",
        5,
        2,
        "tiny",
        {"steps": 300, "val_every": 100},
        2,
        ablations={"steps": 100},
        imitation=TINY_IMITATION,
    ),
    # every push behavior on 4 scenes per configuration: 5 random ones on 2 gave AUC 0.66 (BENCHMARKS.md)
    ("push", "small"): Scale(
        "push-small",
        "push-zoo",
        None,
        4,
        "small",
        SMALL_SELECTOR,
        3,
        ablations=SMALL_ABLATIONS,
        imitation=SMALL_IMITATION,
    ),
    ("push", "paper"): Scale("push-paper", "push-zoo", 5, 3, "paper", {}, 3),
}


#: The table's rows before the ablations (then the oracle), for either task.
TABLE_POLICIES: tuple[str, ...] = (
    "random",
    "best-single",
    "abstract-3d",
    "abstract-3d-image",
    "contextual-3d",
    "vbes",
    "vbes-depth-box",
    "vbes-gt-box",
)

#: The imitation baselines: policy (and run folder) name -> their ImitationConfig inputs.
IMITATION_RUNS: dict[str, str] = {"abstract-3d-image": "image", "contextual-3d": "grnn"}


@dataclass
class AblationRun:
    """One selector training of the baselines stage."""

    config: Any
    out: Path
    init: Path | None = None
    policy: str | None = None
    """The evaluation policy this run's best.pt serves (None: an intermediate run)."""


def ablation_runs(config: Any, folder: Path) -> list[AblationRun]:
    """Table 1's selector ablations on the selector's data and budget: 2D features (a 2D CNN on
    per-view crops, trained on the labels), and no fine-tuning (the 3D network pretrained by
    occupancy and view prediction alone, then frozen while only the keys learn the labels)."""
    crops = dataclasses.replace(config, model=dataclasses.replace(config.model, features="crops2d"), mode="joint")
    pretrain = dataclasses.replace(config, mode="pretrain")
    keys = dataclasses.replace(config, mode="keys")
    return [
        AblationRun(crops, folder / "selector-2d", policy="vbes-2d"),
        AblationRun(pretrain, folder / "selector-pretrain"),
        AblationRun(
            keys, folder / "selector-keys", init=folder / "selector-pretrain" / "best.pt", policy="vbes-no-finetune"
        ),
    ]


def is_reproduce_run(path: Path) -> bool:
    """Whether ``path`` is a run folder (made before runs were marked): stages/ and only what runs hold."""
    path = Path(path)
    if not (path / "stages").is_dir():
        return False
    return {p.name for p in path.iterdir() if not p.name.startswith(".")} <= RUN_ENTRIES


def _digest(value: Any) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()[:16]


class Pipeline:
    """Runs stages, skipping those whose recorded digest matches."""

    def __init__(self, out: Path):
        self.out = out
        self.records: dict[str, dict[str, Any]] = {}

    def stage(self, name: str, inputs: Any, outputs: list[Path], run: Callable[[], Any]) -> Any:
        path = self.out / "stages" / f"{name}.json"
        digest = _digest(inputs)
        if path.is_file():
            record = json.loads(path.read_text())
            if record.get("digest") == digest and all(p.exists() for p in outputs):
                print(f"[reproduce] {name}: up to date, skipped ({path})")
                self.records[name] = record
                return record.get("result")
        print(f"[reproduce] {name}: running")
        start = time.perf_counter()
        result = run()
        seconds = round(time.perf_counter() - start, 1)
        record = {"digest": digest, "inputs": inputs, "result": result, "seconds": seconds}
        atomic_write_bytes(path, json.dumps(record, indent=1, default=str).encode())
        self.records[name] = record
        print(f"[reproduce] {name}: done in {record['seconds']:.0f} s")
        return result


def reproduce(
    task: str,
    scale: str,
    out: Path | None = None,
    workers: int | None = None,
    backend: str = "local",
    ray_address: str | None = None,
    progress: bool = True,
    overwrite: bool = False,
) -> tuple[dict[str, Any], Path]:
    """Run (or resume) the pipeline; the evaluation summary and the run folder. ``out`` must
    be new, empty or a run folder, unless ``overwrite``."""
    from vbes.behaviors.library import library_spec
    from vbes.data.collect import collect
    from vbes.data.plan import CollectConfig
    from vbes.evaluation.online import EvalConfig
    from vbes.evaluation.run import evaluate
    from vbes.objects.catalogue import build_catalogue, catalogue_config
    from vbes.selector.config import TrainConfig, preset

    if (task, scale) not in SCALES:
        raise ConfigError(f"reproduce: no preset for task {task!r} at scale {scale!r}")
    s = SCALES[task, scale]
    # absolute: the stage records hold paths under it, and the same folder named from another
    # directory (or relative vs absolute) must match them
    out = (Path(out) if out is not None else Path("runs/reproduce") / f"{task}-{scale}").resolve()
    claim_folder(out, RUN_KIND, overwrite=overwrite, recognise=is_reproduce_run)
    out.mkdir(parents=True, exist_ok=True)
    mark_folder(out, RUN_KIND)
    pipe = Pipeline(out)

    cat_config = catalogue_config(s.catalogue)

    def objects() -> dict[str, Any]:
        from vbes.sim.settle import SettleCheck

        cat = build_catalogue(cat_config, validator=SettleCheck(), workers=workers or 2)
        return {split: len(cat.configurations[split]) for split in ("train", "test")}  # type: ignore[index]

    pipe.stage("objects", to_dict(cat_config), [], objects)

    spec = library_spec(s.library)
    library_path = out / "library.json"

    def library() -> dict[str, Any]:
        spec.save(library_path)
        return {"name": spec.name, "behaviors": len(spec.behaviors)}

    pipe.stage("library", dataclasses.asdict(spec), [library_path], library)

    collect_config = CollectConfig(
        catalogue=s.catalogue,
        library=str(library_path),
        split="train",
        behaviors_per_scene=s.behaviors_per_scene,
        scenes_per_configuration=s.scenes_per_configuration,
    )
    store = out / "data" / "train"

    def collection() -> dict[str, Any]:
        report = collect(collect_config, store, workers, backend, ray_address, progress)
        return {"scenes": report.scenes, "trials": report.trials, "seconds": round(report.seconds, 1)}

    pipe.stage("collection", {"collect": to_dict(collect_config), "library": pipe.records["library"]["digest"]},
               [store], collection)  # fmt: skip

    train_config = from_dict(TrainConfig, deep_merge(to_dict(preset(s.selector_preset)), s.selector), "selector")
    selector_dir = out / "selector"

    def selector() -> dict[str, Any]:
        from vbes.selector.data import open_data
        from vbes.selector.train import train_selector

        data = open_data(str(store), train_config.views_per_scene, train_config.val_fraction, train_config.seed)
        summary = train_selector(train_config, data, selector_dir, progress=progress)
        best = (summary.get("best") or {}).get("metrics", {})
        return {k: best.get(k) for k in ("selection", "oracle", "best_single", "auc", "view_invariance")}

    selector_inputs = {"train": to_dict(train_config), "data": pipe.records["collection"]["digest"]}
    pipe.stage("selector", selector_inputs, [selector_dir / "best.pt"], selector)

    ablation_config = from_dict(TrainConfig, deep_merge(to_dict(train_config), s.ablations), "ablations")
    runs = ablation_runs(ablation_config, out / "baselines")
    a3d = None
    if task == "grasp":
        from vbes.workflows.push_training import PushTrainConfig

        fields = {"name": "abstract-3d", "task": "grasp", "catalogue": s.catalogue, "out": str(out / "baselines")}
        a3d = from_dict(PushTrainConfig, {**fields, **s.abstract_3d}, "abstract_3d")
    a3d_policy = out / "baselines" / "abstract-3d" / "policy.zip"

    def baselines() -> dict[str, Any]:
        from vbes.selector.data import open_data
        from vbes.selector.train import train_selector

        data = open_data(str(store), train_config.views_per_scene, train_config.val_fraction, train_config.seed)
        result = {}
        for run in runs:
            summary = train_selector(run.config, data, run.out, init=run.init, progress=progress)
            best = (summary.get("best") or {}).get("metrics", {})
            result[run.out.name] = {
                "parameters": summary["parameters"],
                "trainable": summary["trainable"],
                "elapsed_s": summary["elapsed_s"],
                **{k: best.get(k) for k in ("selection", "auc", "loss/total")},
            }
        if a3d is not None:
            from vbes.workflows.push_training import train_push

            summary = train_push(a3d, progress=progress)
            keep = ("steps", "final_success", "wall_s_this_run", "env_steps_per_s")
            result["abstract-3d"] = {k: summary.get(k) for k in keep}
        return result

    baseline_inputs = {
        "runs": [to_dict(r.config) for r in runs],
        "abstract_3d": to_dict(a3d) if a3d is not None else None,
        "data": pipe.records["collection"]["digest"],
    }
    outputs = [r.out / "best.pt" for r in runs] + ([a3d_policy] if a3d is not None else [])
    pipe.stage("baselines", baseline_inputs, outputs, baselines)
    checkpoints = {r.policy: r.out / "best.pt" for r in runs if r.policy}

    from vbes.baselines.imitation import ImitationConfig

    pretrained = out / "baselines" / "selector-pretrain" / "best.pt"  # GRNN features learned without labels
    imitation_configs = {
        name: from_dict(
            ImitationConfig,
            {
                **s.imitation,
                "data": str(store),
                "inputs": inputs,
                "selector": str(pretrained) if inputs == "grnn" else None,
            },
            f"imitation.{name}",
        )
        for name, inputs in IMITATION_RUNS.items()
    }

    def imitation() -> dict[str, Any]:
        from vbes.baselines.imitation import train_imitation

        result = {}
        for name, config in imitation_configs.items():
            summary = train_imitation(config, out / "baselines" / name, progress=progress)
            keep = ("label", "parameters", "experts", "kept_fit", "final_success", "elapsed_s")
            result[name] = {k: summary[k] for k in keep}
        return result

    imitation_inputs = {
        "runs": {k: to_dict(v) for k, v in imitation_configs.items()},
        "data": pipe.records["collection"]["digest"],
        "baselines": pipe.records["baselines"]["digest"],
    }
    imitation_policies = {name: out / "baselines" / name / "policy.pt" for name in imitation_configs}
    pipe.stage("imitation", imitation_inputs, list(imitation_policies.values()), imitation)
    rollout_baselines = {
        name: {"kind": "imitation-policy", "params": {"checkpoint": str(path)}}
        for name, path in imitation_policies.items()
    }
    if a3d is not None:
        rollout_baselines["abstract-3d"] = {"kind": "sb3-policy", "params": {"checkpoint": str(a3d_policy)}}

    eval_config = EvalConfig(
        catalogue=s.catalogue,
        library=str(library_path),
        split="test",
        episodes_per_configuration=s.episodes_per_configuration,
        max_configurations=s.max_test_configurations,
        views=train_config.input_views,
        baselines=rollout_baselines,
    )
    report_dir = out / "report"

    def evaluation() -> dict[str, Any]:
        from vbes.evaluation.online import baseline_digests

        head = report_dir / "rollouts" / "header.json"
        if head.is_file():
            old = json.loads(head.read_text())
            retrained = old.get("baseline_checkpoints") != baseline_digests(eval_config, task)
            if old["config"] != to_dict(eval_config) or retrained:
                why = "retrained baselines" if retrained else "an older config"
                print(f"[reproduce] evaluation: {head.parent} holds rollouts of {why}; running them again")
                shutil.rmtree(head.parent)
        summary = evaluate(
            eval_config,
            report_dir,
            selector=selector_dir / "best.pt",
            train_data=store,
            policies=[*TABLE_POLICIES, *checkpoints, "oracle"],
            workers=workers,
            backend=backend,
            ray_address=ray_address,
            progress=progress,
            checkpoints=checkpoints,
        )
        return {"targets": summary["targets"], "table": str(report_dir / "table.md")}

    eval_inputs = {
        "evaluate": to_dict(eval_config),
        "selector": pipe.records["selector"]["digest"],
        "baselines": pipe.records["baselines"]["digest"],
        "imitation": pipe.records["imitation"]["digest"],
    }
    pipe.stage("evaluation", eval_inputs, [report_dir / "index.html", report_dir / "summary.json"], evaluation)
    summary = json.loads((report_dir / "summary.json").read_text())
    atomic_write_bytes(report_dir / "training.md", training_table(out, task).encode())
    return summary, report_dir


def _read(path: Path) -> dict[str, Any] | None:
    """A training summary, None if that row was not trained in this run."""
    return read_json(path) if path.is_file() else None


def _sb3_parameters(folder: Path) -> tuple[int, int] | None:
    """Parameters of a trained push/grasp policy (``policy.zip``): its actor, and everything
    trained (critics and target networks too); None where it will not load."""
    from vbes.behaviors.push import load_policy

    config = _read(folder / "config.json") or {}
    try:
        policy = load_policy(str(folder / "policy.zip"), config.get("algo", "td3"))
    except ConfigError:
        return None
    actor = sum(p.numel() for p in policy.actor.parameters())
    return actor, sum(p.numel() for p in policy.parameters())


def training_table(out: Path, task: str) -> str:
    """Markdown: every learned row of the table with its parameters, training budget, wall time
    and how it did on its training data (the paper matched parameter counts; a reader needs
    to see what each row cost), read from the run folder's training summaries."""
    from vbes.behaviors.zoo import resolve
    from vbes.evaluation.report import cell

    rows = []

    def selector_row(label: str, folder: Path) -> None:
        run = _read(folder / "summary.json")
        if run is None:
            return
        best = (run.get("best") or {}).get("metrics", {})
        trained = f"{run['trainable']:,} trainable" if run["trainable"] != run["parameters"] else "all trainable"
        auc = best.get("auc")
        metric = f"validation AUC {auc:.3f}" if auc is not None else f"validation loss {best.get('loss/total', 0):.3f}"
        rows.append(
            f"| {label} | {run['parameters']:,} ({trained}) | {run['steps']:,} steps ({run['stopped_by']}) "
            f"| {run['elapsed_s']:.0f} s | {metric} |"
        )

    selector_row("V-BEs (ours)", out / "selector")
    selector_row("V-BEs w/ 2D features", out / "baselines" / "selector-2d")
    selector_row("V-BEs w/o fine-tuning: self-supervised 3D encoder", out / "baselines" / "selector-pretrain")
    selector_row("V-BEs w/o fine-tuning: keys on the frozen encoder", out / "baselines" / "selector-keys")
    if task == "grasp":
        a3d, policy = _read(out / "baselines" / "abstract-3d" / "summary.json"), out / "baselines" / "abstract-3d"
        label = "Abstract 3D (TD3 + HER + demonstrations)"
    else:
        policy = resolve("zoo:push/generalist")
        a3d, label = _read(policy / "summary.json"), "Abstract 3D (the push generalist, zoo)"
    if a3d is not None:
        n = _sb3_parameters(policy)
        seconds = a3d.get("wall_s_this_run") or 0
        wall = f"{seconds:.0f} s (last run)" if seconds else "- (resumed finished: BENCHMARKS.md)"
        rows.append(
            f"| {label} | {f'{n[0]:,} actor ({n[1]:,} with critics and targets)' if n else '-'} "
            f"| {a3d['steps']:,} env steps "
            f"| {wall} | training success {a3d['final_success']:.3f} "
            f"(n={a3d['eval_episodes']}) |"
        )
    for name in IMITATION_RUNS:
        run = _read(out / "baselines" / name / "summary.json")
        if run is None:
            continue
        iterations = len(run["curve"]) - 1
        rows.append(
            f"| {run['label']} | {run['parameters']:,} | BC + {iterations} DAgger iterations, "
            f"{run['experts']} expert scenes | {run['elapsed_s']:.0f} s "
            f"| training success {cell(run['final_success'])}, "
            f"the fit after iteration {run.get('kept_fit', iterations)} |"
        )
    head = [
        f"# {task}: what each learned row cost",
        "",
        "| Row | parameters | budget | wall time | on its training data |",
        "|---|---|---|---|---|",
    ]
    return "\n".join(head + rows) + "\n"
