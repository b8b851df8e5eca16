"""The model zoo's lookup: trained push policies shipped with vbes (``src/vbes/zoo/push/<name>/``);
adding and retraining entries is :mod:`vbes.workflows.zoo`.

Only runs of vbes's own ``vbes library train-push`` enter it (``vbes library zoo add``), each
with what reproduces and judges it: ``config.json`` (the run's full training config, seed
included), ``curve.csv`` and ``summary.json`` from training, ``card.json`` (the retrain
command and the success measured on the run's own training configurations, with its
episode count and 95% interval) and ``policy.zip``. ``vbes library zoo retrain NAME``
trains the same config from scratch. Library specs refer to zoo policies as
``zoo:push/<name>/policy.zip``, so they work wherever vbes is installed.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from vbes.config import read_json

SHIPPED = Path(__file__).resolve().parents[1] / "zoo"


def zoo_dir() -> Path:
    """The zoo folder: ``$VBES_ZOO_DIR`` if set (tests, private zoos), else the shipped one."""
    return Path(os.environ.get("VBES_ZOO_DIR") or SHIPPED)


PREFIX = "zoo:"
FILES = ("policy.zip", "config.json", "curve.csv", "summary.json")


def resolve(path: str) -> Path:
    """A checkpoint path, with ``zoo:`` meaning the shipped zoo folder."""
    return zoo_dir() / path[len(PREFIX) :] if path.startswith(PREFIX) else Path(path)


def entries(task: str = "push") -> dict[str, dict[str, Any]]:
    """name -> card of every zoo entry of ``task``."""
    root = zoo_dir() / task
    if not root.is_dir():
        return {}
    return {d.name: read_json(d / "card.json") for d in sorted(root.iterdir()) if (d / "card.json").is_file()}
