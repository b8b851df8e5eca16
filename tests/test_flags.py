"""Flags derived from config dataclasses (vbes.commands.flags), and ``vbes train selector`` on them:
the same flag names, the same TrainConfig as the hand-written mapping it replaced, the field's
docstring as help, one-line errors naming the flag."""

import argparse
import json
import subprocess
import sys
from dataclasses import dataclass, field
from typing import Literal

import pytest

from vbes import cli
from vbes.commands.flags import ConfigFlags, Flag, field_docs, plain
from vbes.commands.selector import TRAIN_FLAGS, _train_config, add_commands
from vbes.config import ConfigError, deep_merge, from_dict, read_json, require, to_dict
from vbes.selector.config import LossConfig, ModelConfig, TrainConfig, preset

#: Every option of ``vbes train selector --help`` before its TrainConfig flags were derived.
OLD_OPTIONS = [
    "-h", "--help", "--data", "--preset", "--config", "--val-data", "--out", "--overwrite",
    "--allow-config-change", "--mode", "--features", "--init", "--steps", "--batch-size", "--time-limit",
    "--val-every", "--lr-schedule", "--ema-decay", "--swa-from", "--crop-jitter", "--choice-loss", "--mirror",
    "--turn", "--sample", "--choice-margin", "--seed", "--device", "--no-progress", "--threads",
]  # fmt: skip

#: Options added since the flags were derived, each tested where its feature is (tests/test_distributed.py):
#: the TrainConfig flags --precision and --prefetch and the launcher option --ddp.
ADDED_FLAGS = ["--precision", "--prefetch"]
#: --i-know-this-is-the-test-set: the sealed test split; --sensor-noise: tests/test_sensors.py.
ADDED_OPTIONS = ["--ddp", "--i-know-this-is-the-test-set", "--sensor-noise", *ADDED_FLAGS]

#: The old parser's TrainConfig flags: option -> add_argument keywords (types and choices as they were).
OLD_FLAGS = {
    "--mode": {"choices": ["joint", "pretrain", "keys"]},
    "--features": {"choices": ["grid3d", "crops2d"]},
    "--steps": {"type": int},
    "--batch-size": {"type": int},
    "--time-limit": {"type": float},
    "--val-every": {"type": int},
    "--lr-schedule": {"choices": ["constant", "cosine"]},
    "--ema-decay": {"type": float},
    "--swa-from": {"type": int},
    "--crop-jitter": {"type": float},
    "--choice-loss": {"type": float},
    "--mirror": {"choices": ["off", "on", "auto"]},
    "--turn": {"choices": ["off", "on", "auto"]},
    "--sample": {"choices": ["scenes", "objects"]},
    "--choice-margin": {"type": float},
    "--seed": {"type": int},
    "--device": {},
}


def old_train_config(args):
    """The hand-written mapping of flags to TrainConfig fields that ``train selector`` had (verbatim)."""
    from vbes.selector.config import preset

    base = to_dict(preset(args.preset))
    if args.config:
        base = deep_merge(base, read_json(args.config))
    flags = {
        "steps": args.steps,
        "mode": args.mode,
        "batch_size": args.batch_size,
        "time_limit_min": args.time_limit,
        "lr_schedule": args.lr_schedule,
        "ema_decay": args.ema_decay,
        "swa_from": args.swa_from,
        "crop_jitter": args.crop_jitter,
        "mirror": args.mirror,
        "turn": args.turn,
        "sample": args.sample,
        "choice_margin": args.choice_margin,
        "val_every": args.val_every,
        "seed": args.seed,
        "device": args.device,
    }
    merged = deep_merge(base, {k: v for k, v in flags.items() if v is not None})
    if args.swa_from == 0:
        merged["swa_from"] = None
    if args.choice_loss is not None:
        merged = deep_merge(merged, {"loss": {"choice": args.choice_loss}})
    if getattr(args, "features", None):
        merged = deep_merge(merged, {"model": {"features": args.features}})
    config = from_dict(TrainConfig, merged, "train")
    config.validate()
    return config


def old_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="old")
    parser.add_argument("--data", required=True)
    parser.add_argument("--out")
    parser.add_argument("--preset", choices=["tiny", "small", "paper"], default="small")
    parser.add_argument("--config", default=None)
    for option, kwargs in OLD_FLAGS.items():
        parser.add_argument(option, default=None, **kwargs)
    return parser


def train_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vbes")
    add_commands(parser.add_subparsers(dest="command", required=True))
    return parser


def train_selector_parser() -> argparse.ArgumentParser:
    parser = train_parser()
    train = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices["train"]
    return next(a for a in train._actions if isinstance(a, argparse._SubParsersAction)).choices["selector"]


BASE = ["--data", "sim:grasp-tiny", "--out", "x"]

#: One value per derived flag, each alone (the old parser's meaning of it).
ALONE = [
    ["--mode", "pretrain"],
    ["--mode", "keys"],
    ["--features", "crops2d"],
    ["--steps", "7"],
    ["--batch-size", "3"],
    ["--time-limit", "2.5"],
    ["--val-every", "5"],
    ["--lr-schedule", "cosine"],
    ["--ema-decay", "0.99"],
    ["--swa-from", "0"],
    ["--swa-from", "00"],
    ["--swa-from", "40"],
    ["--crop-jitter", "0.01"],
    ["--choice-loss", "0.5"],
    ["--mirror", "on"],
    ["--turn", "auto"],
    ["--sample", "objects"],
    ["--choice-margin", "0.05"],
    ["--seed", "3"],
    ["--device", "cpu"],
]


def outcome(build, args) -> dict | str:
    """The config as a dict, or the refusal's text."""
    try:
        return to_dict(build(args))
    except ConfigError as err:
        return f"refused: {err}"


def both(argv: list[str]) -> tuple[dict | str, dict | str]:
    """(old, new) TrainConfig of ``train selector ... argv``, as dicts (or the refusal)."""
    old = outcome(old_train_config, old_parser().parse_args([*BASE, *argv]))
    new = outcome(_train_config, train_parser().parse_args(["train", "selector", *BASE, *argv]))
    return old, new


def test_flags_are_the_old_mappings():
    assert sorted(f.option for f in TRAIN_FLAGS.flags) == sorted([*OLD_FLAGS, *ADDED_FLAGS])
    assert {opt for argv in ALONE for opt in argv if opt.startswith("--")} == set(OLD_FLAGS)


@pytest.mark.parametrize("name", ["tiny", "small", "paper"])
def test_flags_build_the_old_config_of_a_preset(name):
    cpu = ["--device", "cpu"] if name == "paper" else []  # paper's cuda is refused without a GPU
    old, new = both(["--preset", name, *cpu])
    assert new == old and new["preset"] == name


@pytest.mark.parametrize("name", ["tiny", "small"])
@pytest.mark.parametrize("argv", ALONE, ids=[" ".join(a) for a in ALONE])
def test_flags_each_alone_build_the_old_config(argv, name):
    old, new = both(["--preset", name, *argv])
    if argv == ["--ema-decay", "0.99"] and name == "small":  # small's swa_from: refused, as before
        assert new == old == "refused: swa_from: expected None with ema_decay set (one average at a time), got 2500"
        return
    assert isinstance(new, dict) and new == old
    assert new != to_dict(preset(name)) or argv in (["--device", "cpu"], ["--swa-from", "0"], ["--swa-from", "00"])


def test_flags_over_a_config_file_build_the_old_config(tmp_path):
    path = tmp_path / "train.json"
    body = {"batch_size": 4, "steps": 9, "swa_from": 100, "loss": {"choice": 0.2, "consistency": 0.0}}
    path.write_text(json.dumps({**body, "model": {"crop_cells": 4}}))
    for argv in (
        [],
        ["--batch-size", "5"],
        ["--choice-loss", "0.3", "--steps", "11"],
        ["--swa-from", "0", "--ema-decay", "0.9"],
        ["--features", "crops2d", "--preset", "tiny"],
    ):
        old, new = both(["--config", str(path), *argv])
        assert new == old, argv
    _, new = both(["--config", str(path), "--batch-size", "5", "--choice-loss", "0.3"])
    assert (new["batch_size"], new["steps"], new["loss"]["choice"], new["model"]["crop_cells"]) == (5, 9, 0.3, 4)
    assert new["loss"]["consistency"] == 0.0 and new["swa_from"] == 100
    path.write_text("[1, 2]")  # the old mapping crashed here (AttributeError in deep_merge)
    with pytest.raises(ConfigError, match=r"train.json: expected a JSON object of TrainConfig fields$"):
        _train_config(train_parser().parse_args(["train", "selector", *BASE, "--config", str(path)]))


def test_flags_help_is_the_field_docstring_then_the_presets_defaults():
    actions = {a.option_strings[0]: a for a in train_selector_parser()._actions}
    for flag in TRAIN_FLAGS.flags:
        holder = {"model": ModelConfig, "loss": LossConfig}.get(flag.field.partition(".")[0], TrainConfig)
        doc = field_docs(holder)[flag.field.rpartition(".")[2]]
        assert str(actions[flag.option].help).startswith(plain(doc) + " ("), flag.option
    docs = field_docs(TrainConfig)
    assert str(actions["--batch-size"].help) == "Scenes per training step. (default: 2)"
    assert (
        str(actions["--steps"].help) == f"{plain(docs['steps'])} (default by preset: tiny 20, small 6000, paper 40000)"
    )
    swa = "(0 stands for None; default by preset: tiny None, small 2500, paper None)"
    assert str(actions["--swa-from"].help) == f"{plain(docs['swa_from'])} {swa}"
    assert str(actions["--choice-loss"].help) == f"{plain(field_docs(LossConfig)['choice'])} (default: 0.0)"
    assert "(vbes.selector.metrics.choose)" in str(actions["--choice-margin"].help)  # the role as plain text
    assert str(actions["--mode"].metavar) == "{joint,pretrain,keys}"
    assert str(actions["--steps"].metavar) == "STEPS"
    text = train_selector_parser().format_help()
    assert "--mirror {off,on,auto}" in text and "Scenes per training step. (default: 2)" in text


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (["--batch-size", "0"], "--batch-size: expected an integer >= 1, got 0"),
        (["--batch-size", "x"], "--batch-size: expected an integer, got 'x'"),
        (["--time-limit", "soon"], "--time-limit: expected a number, got 'soon'"),
        (["--time-limit", "-1"], "--time-limit: expected a positive number of minutes, got -1.0"),
        (["--mode", "both"], "--mode: expected one of joint, pretrain, keys, got 'both'"),
        (["--swa-from", "-2"], "--swa-from: expected a step >= 1, got -2"),
        (["--choice-loss", "-1"], "--choice-loss: expected a weight >= 0, got -1.0"),
        (["--device", "tpu"], "--device: expected cpu or cuda[:N], got 'tpu'"),
        (
            ["--features", "crops2d", "--mode", "keys"],
            "--mode: expected joint for 2D features (there is no 3D network to pretrain or freeze), got 'keys'",
        ),
        # a field the flags did not set (here --config's) keeps its own name
        (["--features", "crops2d", "--preset", "tiny", "--config", "MODE"], "mode: expected joint for 2D features"),
    ],
)
def test_flags_bad_values_are_one_line_naming_the_flag(argv, line, tmp_path):
    mode = tmp_path / "mode.json"
    mode.write_text(json.dumps({"mode": "keys"}))
    argv = [str(mode) if a == "MODE" else a for a in argv]
    with pytest.raises(ConfigError) as err:
        _train_config(train_parser().parse_args(["train", "selector", *BASE, *argv]))
    assert str(err.value).startswith(line) and "\n" not in str(err.value)


@pytest.mark.parametrize("value", ["0", "x"])
def test_flags_bad_batch_size_prints_one_line_and_exits_2(value, tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["train", "selector", "--data", "sim:grasp-tiny", "--out", str(out), "--batch-size", value]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("vbes: error: --batch-size: expected an integer")
    assert not out.exists()


def test_flags_keep_every_old_option_of_train_selector():
    options = [o for a in train_selector_parser()._actions for o in a.option_strings]
    assert [o for o in OLD_OPTIONS if o not in options] == []
    assert sorted(options) == sorted([*OLD_OPTIONS, *ADDED_OPTIONS])  # and no other new ones


def test_flags_parser_loads_no_config_until_needed():
    """Building ``vbes``'s parser and parsing a command line imports neither the config nor torch."""
    code = (
        "import argparse, sys\n"
        "from vbes.commands.selector import add_commands\n"
        "p = argparse.ArgumentParser(prog='vbes')\n"
        "add_commands(p.add_subparsers(dest='command'))\n"
        "p.parse_args(['train', 'selector', '--data', 'x', '--batch-size', '3', '--mode', 'keys'])\n"
        "print(sorted(m for m in ('torch', 'vbes.selector.config') if m in sys.modules))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"


@dataclass
class Inner:
    width: int = 4
    """Cells per side."""
    kind: Literal["a", "b"] = "a"
    """a or b."""


@dataclass
class Toy:
    inner: Inner = field(default_factory=Inner)
    rate: float | None = None
    """Steps per ``second``
    (see :func:`~pkg.mod.fn`)."""
    name: str = "toy"
    undocumented: int = 1

    def validate(self) -> None:
        require(self.inner.width >= 1, "inner.width", "an integer >= 1", self.inner.width)
        require(self.rate is None or self.rate > 0, "rate", "a positive rate", self.rate)


def toy_parser(flags: ConfigFlags) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="toy")
    flags.add_to(parser)
    return parser


def test_flags_helper_on_a_dataclass_of_its_own(tmp_path):
    docs = field_docs(Toy)
    assert docs == {"rate": "Steps per ``second``\n(see :func:`~pkg.mod.fn`)."}  # none for the others
    assert plain(docs["rate"]) == "Steps per second (see pkg.mod.fn)."
    assert field_docs(Inner) == {"width": "Cells per side.", "kind": "a or b."}
    flags = ConfigFlags(Toy, ["inner.width", Flag("inner.kind", name="inner-kind"), Flag("rate", none="0")])
    assert [(f.option, f.dest) for f in flags.flags] == [
        ("--width", "width"),
        ("--inner-kind", "inner_kind"),
        ("--rate", "rate"),
    ]
    parser = toy_parser(flags)
    actions = {a.option_strings[0]: a for a in parser._actions}
    assert str(actions["--width"].help) == "Cells per side. (default: 4)"  # the dataclass's default
    assert str(actions["--inner-kind"].metavar) == "{a,b}"
    config = flags.build(parser.parse_args(["--width", "6", "--inner-kind", "b"]), Toy(rate=2.0))
    assert config == Toy(Inner(6, "b"), rate=2.0)
    assert flags.build(parser.parse_args(["--rate", "0.0"]), Toy(rate=2.0)).rate is None
    path = tmp_path / "toy.json"
    path.write_text(json.dumps({"inner": {"width": 9}, "name": "file"}))
    assert flags.build(parser.parse_args([]), {}, path) == Toy(Inner(9), name="file")
    assert flags.build(parser.parse_args(["--width", "2"]), {}, path) == Toy(Inner(2), name="file")
    with pytest.raises(ConfigError, match=r"^--width: expected an integer >= 1, got 0$"):
        flags.build(parser.parse_args(["--width", "0"]), Toy())
    path.write_text(json.dumps({"inner": {"width": 0}}))
    with pytest.raises(ConfigError, match=r"^inner.width: expected an integer >= 1, got 0$"):
        flags.build(parser.parse_args([]), {}, path)
    path.write_text(json.dumps({"size": 3}))
    with pytest.raises(ConfigError, match=r"^toy.size: unknown option for Toy"):
        flags.build(parser.parse_args([]), {}, path, "toy")
    with pytest.raises(TypeError, match="no docstring"):
        str(toy_parser(ConfigFlags(Toy, ["undocumented"]))._actions[-1].help)
    with pytest.raises(TypeError, match="named twice"):
        ConfigFlags(Toy, ["inner.width", Flag("name", name="width")])
