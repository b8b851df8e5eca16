"""Would turned training scenes help if they taught only the top grasps? ``--turn on`` labels a
turned scene with each behavior's turned image, but the simulator is not turn-symmetric for
side grasps (BENCHMARKS.md, "quarter-turn augmentation"), and turning lost plates. This runs
``vbes train selector`` with ``--turn on`` changed two ways: a turned scene keeps the labels
of top grasps only (side grasps masked there), and half the scenes are turned (not 3/4).
An experiment, not an option: the training code is patched here, not changed.

    python scripts/analysis/turn_top_labels.py train selector --turn on ARGS...
"""

import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

import vbes.selector.train as train
from vbes.behaviors.base import LibrarySpec
from vbes.cli import main

_turn_sources = train.turn_sources
_turn_item = train.turn_item
_rng = np.random.default_rng(12345)


def top_only(spec: LibrarySpec, quarter_turns: int, where: str = "library") -> list[int]:
    """The turned labels' sources, -1 (masked) for every behavior but the top grasps."""
    sources = _turn_sources(spec, quarter_turns, where)
    return [s if b.name.startswith("top") else -1 for b, s in zip(spec.behaviors, sources, strict=True)]


def half_turned(item: dict[str, Any], quarter_turns: int, sources: Sequence[int]) -> dict[str, Any]:
    """Training turns 3/4 of the scenes (1-3 quarter turns); a third of those stay as they are."""
    return item if _rng.random() < 1 / 3 else _turn_item(item, quarter_turns, sources)


if __name__ == "__main__":
    train.turn_sources = top_only
    train.turn_item = half_turned
    sys.exit(main(sys.argv[1:]))
