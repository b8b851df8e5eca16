"""The real-mesh stage: the table's rows once more on test-only sets of real meshes.

A scale may name real sets (``Scale.real_rows``: the meshes pybullet and robosuite ship,
:mod:`vbes.objects.real_sets`); each is imported on first use (``vbes objects import-real``)
and scored like the test split, every row and rig, into ``report/real-SET/``. These objects are
never trained or tuned on (the sealed test split: docs/evaluation.md).
"""

from __future__ import annotations

from typing import Any

from vbes.pipeline.evaluation import eval_config, eval_inputs, run_evaluation
from vbes.pipeline.stage import Context, Stage


class RealMeshes(Stage):
    """The table on each of the scale's real-mesh sets (none: nothing to do)."""

    name = "real-meshes"

    def __init__(self, ctx: Context):
        super().__init__(ctx)
        scale = ctx.scale
        episodes = scale.real_episodes_per_configuration
        self.rows = {name: eval_config(ctx, f"real-{name}", episodes, None) for name in scale.real_rows}
        self.folders = {name: ctx.report_dir / f"real-{name}" for name in self.rows}
        self.inputs = {name: eval_inputs(ctx, config) for name, config in self.rows.items()}
        self.outputs = [self.folders[name] / "summary.json" for name in self.rows]

    def ensure_imported(self, name: str) -> None:
        """Import real set ``name`` where its catalogue reads it, unless it is there."""
        from vbes.objects.real_sets import import_real_set, real_set_path
        from vbes.sim.settle import SettleCheck

        if (real_set_path(name) / "manifest.json").is_file():
            return
        print(f"[reproduce] real-meshes: importing real set {name} into {real_set_path(name)}")
        report, missing = import_real_set(name, SettleCheck())
        print(f"[reproduce] real-meshes: {name}: {len(report.accepted)} imported, {len(missing)} missing")

    def __call__(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, config in self.rows.items():
            self.ensure_imported(name)
            summary = run_evaluation(self.ctx, config, self.folders[name])
            out[name] = {"targets": summary["targets"], "table": str(self.folders[name] / "table.md")}
        return out
