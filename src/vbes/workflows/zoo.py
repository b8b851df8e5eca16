"""Adding runs to the model zoo and retraining its entries (``vbes library zoo add|retrain``).

Only runs of vbes's own ``vbes library train-push`` enter it, each with what reproduces and
judges it: ``config.json`` (the run's full training config, seed included), ``curve.csv`` and
``summary.json`` from training, ``card.json`` (the retrain command and the success measured on
the run's own training configurations, with its episode count and 95% interval) and
``policy.zip``. Looking entries up is :mod:`vbes.behaviors.zoo`.

``add`` writes to the user's zoo (``$VBES_CACHE_DIR/zoo``, or ``$VBES_ZOO_DIR``) or a folder it
is given, never into the shipped zoo nor anywhere under site-packages: a new shipped entry is
added to a folder and copied into the repository's ``zoo/push/`` by hand (and committed).
"""

from __future__ import annotations

import io
import json
import shutil
import subprocess
import sysconfig
from pathlib import Path
from typing import Any

from vbes.behaviors.zoo import FILES, PREFIX, describe, entries, resolve, shipped_dir, zoo_dir
from vbes.config import ConfigError, from_dict, read_json, to_dict
from vbes.files import atomic_write_bytes
from vbes.stats import Rate


def measure_success(run_dir: Path, seeds: int, workers: int = 2) -> tuple[Rate, dict[str, Any]]:
    """Success of a run's policy on its own training configurations x ``seeds``."""
    from vbes.behaviors.base import BehaviorSpec, LibrarySpec
    from vbes.workflows.library_eval import evaluate_library
    from vbes.workflows.push_training import PushTrainConfig

    config = from_dict(PushTrainConfig, read_json(run_dir / "config.json"), str(run_dir / "config.json"))
    spec = LibrarySpec(
        "zoo-check",
        "push",
        [BehaviorSpec(config.name, "sb3-policy", {"checkpoint": str(run_dir / "policy.zip"), "algo": config.algo})],
    )
    result = evaluate_library(spec, config.catalogue, "train", seeds=seeds, workers=workers, subset=config)
    wins = sum(r[config.name] for r in result.rows)
    return Rate(int(wins), len(result.rows)), to_dict(config)


def success_from_evaluation(success_csv: Path, run_dir: Path) -> tuple[Rate, dict[str, Any], int]:
    """The run's success on its own training configurations, read from a ``vbes library
    evaluate`` success.csv of the training split in which it is a column."""
    import csv

    from vbes.workflows.push_training import PushTrainConfig, in_subset

    config = from_dict(PushTrainConfig, read_json(run_dir / "config.json"), str(run_dir / "config.json"))
    if not Path(success_csv).is_file():
        raise ConfigError(f"{success_csv}: no such evaluation (a success.csv of vbes library evaluate)")
    rows = list(csv.DictReader(io.StringIO(Path(success_csv).read_text())))
    if not rows or config.name not in rows[0]:
        raise ConfigError(f"{success_csv}: has no column {config.name!r} (the run's name)")
    mine = [r for r in rows if in_subset(config, r["category"], r["pose"])]
    seeds = len({int(r["seed"]) // 100_000 for r in mine})
    return Rate(sum(int(r[config.name]) for r in mine), len(mine)), to_dict(config), seeds


def add(
    run_dir: Path,
    name: str | None = None,
    seeds: int = 3,
    workers: int = 2,
    task: str = "push",
    evaluation: Path | None = None,
    zoo: Path | None = None,
) -> Path:
    """Copy a finished training run into the zoo with its card; returns the entry folder. Its
    success is measured now (``seeds`` episodes per configuration of its subset), or read from
    ``evaluation`` (a success.csv of the training split that has the run as a column). The
    entry goes to ``zoo`` if given, else to :func:`~vbes.behaviors.zoo.zoo_dir` (the user's
    zoo); a folder inside the shipped zoo or site-packages is refused."""
    run_dir = Path(run_dir)
    missing = [f for f in FILES if not (run_dir / f).is_file()]
    if missing:
        raise ConfigError(f"{run_dir}: not a finished vbes train-push run (missing {', '.join(missing)})")
    root = writable_zoo(Path(zoo) if zoo is not None else zoo_dir())
    if evaluation is not None:
        rate, config, seeds = success_from_evaluation(Path(evaluation), run_dir)
    else:
        rate, config = measure_success(run_dir, seeds, workers)
    name = name or config["name"]
    dest = root / task / name
    tmp = dest.with_name(dest.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for f in FILES:
        shutil.copy2(run_dir / f, tmp / f)
    card = {
        "name": name,
        "algo": config["algo"],
        "seed": config["seed"],
        "catalogue": config["catalogue"],
        "subset": {k: config[k] for k in ("categories", "poses", "groups")},
        "steps": read_json(run_dir / "summary.json").get("steps"),
        "kept": read_json(run_dir / "summary.json").get("kept", {"policy": "last"}),
        "warm_start": config.get("warm_start"),
        "success_on_training_configurations": {**rate.as_dict(), "seeds": seeds},
        "command": retrain_command(name, task),
        "vbes_commit": _commit(),
    }
    atomic_write_bytes(tmp / "card.json", json.dumps(card, indent=1).encode())
    if dest.exists():
        shutil.rmtree(dest)
    tmp.replace(dest)
    return dest


def writable_zoo(folder: Path) -> Path:
    """``folder`` if ``zoo add`` may write there: not inside the shipped zoo nor site-packages."""
    here = folder.expanduser().resolve()
    shipped = shipped_dir()
    forbidden = [("the shipped zoo", shipped)] if shipped is not None else []
    forbidden += [("site-packages", Path(sysconfig.get_path(k))) for k in ("purelib", "platlib")]
    for what, place in forbidden:
        if here == place.resolve() or place.resolve() in here.parents:
            raise ConfigError(
                f"zoo add: {folder} is inside {what} ({place}); add to the user's zoo ({zoo_dir()}) "
                "or a folder of yours (--zoo), and copy an entry to ship into the repository's zoo/push/"
            )
    return folder


def retrain_command(name: str, task: str = "push") -> str:
    return f"vbes library zoo retrain {name} --out runs/zoo-retrain"


def retrain(name: str, out: str, task: str = "push", zoo: Path | None = None) -> dict[str, Any]:
    """Train a zoo entry's config from scratch into ``out`` (its warm start, if any, must exist);
    the entry is looked up as ``zoo:`` paths are (user's zoo, then shipped), or in ``zoo``."""
    from vbes.workflows.push_training import PushTrainConfig, train_push

    known, where = (_names(Path(zoo) / task), str(zoo)) if zoo is not None else (list(entries(task)), describe())
    if name not in known:
        raise ConfigError(f"zoo: no entry {name!r} (known: {', '.join(known) or 'none'}; searched {where})")
    folder = Path(zoo) / task / name if zoo is not None else resolve(f"{PREFIX}{task}/{name}")
    if not (folder / "config.json").is_file():
        raise ConfigError(f"zoo: entry {name!r} has no config.json ({folder})")
    data = read_json(folder / "config.json")
    data["out"] = out
    if data.get("warm_start"):  # specialists start from the generalist retrained beside them
        data["warm_start"] = str(Path(out) / "generalist" / "checkpoint.zip")
    config = from_dict(PushTrainConfig, data, str(folder / "config.json"))
    if (Path(out) / config.name / "checkpoint.zip").exists():
        raise ConfigError(f"{out}/{config.name}: a run is already there (retrain starts from scratch)")
    return train_push(config)


def _names(root: Path) -> list[str]:
    return sorted(d.name for d in root.iterdir() if (d / "card.json").is_file()) if root.is_dir() else []


def _commit() -> str | None:
    try:
        here = Path(__file__).resolve().parents[1]
        res = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=here)
    except OSError:
        return None
    return res.stdout.strip() or None


#: What a selector run folder must hold to enter the zoo, and the validation figures its card keeps.
SELECTOR_FILES = ("best.pt", "config.json", "summary.json")
SELECTOR_FIGURES = ("scenes", "auc", "selection", "selection_object_interval", "oracle", "trained_single")
SELECTOR_FIGURES += ("trained_single_name", "best_single", "best_single_name", "view_invariance", "refined_iou")


def add_selector(
    run_dir: Path,
    name: str,
    command: str,
    data: str,
    commit: str | None = None,
    zoo: Path | None = None,
) -> Path:
    """Copy a finished ``vbes train selector`` run into the zoo as ``selector/<name>/``
    (``selector.pt`` = its best.pt, config.json, summary.json and card.json: library with its
    digest, the training ``command`` and ``data``, the validation figures best.pt was kept for,
    and the ``commit`` that trained it, default this checkout's); returns the entry folder.
    ``zoo:selector/<name>`` then loads it wherever a checkpoint path is taken."""
    from vbes.selector.checkpoint import VERSION, ZOO_FILE, load_checkpoint

    run_dir = Path(run_dir)
    missing = [f for f in SELECTOR_FILES if not (run_dir / f).is_file()]
    if missing:
        raise ConfigError(f"{run_dir}: not a finished vbes train selector run (missing {', '.join(missing)})")
    if not name or "/" in name or name.startswith("."):
        raise ConfigError(f"--name: expected a folder name for the entry, got {name!r}")
    payload = load_checkpoint(run_dir / "best.pt")
    summary = read_json(run_dir / "summary.json")
    metrics = payload.get("metrics") or summary.get("best", {}).get("metrics", {})
    card = {
        "name": name,
        "kind": "selector",
        "library": payload["library"]["name"],
        "behaviors": len(payload["library"]["behaviors"]),
        "library_digest": payload["library"].get("digest"),
        "checkpoint_format": VERSION,
        "preset": summary.get("preset"),
        "parameters": summary.get("parameters"),
        "steps": summary.get("steps"),
        "data": data,
        "data_use": summary.get("data_use"),
        "command": command,
        "validation": {k: metrics[k] for k in SELECTOR_FIGURES if k in metrics},
        "vbes_commit": commit or _commit(),
    }
    root = writable_zoo(Path(zoo) if zoo is not None else zoo_dir())
    dest = root / "selector" / name
    tmp = dest.with_name(dest.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    shutil.copy2(run_dir / "best.pt", tmp / ZOO_FILE)
    for f in SELECTOR_FILES[1:]:
        shutil.copy2(run_dir / f, tmp / f)
    atomic_write_bytes(tmp / "card.json", json.dumps(card, indent=1).encode())
    if dest.exists():
        shutil.rmtree(dest)
    tmp.replace(dest)
    return dest
