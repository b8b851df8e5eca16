"""``vbes reproduce --task grasp|push|transport --scale tiny|small|paper``: the whole pipeline.

Runs :data:`STAGES` in order (objects, library, collection, selector, baselines, imitation,
evaluation, real-meshes, report), one module each in :mod:`vbes.pipeline`; a rerun skips the stages whose
records match (:mod:`vbes.pipeline.stage`), and the collection, selector training and rollouts
resume inside a stage after an interruption. The scales are :mod:`vbes.pipeline.scales`.
The names the one reproduce.py held before the stage modules stay importable from here (F401).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vbes.config import ConfigError
from vbes.files import claim_folder, mark_folder
from vbes.pipeline.baselines import AblationRun, Baselines, ablation_runs  # noqa: F401
from vbes.pipeline.collection import Collection
from vbes.pipeline.evaluation import TABLE_POLICIES, Evaluation  # noqa: F401
from vbes.pipeline.imitation import IMITATION_RUNS, Imitation  # noqa: F401
from vbes.pipeline.objects import Library, Objects
from vbes.pipeline.real_meshes import RealMeshes
from vbes.pipeline.report import Report, training_table  # noqa: F401
from vbes.pipeline.scales import SCALES, Scale, scale_of  # noqa: F401
from vbes.pipeline.selector import Selector
from vbes.pipeline.stage import Context, Pipeline, Stage

#: The kind of a run folder (see :func:`vbes.files.claim_folder`).
RUN_KIND = "reproduce run"
#: What a run folder holds.
RUN_ENTRIES = {"stages", "library.json", "data", "selector", "baselines", "report"}

#: The stages in the order they run; each reads the outputs of those before it.
STAGES: tuple[type[Stage], ...] = (
    Objects,
    Library,
    Collection,
    Selector,
    Baselines,
    Imitation,
    Evaluation,
    RealMeshes,
    Report,
)


def is_reproduce_run(path: Path) -> bool:
    """Whether ``path`` is a run folder (made before runs were marked): stages/ and only what runs hold."""
    path = Path(path)
    if not (path / "stages").is_dir():
        return False
    return {p.name for p in path.iterdir() if not p.name.startswith(".")} <= RUN_ENTRIES


def reproduce(
    task: str,
    scale: str,
    out: Path | None = None,
    workers: int | None = None,
    backend: str = "local",
    ray_address: str | None = None,
    progress: bool = True,
    overwrite: bool = False,
    stop_after: str | None = None,
) -> tuple[dict[str, Any] | None, Path]:
    """Run (or resume) the pipeline; the evaluation summary and the run folder. ``out`` must
    be new, empty or a run folder, unless ``overwrite``. ``stop_after``: the name of the last
    stage to run (the summary is then None), so that a long run can be cut into sessions: the
    stage records and the small outputs (checkpoints, reports) carry a later run past the
    stages they match, and a store it lacks is collected again (collection is deterministic)."""
    names = [stage.name for stage in STAGES]
    if stop_after is not None and stop_after not in names:
        raise ConfigError(f"--stop-after: expected one of {', '.join(names)}, got {stop_after!r}")
    settings = scale_of(task, scale)
    # absolute: the stage records hold paths under it, and the same folder named from another
    # directory (or relative vs absolute) must match them
    out = (Path(out) if out is not None else Path("runs/reproduce") / f"{task}-{scale}").resolve()
    claim_folder(out, RUN_KIND, overwrite=overwrite, recognise=is_reproduce_run)
    out.mkdir(parents=True, exist_ok=True)
    mark_folder(out, RUN_KIND)
    ctx = Context(task, settings, out, Pipeline(out), workers, backend, ray_address, progress)
    results = {}
    for stage in STAGES:
        results[stage.name] = ctx.run(stage)
        if stage.name == stop_after:
            return None, ctx.report_dir
    return results[Report.name], ctx.report_dir
