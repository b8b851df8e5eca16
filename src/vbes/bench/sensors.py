"""``vbes bench sensor-noise``: a selector's validation figures when its input views come as a
real RGB-D camera gives them (:mod:`vbes.sim.sensors`), against the same scenes without noise,
measured in the same run.

Each preset validates every scene of the store once, with the views drawn as for the noise-free
row, and the noise drawn from a generator fixed per batch. So the rows differ by the noise alone.
Two selections are reported:

* with the scene's true box, which isolates the features;
* with the box the selector finds itself: the detector's box refined by the depth points, as
  deployed.

Each comes with its difference from the noise-free row and a paired 95% interval from
resampling the objects (:func:`vbes.stats.paired_object_bootstrap`). Given two checkpoints
(e.g. without and with noise augmentation), the second's rows also get their difference from
the first's under the same noise.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vbes.config import ConfigError
from vbes.selector.checkpoint import check_library, load_net
from vbes.selector.validate import validate
from vbes.sim.sensors import PRESETS, sensor_noise
from vbes.stats import paired_object_bootstrap, wilson_interval

#: (metrics key of the per-object wins, label) of the two selections.
SOURCES = (("selection_by_object", "true box"), ("selection_refined_wins_by_object", "found box"))


@dataclass
class NoiseRow:
    checkpoint: str
    preset: str
    metrics: dict[str, Any]

    def wins(self, key: str) -> dict[str, int]:
        per = self.metrics.get(key) or {}
        return {k: (round(v["selection"] * v["scenes"]) if isinstance(v, dict) else int(v)) for k, v in per.items()}


def run_presets(checkpoint: str, data_spec: str, split: str, presets: list[str], scenes: int | None) -> list[NoiseRow]:
    """Validate ``checkpoint`` on the ``split`` scenes of ``data_spec`` under each preset."""
    from vbes.selector.batches import Concat, open_data

    path = Path(checkpoint)
    net, config, payload = load_net(path)
    data = open_data(data_spec, config.views_per_scene, config.val_fraction, config.seed, False, test_set=True)
    check_library(payload, data.behaviors, data.library, path, data.digest)
    source = {"val": data.val, "all": Concat([data.train, data.val])}[split]
    rows = []
    for name in presets:
        metrics = validate(net, source, config, scenes, sensor_noise=sensor_noise(name))
        rows.append(NoiseRow(checkpoint, name, metrics))
    return rows


def _paired(a: NoiseRow, b: NoiseRow, key: str) -> tuple[float, float, float] | None:
    """a - b on the objects both scored, with its paired object interval."""
    wa, wb = a.wins(key), b.wins(key)
    counts = {k: v["scenes"] for k, v in (a.metrics.get("selection_by_object") or {}).items()}
    objects = [k for k in wa if k in wb and k in counts]
    if len(objects) < 2:
        return None
    return paired_object_bootstrap([wa[k] for k in objects], [wb[k] for k in objects], [counts[k] for k in objects])


def _cell(row: NoiseRow, key: str) -> str:
    wins, n = sum(row.wins(key).values()), sum(v["scenes"] for v in row.metrics["selection_by_object"].values())
    lo, hi = wilson_interval(wins, n)
    return f"{wins / n:.3f} [{lo:.3f}, {hi:.3f}]"


def _diff(d: tuple[float, float, float] | None) -> str:
    return "-" if d is None else f"{d[0]:+.3f} [{d[1]:+.3f}, {d[2]:+.3f}]"


def table(rows_by_checkpoint: list[list[NoiseRow]]) -> str:
    """The markdown table: per checkpoint and preset, both selections, their change from the
    checkpoint's noise-free row, and (second checkpoint on) the change from the first's."""
    head = "| selector | views | selection, true box | vs no noise | selection, found box | vs no noise |"
    extra = " vs first selector (found box) |" if len(rows_by_checkpoint) > 1 else ""
    lines = [head + extra + " found-box IoU | view invariance | AUC |"]
    lines.append("|" + "---|" * (lines[0].count("|") - 1))
    first = {r.preset: r for r in rows_by_checkpoint[0]}
    for rows in rows_by_checkpoint:
        clean = next((r for r in rows if r.preset == "none"), None)
        for r in rows:
            name = r.checkpoint if r.checkpoint.startswith("zoo:") else Path(r.checkpoint).parent.name
            cells = [name or r.checkpoint, r.preset]
            for key, _ in SOURCES:
                cells += [_cell(r, key), _diff(_paired(r, clean, key)) if clean is not None and r is not clean else "-"]
            if extra:
                base = first.get(r.preset)
                cells.append(
                    "-" if rows is rows_by_checkpoint[0] or base is None else _diff(_paired(r, base, SOURCES[1][0]))
                )
            m = r.metrics
            cells += [
                f"{m.get('refined_iou', float('nan')):.3f}",
                f"{m.get('view_invariance') or float('nan'):.3f}",
                f"{m['auc']:.3f}",
            ]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def presets_of(text: str) -> list[str]:
    names = [p for p in text.split(",") if p]
    unknown = [p for p in names if p not in PRESETS]
    if unknown or not names:
        raise ConfigError(f"--presets: expected names from {', '.join(PRESETS)}, got {text!r}")
    return names if "none" in names else ["none", *names]
