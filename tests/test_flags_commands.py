"""``vbes library train-push`` and ``vbes collect`` on flags derived from their configs
(vbes.commands.flags): the same options, the same PushTrainConfig / CollectConfig as the
hand-written mappings they replaced (copied here as the reference), the field's docstring as help,
one-line errors naming the flag; and the helper's ``nargs``, ``choices`` and ``into``."""

import argparse
import json
import subprocess
import sys
from dataclasses import dataclass

import pytest

from flag_checks import assert_help_is_the_docstring_then_the_default, outcome, subparser
from vbes import cli
from vbes.commands.data import COLLECT_FLAGS
from vbes.commands.flags import ConfigFlags, Flag
from vbes.commands.library import TRAIN_PUSH_FLAGS
from vbes.config import ConfigError, deep_merge, from_dict, read_json, to_dict
from vbes.data.plan import CollectConfig
from vbes.workflows.push_training import PushTrainConfig

#: Every option of ``vbes library train-push --help`` before its flags were derived, in order.
OLD_TRAIN_PUSH_OPTIONS = [
    "-h", "--help", "--config", "--name", "--catalogue", "--categories", "--poses", "--task", "--algo",
    "--total-steps", "--n-envs", "--gradient-steps", "--demonstrations", "--warm-start", "--bc-alpha",
    "--features", "--eval-every", "--checkpoint-every", "--seed", "--out", "--overwrite",
]  # fmt: skip

#: Every option of ``vbes collect --help`` before its flags were derived, in order.
OLD_COLLECT_OPTIONS = [
    "-h", "--help", "--out", "--catalogue", "--library", "--task", "--split", "--behaviors-per-scene",
    "--all-behaviors", "--scenes-per-configuration", "--trials-per-behavior", "--max-configurations",
    "--env-config", "--seed", "--workers", "--backend", "--ray-address", "--no-progress",
]  # fmt: skip


def old_train_push_parser() -> argparse.ArgumentParser:
    """The old ``train-push`` options (types, choices, nargs, defaults as they were; helps left out)."""
    tp = argparse.ArgumentParser(prog="vbes library train-push")
    tp.add_argument("--config", default=None)
    tp.add_argument("--name", default=None)
    tp.add_argument("--catalogue", default=None)
    tp.add_argument("--categories", nargs="+", default=None)
    tp.add_argument("--poses", nargs="+", default=None, choices=["upright", "side"])
    tp.add_argument("--task", choices=["push", "grasp"], default=None)
    tp.add_argument("--algo", choices=["ddpg", "td3", "sac", "tqc"], default=None)
    tp.add_argument("--total-steps", dest="total_steps", type=int, default=None)
    tp.add_argument("--n-envs", dest="n_envs", type=int, default=None)
    tp.add_argument("--gradient-steps", dest="gradient_steps", type=int, default=None)
    tp.add_argument("--demonstrations", type=int, default=None)
    tp.add_argument("--warm-start", dest="warm_start", default=None)
    tp.add_argument("--bc-alpha", dest="bc_alpha", type=float, default=None)
    tp.add_argument("--features", choices=["goal", "flat"], default=None)
    tp.add_argument("--eval-every", dest="eval_every", type=int, default=None)
    tp.add_argument("--checkpoint-every", dest="checkpoint_every", type=int, default=None)
    tp.add_argument("--seed", type=int, default=None)
    tp.add_argument("--out", default=None)
    tp.add_argument("--overwrite", action="store_true")
    return tp


def old_train_push_config(args) -> PushTrainConfig:
    """The hand-written mapping of ``_cmd_library_train_push`` (verbatim, less the --out claim)."""
    base = to_dict(PushTrainConfig())
    if args.config:
        base = deep_merge(base, read_json(args.config))
    cli = {k: v for k, v in vars(args).items() if k in base and v is not None}
    for key in ("categories", "poses"):
        if key in cli:
            cli[key] = list(cli[key])
    config = from_dict(PushTrainConfig, deep_merge(base, cli), "train")
    config.validate()
    return config


def old_collect_parser() -> argparse.ArgumentParser:
    """The old ``collect`` options (types, choices, defaults, the exclusive pair as they were)."""
    col = argparse.ArgumentParser(prog="vbes collect")
    col.add_argument("--out", required=True)
    col.add_argument("--catalogue", default="grasp-small")
    col.add_argument("--library", default="grasp-30")
    col.add_argument("--task", choices=["grasp", "push"], default=None)
    col.add_argument("--split", choices=["train", "test", "all"], default="train")
    k = col.add_mutually_exclusive_group()
    k.add_argument("--behaviors-per-scene", type=int, default=5)
    k.add_argument("--all-behaviors", action="store_true")
    col.add_argument("--scenes-per-configuration", type=int, default=1)
    col.add_argument("--trials-per-behavior", type=int, default=1)
    col.add_argument("--max-configurations", type=int, default=None)
    col.add_argument("--env-config", default=None)
    col.add_argument("--seed", type=int, default=0)
    col.add_argument("--workers", type=int, default=None)
    col.add_argument("--backend", choices=["local", "ray"], default="local")
    col.add_argument("--ray-address", default=None)
    col.add_argument("--no-progress", action="store_true")
    return col


def old_collect_config(args) -> CollectConfig:
    """The hand-written mapping of ``_cmd_collect`` (verbatim)."""
    env = read_json(args.env_config) if args.env_config else {}
    if not isinstance(env, dict):
        raise ConfigError(f"{args.env_config}: expected a JSON object of EnvConfig fields")
    return CollectConfig(
        catalogue=args.catalogue,
        library=args.library,
        task=args.task,
        split=args.split,
        behaviors_per_scene=None if args.all_behaviors else args.behaviors_per_scene,
        scenes_per_configuration=args.scenes_per_configuration,
        trials_per_behavior=args.trials_per_behavior,
        max_configurations=args.max_configurations,
        seed=args.seed,
        env=env,
    )


@pytest.fixture
def built(monkeypatch, tmp_path):
    """Run ``vbes ARGV`` in tmp_path with train_push and collect replaced by recorders: the config the
    command built (or the refusal's one line)."""
    import vbes.data.collect
    import vbes.workflows.push_training

    monkeypatch.chdir(tmp_path)
    seen = []

    def fake_collect(config, out, *rest, **kwargs):
        seen.append(config)
        return argparse.Namespace(committed_before=0, new_scenes=0, repaired=[], scenes=0, trials=0)

    monkeypatch.setattr(vbes.workflows.push_training, "train_push", lambda config: seen.append(config) or {})
    monkeypatch.setattr(vbes.data.collect, "collect", fake_collect)

    def run(argv: list[str]) -> dict | str:
        try:
            args = cli.build_parser().parse_args(argv)
            assert args.func(args) == 0
        except ConfigError as err:
            assert "\n" not in str(err)
            return f"refused: {err}"
        return to_dict(seen.pop())

    return run


# -- train-push -------------------------------------------------------------------------------

#: One value per derived flag, each alone (the old parser's meaning of it).
PUSH_ALONE = [
    ["--name", "bottle-side"],
    ["--catalogue", "push-tiny"],
    ["--categories", "bottle"],
    ["--categories", "bottle", "mug"],
    ["--poses", "side"],
    ["--poses", "upright", "side"],
    ["--task", "grasp"],
    ["--algo", "ddpg"],
    ["--total-steps", "1000"],
    ["--n-envs", "2"],
    ["--gradient-steps", "1"],
    ["--demonstrations", "0"],
    ["--warm-start", "zoo/generalist/policy.zip"],
    ["--bc-alpha", "0"],
    ["--bc-alpha", "1.5"],
    ["--features", "flat"],
    ["--eval-every", "500"],
    ["--checkpoint-every", "700"],
    ["--seed", "4"],
    ["--out", "elsewhere"],
]


def push_both(built, argv: list[str]) -> tuple[dict | str, dict | str]:
    old = outcome(old_train_push_config, old_train_push_parser().parse_args(argv))
    return old, built(["library", "train-push", *argv])


def test_train_push_flags_are_the_old_options():
    parser = subparser("library", "train-push")
    assert [o for a in parser._actions for o in a.option_strings] == OLD_TRAIN_PUSH_OPTIONS
    assert parser.format_usage() == old_train_push_parser().format_usage()  # metavars and nargs too
    assert {o for argv in PUSH_ALONE for o in argv if o.startswith("--")} == {f.option for f in TRAIN_PUSH_FLAGS.flags}


def test_train_push_without_flags_builds_the_defaults(built):
    old, new = push_both(built, [])
    assert new == old == to_dict(PushTrainConfig())


@pytest.mark.parametrize("argv", PUSH_ALONE, ids=" ".join)
def test_train_push_each_flag_alone_builds_the_old_config(built, argv):
    old, new = push_both(built, argv)
    assert isinstance(new, dict) and new == old and new != to_dict(PushTrainConfig())


def test_train_push_flags_over_a_config_file_build_the_old_config(built, tmp_path):
    path = tmp_path / "push.json"
    body = {"total_steps": 1000, "categories": ["bottle"], "poses": ["side"], "learning_rate": 3e-4, "out": "o"}
    path.write_text(json.dumps(body))
    for argv in (
        [],
        ["--total-steps", "5"],
        ["--categories", "mug", "can", "--poses", "upright"],
        ["--algo", "sac", "--bc-alpha", "0", "--name", "s"],
        ["--out", "p", "--seed", "2"],
    ):
        old, new = push_both(built, ["--config", str(path), *argv])
        assert isinstance(new, dict) and new == old, argv
    _, new = push_both(built, ["--config", str(path), "--total-steps", "5"])
    assert (new["total_steps"], new["categories"], new["learning_rate"], new["out"]) == (5, ["bottle"], 3e-4, "o")
    path.write_text("[1]")
    assert built(["library", "train-push", "--config", str(path)]).endswith(
        "push.json: expected a JSON object of PushTrainConfig fields"
    )


def test_train_push_refusal_of_a_field_no_flag_set_is_the_old_one(built):
    old, new = push_both(built, ["--algo", "sac"])  # bc_alpha's default: refused with sac, as before
    assert (
        new
        == old
        == "refused: train.bc_alpha: expected 0 with sac/tqc (the BC term is implemented for ddpg/td3), got 2.5"
    )


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (["--total-steps", "0"], "--total-steps: expected > 0, got 0"),
        (["--total-steps", "1e5"], "--total-steps: expected an integer, got '1e5'"),
        (["--n-envs", "0"], "--n-envs: expected >= 1, got 0"),
        (["--bc-alpha", "much"], "--bc-alpha: expected a number, got 'much'"),
        (["--bc-alpha", "-1"], "--bc-alpha: expected >= 0, got -1.0"),
        (["--algo", "tqc", "--bc-alpha", "1"], "--bc-alpha: expected 0 with sac/tqc"),
        (["--poses", "upright", "front"], "--poses: expected one of upright, side, got 'front'"),
        (["--task", "throw"], "--task: expected one of push, grasp, got 'throw'"),
        (["--features", "raw"], "--features: expected one of goal, flat, got 'raw'"),
    ],
)
def test_train_push_bad_values_print_one_line_naming_the_flag(argv, line, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["library", "train-push", "--out", "runs", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"vbes: error: {line}") and err.count("\n") == 1
    assert not (tmp_path / "runs").exists()  # refused before --out is claimed


# -- collect ----------------------------------------------------------------------------------

#: One value per derived flag, each alone, and the two hand-written ones.
COLLECT_ALONE = [
    ["--catalogue", "grasp-tiny"],
    ["--library", "push-scripted"],
    ["--task", "push"],
    ["--split", "test"],
    ["--split", "all"],
    ["--behaviors-per-scene", "3"],
    ["--all-behaviors"],
    ["--scenes-per-configuration", "2"],
    ["--trials-per-behavior", "3"],
    ["--max-configurations", "4"],
    ["--seed", "9"],
    ["--env-config", "ENV"],
]


def collect_both(built, argv: list[str], tmp_path) -> tuple[dict | str, dict | str]:
    env = tmp_path / "env.json"
    if not env.exists():
        env.write_text(json.dumps({"cameras": 4, "rig": {"radius": 0.8}}))
    argv = ["--out", str(tmp_path / "store"), *(str(env) if a == "ENV" else a for a in argv)]
    old = outcome(old_collect_config, old_collect_parser().parse_args(argv))
    return old, built(["collect", *argv])


#: Options added since: the live active collection's (tests/test_active.py).
ADDED_COLLECT_OPTIONS = ["--active", "--encoder", "--budget", "--rounds", "--trials-per-scene"]


def test_collect_flags_are_the_old_options():
    parser = subparser("collect")
    options = [o for a in parser._actions for o in a.option_strings]
    assert sorted(options) == sorted(OLD_COLLECT_OPTIONS + ADDED_COLLECT_OPTIONS)
    usage = " ".join(parser.format_usage().split())
    assert "[--behaviors-per-scene BEHAVIORS_PER_SCENE | --all-behaviors]" in usage
    assert "[--task {grasp,push,transport}] [--split {train,test,all}]" in usage
    assert {o for argv in COLLECT_ALONE for o in argv if o.startswith("--")} - {"--all-behaviors", "--env-config"} == {
        f.option for f in COLLECT_FLAGS.flags
    }


def test_collect_without_flags_builds_the_old_config(built, tmp_path):
    old, new = collect_both(built, [], tmp_path)
    assert new == old == to_dict(CollectConfig())


@pytest.mark.parametrize("argv", COLLECT_ALONE, ids=" ".join)
def test_collect_each_flag_alone_builds_the_old_config(built, argv, tmp_path):
    old, new = collect_both(built, argv, tmp_path)
    assert isinstance(new, dict) and new == old and new != to_dict(CollectConfig())


def test_collect_flags_together_build_the_old_config(built, tmp_path):
    argv = ["--all-behaviors", "--env-config", "ENV", "--seed", "2", "--split", "all", "--task", "grasp"]
    old, new = collect_both(built, argv, tmp_path)
    assert isinstance(new, dict) and new == old
    assert new["behaviors_per_scene"] is None and new["env"] == {"cameras": 4, "rig": {"radius": 0.8}}


def test_collect_behaviors_per_scene_and_all_behaviors_exclude_each_other(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["collect", "--out", str(tmp_path / "s"), "--behaviors-per-scene", "3", "--all-behaviors"])
    assert exit_.value.code == 2
    assert "argument --all-behaviors: not allowed with argument --behaviors-per-scene" in capsys.readouterr().err


def test_collect_env_config_not_an_object_is_refused_as_before(built, tmp_path):
    (tmp_path / "env.json").write_text("[1, 2]")
    old, new = collect_both(built, ["--env-config", "ENV"], tmp_path)
    assert new == old == f"refused: {tmp_path / 'env.json'}: expected a JSON object of EnvConfig fields"


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (["--behaviors-per-scene", "0"], "--behaviors-per-scene: expected an integer >= 1 (or all), got 0"),
        (["--behaviors-per-scene", "all"], "--behaviors-per-scene: expected an integer, got 'all'"),
        (["--seed", "-1"], "--seed: expected a seed >= 0, got -1"),
        (["--max-configurations", "0"], "--max-configurations: expected an integer >= 1, got 0"),
        (["--trials-per-behavior", "one"], "--trials-per-behavior: expected an integer, got 'one'"),
        (["--split", "val"], "--split: expected one of train, test, all, got 'val'"),
        (["--task", "fly"], "--task: expected one of grasp, push, transport, got 'fly'"),
    ],
)
def test_collect_bad_values_print_one_line_naming_the_flag(argv, line, tmp_path, capsys):
    assert cli.main(["collect", "--out", str(tmp_path / "store"), *argv]) == 2
    err = capsys.readouterr().err
    assert err == f"vbes: error: {line}\n"
    assert not (tmp_path / "store").exists()


# -- both -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("flags", "config", "names"),
    [(TRAIN_PUSH_FLAGS, PushTrainConfig, ("library", "train-push")), (COLLECT_FLAGS, CollectConfig, ("collect",))],
)
def test_help_is_the_field_docstring_then_the_default(flags, config, names):
    assert_help_is_the_docstring_then_the_default(flags, config, names)


def test_help_pages_read_as_before():
    push = " ".join(subparser("library", "train-push").format_help().split())
    assert "--poses {upright,side} [{upright,side} ...] Only these initial poses (upright, side; empty: all)." in push
    assert "--out OUT Runs folder: the run is written to out/<name>/. (default: runs/push)" in push
    collect = " ".join(subparser("collect").format_help().split())
    task = "--task {grasp,push,transport} The task env, grasp, push or transport (None: the library's task)."
    assert f"{task} (default: None)" in collect


def test_parsing_loads_no_config_until_needed():
    code = (
        "import sys\n"
        "from vbes.cli import build_parser\n"
        "p = build_parser()\n"
        "p.parse_args(['library', 'train-push', '--poses', 'side', '--total-steps', '3'])\n"
        "p.parse_args(['collect', '--out', 'x', '--seed', '3', '--all-behaviors'])\n"
        "print(sorted(m for m in ('torch', 'vbes.workflows.push_training') if m in sys.modules))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"


# -- the helper's nargs, choices and into ------------------------------------------------------


@dataclass
class Toy:
    sizes: tuple[int, ...] = ()
    """Sizes, in order."""
    mode: str = "a"
    """a or b."""
    count: int | None = 1
    """How many (None: all)."""

    def validate(self) -> None:
        pass


def test_helper_nargs_choices_and_into():
    flags = ConfigFlags(Toy, [Flag("sizes", nargs="+"), Flag("mode", choices=("a", "b")), "count"])
    parser = argparse.ArgumentParser(prog="toy")
    group = parser.add_mutually_exclusive_group()
    flags.add_to(parser, into={"count": group})
    group.add_argument("--all", action="store_true")
    assert flags.build(parser.parse_args(["--sizes", "3", "04", "--mode", "b"]), {}) == Toy((3, 4), "b")
    assert flags.build(parser.parse_args([]), {"count": None}) == Toy(count=None)
    assert str({a.dest: a for a in parser._actions}["mode"].metavar) == "{a,b}"
    assert "[--sizes SIZES [SIZES ...]] [--mode {a,b}] [--count COUNT | --all]" in " ".join(
        parser.format_usage().split()
    )
    with pytest.raises(SystemExit):
        parser.parse_args(["--count", "2", "--all"])
    with pytest.raises(ConfigError, match=r"^--mode: expected one of a, b, got 'c'$"):
        flags.build(parser.parse_args(["--mode", "c"]), {})
    with pytest.raises(ConfigError, match=r"^--sizes: expected an integer, got 'x'$"):
        flags.build(parser.parse_args(["--sizes", "1", "x"]), {})
    wrong = ConfigFlags(Toy, [Flag("mode", nargs="+")])
    parser = argparse.ArgumentParser(prog="toy")
    wrong.add_to(parser)
    with pytest.raises(TypeError, match="not a tuple"):
        wrong.build(parser.parse_args(["--mode", "a"]), {})
