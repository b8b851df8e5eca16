"""The model zoo's lookup: trained push policies, ``<zoo folder>/push/<name>/``; adding and
retraining entries is :mod:`vbes.workflows.zoo`.

Only runs of vbes's own ``vbes library train-push`` enter it (``vbes library zoo add``), each
with what reproduces and judges it: ``config.json`` (the run's full training config, seed
included), ``curve.csv`` and ``summary.json`` from training, ``card.json`` (the retrain
command and the success measured on the run's own training configurations, with its
episode count and 95% interval) and ``policy.zip``. ``vbes library zoo retrain NAME``
trains the same config from scratch. Library specs refer to zoo policies as
``zoo:push/<name>/policy.zip``, so they work wherever vbes is installed.

Where the zoo lives (:func:`folders`, the one lookup every ``zoo:`` path goes through):

* ``$VBES_ZOO_DIR``, if set, is the whole zoo (tests, private zoos): nothing else is searched;
* else the user's zoo, ``$VBES_CACHE_DIR/zoo`` (default ``~/.cache/vbes/zoo``), where
  ``zoo add`` writes, then the shipped zoo: the data package ``vbes-zoo`` (import name
  ``vbes_zoo``; the repository's ``zoo/`` folder, installed by ``scripts/setup.sh``). vbes's
  own wheel carries no models, and nothing here writes into the shipped zoo.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path
from typing import Any

from vbes.config import ConfigError, read_json
from vbes.files import cache_dir

PREFIX = "zoo:"
FILES = ("policy.zip", "config.json", "curve.csv", "summary.json")
#: The shipped zoo's import package, and the distribution that installs it.
DATA_PACKAGE, DATA_DISTRIBUTION = "vbes_zoo", "vbes-zoo"
ENV = "VBES_ZOO_DIR"


def user_dir() -> Path:
    """The user's zoo: ``$VBES_CACHE_DIR/zoo`` (default ``~/.cache/vbes/zoo``)."""
    return cache_dir() / "zoo"


def zoo_dir() -> Path:
    """Where ``zoo add`` writes by default: ``$VBES_ZOO_DIR`` if set, else the user's zoo."""
    return Path(os.environ[ENV]) if os.environ.get(ENV) else user_dir()


def shipped_dir() -> Path | None:
    """The shipped zoo's folder (the installed ``vbes_zoo`` package), None if not installed."""
    try:
        spec = importlib.util.find_spec(DATA_PACKAGE)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations)))


def folders() -> list[Path]:
    """The zoo folders, searched in this order (the first holding an entry wins): only
    ``$VBES_ZOO_DIR`` if set; else the user's zoo, then the shipped one if installed."""
    if os.environ.get(ENV):
        return [Path(os.environ[ENV])]
    shipped = shipped_dir()
    return [user_dir()] + ([shipped] if shipped is not None else [])


def _missing_package() -> str:
    return (
        f"the shipped model zoo is not installed (Python package {DATA_PACKAGE!r}: "
        f"pip install -e ./zoo from the vbes repository, as scripts/setup.sh does)"
    )


def require_shipped(where: str) -> None:
    """A one-line ConfigError (``where: ...``) if the shipped zoo is searched but not installed."""
    if not os.environ.get(ENV) and shipped_dir() is None:
        raise ConfigError(f"{where}: {_missing_package()}")


def resolve(path: str) -> Path:
    """A checkpoint path; ``zoo:<task>/<name>/...`` is the file in the first zoo folder that
    holds entry ``<task>/<name>`` (files of one entry never mix folders). An entry that no
    folder holds resolves into the last folder searched, so the caller's "no such file"
    names a path; a one-line ConfigError if that would be the shipped zoo and it is missing."""
    if not path.startswith(PREFIX):
        return Path(path)
    rel = Path(path[len(PREFIX) :])
    entry = Path(*rel.parts[:2]) if rel.parts else rel
    searched = folders()
    for folder in searched:
        if (folder / entry).exists():
            return folder / rel
    require_shipped(f"{path} (not in the user's zoo, {user_dir()})")
    return searched[-1] / rel


def entries(task: str = "push") -> dict[str, dict[str, Any]]:
    """name -> card of every zoo entry of ``task``, by name, from every folder of
    :func:`folders`: shipped entries and the user's. A user entry shadows a shipped entry of
    the same name (it is the one listed, and the one ``zoo:`` paths resolve to)."""
    found: dict[str, Path] = {}
    for folder in reversed(folders()):  # later folders first, so earlier ones overwrite
        root = folder / task
        if root.is_dir():
            found.update({d.name: d / "card.json" for d in root.iterdir() if (d / "card.json").is_file()})
    return {name: read_json(found[name]) for name in sorted(found)}


def describe() -> str:
    """The folders searched, for messages (and a note if the shipped zoo is missing)."""
    where = ", ".join(str(f) for f in folders())
    if not os.environ.get(ENV) and shipped_dir() is None:
        return f"{where}; {_missing_package()}"
    return where
