"""``vbes train imitation`` and ``vbes evaluate`` on flags derived from their configs
(vbes.commands.flags): the same options, the same ImitationConfig / EvalConfig as the
hand-written parsers and mappings they replaced (copied here as the reference), the field's
docstring as help, one-line errors naming the flag."""

import argparse
import json
from pathlib import Path

import pytest

from flag_checks import assert_help_is_the_docstring_then_the_default, outcome, subparser
from vbes import cli
from vbes.baselines.imitation import ImitationConfig
from vbes.commands import evaluation
from vbes.commands.baselines import IMITATION_FLAGS
from vbes.commands.evaluation import EVAL_FLAGS
from vbes.config import ConfigError, from_dict, read_json, to_dict
from vbes.evaluation.online import EvalConfig

OLD_IMITATION_OPTIONS = [
    "-h", "--help", "--data", "--inputs", "--selector", "--expert-search", "--views", "--iterations", "--scenes",
    "--epochs", "--seed", "--config", "--out", "--overwrite", "--no-progress",
]  # fmt: skip

OLD_EVALUATE_OPTIONS = [
    "-h", "--help", "--catalogue", "--library", "--task", "--split", "--episodes", "--max-configurations", "--seed",
    "--views", "--rig", "--selector", "--checkpoint", "--baseline", "--train-data", "--policies", "--plugin",
    "--samples", "--threads", "--out", "--overwrite", "--workers", "--backend", "--ray-address", "--no-progress",
]  # fmt: skip


def old_imitation_parser() -> argparse.ArgumentParser:
    """The old ``train imitation`` options (types, choices, defaults as they were; helps left out)."""
    p = argparse.ArgumentParser(prog="vbes train imitation")
    p.add_argument("--data", default=None)
    p.add_argument("--inputs", choices=["image", "grnn"], default=None)
    p.add_argument("--selector", default=None)
    p.add_argument("--expert-search", type=int, default=None)
    p.add_argument("--views", type=int, default=None)
    p.add_argument("--iterations", type=int, default=None)
    p.add_argument("--scenes", type=int, default=None)
    p.add_argument("--epochs", type=int, default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--config", default=None)
    p.add_argument("--out", default="runs/imitation")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    return p


def old_imitation_config(args) -> ImitationConfig:
    """The hand-written mapping of ``_cmd_train_imitation`` (verbatim), then the validate() that
    train_imitation ran first."""
    fields = read_json(Path(args.config)) if args.config else {}
    flags = {
        "data": args.data,
        "inputs": args.inputs,
        "selector": args.selector,
        "views": args.views,
        "expert_search": args.expert_search,
        "dagger_iterations": args.iterations,
        "scenes_per_iteration": args.scenes,
        "epochs": args.epochs,
        "seed": args.seed,
    }
    fields.update({k: v for k, v in flags.items() if v is not None})
    config = from_dict(ImitationConfig, fields, args.config or "imitation")
    config.validate()
    return config


def old_evaluate_parser() -> argparse.ArgumentParser:
    """The old ``evaluate`` options that made the EvalConfig (types, choices, defaults as they were)."""
    ev = argparse.ArgumentParser(prog="vbes evaluate")
    ev.add_argument("--catalogue", default="grasp-small")
    ev.add_argument("--library", default="grasp-30")
    ev.add_argument("--task", choices=["grasp", "push"], default=None)
    ev.add_argument("--split", choices=["test", "train"], default="test")
    ev.add_argument("--episodes", type=int, default=3)
    ev.add_argument("--max-configurations", type=int, default=None)
    ev.add_argument("--seed", type=int, default=1)
    ev.add_argument("--views", type=int, default=3)
    ev.add_argument("--rig", action="append", metavar="NAME=JSON")
    ev.add_argument("--baseline", action="append", metavar="NAME=PATH")
    ev.add_argument("--out", default="runs/evaluate")
    return ev


def old_evaluate_config(args) -> EvalConfig:
    """The hand-written mapping of ``_cmd_evaluate`` (verbatim)."""
    config = EvalConfig(
        catalogue=args.catalogue,
        library=args.library,
        task=args.task,
        split=args.split,
        episodes_per_configuration=args.episodes,
        max_configurations=args.max_configurations,
        seed=args.seed,
        views=args.views,
    )
    rigs = evaluation._rigs(args.rig)
    if rigs is not None:
        config.rigs = rigs
    config.baselines = evaluation._baselines(args.baseline)
    return config


class BuiltError(Exception):
    """Stops the command once it handed its config on."""


@pytest.fixture
def built(monkeypatch, tmp_path):
    """Run ``vbes ARGV`` in tmp_path with train_imitation and evaluate replaced by a recorder: the
    config the command built (or the refusal's one line)."""
    import vbes.baselines.imitation
    import vbes.evaluation.run

    monkeypatch.chdir(tmp_path)
    seen = []

    def record(config, *rest, **kwargs):
        seen.append(config)
        raise BuiltError

    monkeypatch.setattr(vbes.baselines.imitation, "train_imitation", record)
    monkeypatch.setattr(vbes.evaluation.run, "evaluate", record)

    def run(argv: list[str]) -> dict | str:
        try:
            args = cli.build_parser().parse_args(argv)
            args.func(args)
        except ConfigError as err:
            assert "\n" not in str(err)
            return f"refused: {err}"
        except BuiltError:
            return to_dict(seen.pop())
        raise AssertionError("the command did not run")

    return run


# -- train imitation ---------------------------------------------------------------------------

IMITATION_ALONE = [
    ["--inputs", "grnn", "--selector", "runs/selector/best.pt"],
    ["--selector", "runs/selector/best.pt"],
    ["--expert-search", "0"],
    ["--views", "5"],
    ["--iterations", "0"],
    ["--scenes", "7"],
    ["--epochs", "2"],
    ["--seed", "4"],
]


def imitation_both(built, argv: list[str]) -> tuple[dict | str, dict | str]:
    old = outcome(old_imitation_config, old_imitation_parser().parse_args(argv))
    return old, built(["train", "imitation", *argv])


def test_imitation_flags_are_the_old_options():
    parser = subparser("train", "imitation")
    assert [o for a in parser._actions for o in a.option_strings] == OLD_IMITATION_OPTIONS
    assert parser.format_usage() == old_imitation_parser().format_usage()
    used = {o for argv in IMITATION_ALONE for o in argv if o.startswith("--")} | {"--data"}
    assert used == {f.option for f in IMITATION_FLAGS.flags}


def test_imitation_without_flags_is_refused_as_before_and_with_data_builds_the_defaults(built):
    old, new = imitation_both(built, [])
    assert new == old == "refused: imitation.data: expected a scene store (vbes collect), got ''"
    old, new = imitation_both(built, ["--data", "store"])
    assert new == old == to_dict(ImitationConfig(data="store"))


@pytest.mark.parametrize("argv", IMITATION_ALONE, ids=" ".join)
def test_imitation_each_flag_alone_builds_the_old_config(built, argv):
    old, new = imitation_both(built, ["--data", "store", *argv])
    assert isinstance(new, dict) and new == old and new != to_dict(ImitationConfig(data="store"))


def test_imitation_flags_over_a_config_file_build_the_old_config(built, tmp_path):
    path = tmp_path / "imitation.json"
    path.write_text(json.dumps({"data": "store", "epochs": 5, "lr": 3e-4, "inputs": "grnn", "selector": "s.pt"}))
    for argv in ([], ["--epochs", "1"], ["--inputs", "image", "--seed", "3"], ["--data", "other", "--scenes", "2"]):
        old, new = imitation_both(built, ["--config", str(path), *argv])
        assert isinstance(new, dict) and new == old, argv
    _, new = imitation_both(built, ["--config", str(path), "--epochs", "1"])
    assert (new["epochs"], new["lr"], new["inputs"], new["data"]) == (1, 3e-4, "grnn", "store")
    path.write_text("[1]")
    assert built(["train", "imitation", "--config", str(path)]).endswith(
        "imitation.json: expected a JSON object of ImitationConfig fields"
    )


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (["--epochs", "0"], "--epochs: expected an integer >= 1, got 0"),
        (["--epochs", "two"], "--epochs: expected an integer, got 'two'"),
        (["--views", "0"], "--views: expected an integer >= 1, got 0"),
        (["--expert-search", "-1"], "--expert-search: expected an integer >= 0, got -1"),
        (["--iterations", "-1"], "--iterations: expected >= 0, got -1"),
        (["--scenes", "0"], "--scenes: expected an integer >= 1 (or null), got 0"),
        (["--seed", "1.5"], "--seed: expected an integer, got '1.5'"),
        (["--inputs", "depth"], "--inputs: expected one of image, grnn, got 'depth'"),
        (["--inputs", "grnn"], "imitation.selector: expected a checkpoint for grnn, got None"),  # not a flag set
    ],
)
def test_imitation_bad_values_print_one_line_naming_the_flag(argv, line, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["train", "imitation", "--data", "store", "--out", "runs", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"vbes: error: {line}") and err.count("\n") == 1
    assert not (tmp_path / "runs").exists()  # refused before --out is claimed


# -- evaluate ----------------------------------------------------------------------------------

EVALUATE_ALONE = [
    ["--catalogue", "grasp-tiny"],
    ["--library", "push-scripted"],
    ["--task", "push"],
    ["--split", "train"],
    ["--episodes", "1"],
    ["--max-configurations", "2"],
    ["--seed", "0"],
    ["--views", "2"],
    ["--rig", 'far={"distance": 0.9}'],
    ["--rig", "a={}", "--rig", 'b={"distance": 0.7}'],
    ["--baseline", "BASELINE"],
]


def evaluate_both(built, argv: list[str], tmp_path) -> tuple[dict | str, dict | str]:
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps({"kind": "scripted", "params": {"speed": 2}}))
    argv = [f"mine={spec}" if a == "BASELINE" else a for a in argv]
    old = outcome(old_evaluate_config, old_evaluate_parser().parse_args(argv))
    return old, built(["evaluate", *argv])


def test_evaluate_flags_are_the_old_options():
    parser = subparser("evaluate")
    assert [o for a in parser._actions for o in a.option_strings] == OLD_EVALUATE_OPTIONS
    usage = " ".join(parser.format_usage().split())
    # the old usage, but for the transport task added to --task since
    old = " ".join(old_evaluate_parser().format_usage().split()).replace("{grasp,push}", "{grasp,push,transport}")
    assert usage.startswith(old.partition(" [--rig")[0])
    assert "[--task {grasp,push,transport}] [--split {test,train}]" in usage
    derived = {o for argv in EVALUATE_ALONE for o in argv if o.startswith("--")} - {"--rig", "--baseline"}
    assert derived == {f.option for f in EVAL_FLAGS.flags}


def test_evaluate_without_flags_builds_the_old_config(built, tmp_path):
    old, new = evaluate_both(built, [], tmp_path)
    assert new == old == to_dict(EvalConfig())


@pytest.mark.parametrize("argv", EVALUATE_ALONE, ids=" ".join)
def test_evaluate_each_flag_alone_builds_the_old_config(built, argv, tmp_path):
    old, new = evaluate_both(built, argv, tmp_path)
    assert isinstance(new, dict) and new == old and new != to_dict(EvalConfig())


def test_evaluate_flags_together_build_the_old_config(built, tmp_path):
    argv = ["--task", "grasp", "--episodes", "2", "--rig", "r={}", "--baseline", "BASELINE", "--seed", "5"]
    old, new = evaluate_both(built, argv, tmp_path)
    assert isinstance(new, dict) and new == old and new["rigs"] == {"r": {}} and new["seed"] == 5


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (["--episodes", "0"], "--episodes: expected an integer >= 1, got 0"),
        (["--episodes", "many"], "--episodes: expected an integer, got 'many'"),
        (["--views", "0"], "--views: expected an integer >= 1, got 0"),
        (["--seed", "x"], "--seed: expected an integer, got 'x'"),
        (["--max-configurations", "1.5"], "--max-configurations: expected an integer, got '1.5'"),
        (["--split", "all"], "--split: expected one of test, train, got 'all'"),
        (["--task", "fly"], "--task: expected one of grasp, push, transport, got 'fly'"),
    ],
)
def test_evaluate_bad_values_print_one_line_naming_the_flag(argv, line, tmp_path, capsys):
    assert cli.main(["evaluate", "--out", str(tmp_path / "o"), *argv]) == 2
    err = capsys.readouterr().err
    assert err == f"vbes: error: {line}\n"
    assert not (tmp_path / "o").exists()


# -- both --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("flags", "config", "names"),
    [(IMITATION_FLAGS, ImitationConfig, ("train", "imitation")), (EVAL_FLAGS, EvalConfig, ("evaluate",))],
)
def test_help_is_the_field_docstring_then_the_default(flags, config, names):
    assert_help_is_the_docstring_then_the_default(flags, config, names)
