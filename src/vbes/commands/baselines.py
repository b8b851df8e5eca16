"""``vbes train imitation``: Table 1's BC + DAgger baselines."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from vbes.commands.flags import ConfigFlags, Flag
from vbes.commands.guards import claim_out, clear_out
from vbes.config import to_dict
from vbes.files import mark_folder

#: The kind of output ``vbes train imitation --out`` holds (:func:`vbes.files.mark_folder`).
RUN_KIND = "imitation run"

#: The ImitationConfig fields ``vbes train imitation`` sets by flag (:mod:`vbes.commands.flags`).
IMITATION_FLAGS = ConfigFlags(
    "vbes.baselines.imitation:ImitationConfig",
    ["data", "inputs", "selector", "expert_search", "views", Flag("dagger_iterations", name="iterations")]
    + [Flag("scenes_per_iteration", name="scenes"), "epochs", "seed"],
)


def _is_imitation_run(path: Path) -> bool:
    """Whether a folder holds an imitation run (made before folders were marked, too)."""
    return any((path / name).is_file() for name in ("state.pt", "policy.pt", "experts.json"))


def _cmd_train_imitation(args: argparse.Namespace) -> int:
    from vbes.baselines.imitation import train_imitation

    config = IMITATION_FLAGS.build(args, {}, args.config, "imitation")
    out = claim_out(Path(args.out), RUN_KIND, args.overwrite, _is_imitation_run, [config.data, config.selector])
    if args.overwrite:
        clear_out(out)
    out.mkdir(parents=True, exist_ok=True)
    mark_folder(out, RUN_KIND)
    summary = train_imitation(config, out, progress=not args.no_progress)
    from vbes.evaluation.report import cell

    print(
        f"{summary['label']}: {summary['parameters']:,} parameters, {summary['elapsed_s']:.0f} s; kept the fit after "
        f"iteration {summary['kept_fit']}: on its training scenes {cell(summary['final_success'])}"
    )
    for row in summary["curve"]:
        print(
            f"  iteration {row['iteration']} ({row['rollouts']} rollouts): success {row['success']:.3f} "
            f"(n={row['episodes']}), {row['samples']} samples, loss {row['loss']:.4f}"
        )
    print(f"policy: {Path(args.out) / 'policy.pt'}; curve: {Path(args.out) / 'curve.csv'}")
    print(json.dumps(to_dict(config)))
    return 0


def add_train_imitation(train_sub: Any) -> argparse.ArgumentParser:
    """``imitation`` under the ``train`` subcommand group."""
    p = train_sub.add_parser(
        "imitation",
        help="train (or resume) a BC + DAgger baseline: Abstract 3D + Image or Contextual 3D",
        description="Behavior cloning from the library's successful behaviors on the training scenes of a store, "
        "then DAgger: the learner rolls out, the scene's expert labels every visited state (by its feedback form), "
        "and the policy is retrained on everything; policy.pt is the best fit on the training scenes. Writes "
        "policy.pt, curve.csv (learner success per iteration), experts.json, state.pt "
        "(resumable) and summary.json under --out; evaluate it with vbes evaluate --baseline NAME=policy.pt.",
    )
    IMITATION_FLAGS.add_to(p)
    p.add_argument("--config", default=None, help="JSON file of ImitationConfig fields (flags override it)")
    p.add_argument(
        "--out", default="runs/imitation", help="run folder: new, empty or an imitation run (default: runs/imitation)"
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace what --out holds (another run, other files) with a new run; never an input of this run",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd_train_imitation)
    return p
