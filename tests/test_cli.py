import json

import pytest

from vbes import cli


def test_help_lists_the_subcommands(capsys):
    with pytest.raises(SystemExit) as err:
        cli.main(["--help"])
    assert err.value.code == 0
    out = capsys.readouterr().out
    assert "demo" in out and "bench" in out


def test_bad_choice_exits_2(capsys):
    with pytest.raises(SystemExit) as err:
        cli.main(["bench", "sim", "--task", "juggle"])
    assert err.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_config_errors_print_one_line_and_exit_2(monkeypatch, capsys):
    from vbes.config import ConfigError

    def broken(args):
        raise ConfigError("cameras.width: expected an image size in 1..1024, got -5")

    parser = cli.build_parser()
    args = parser.parse_args(["demo"])
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    monkeypatch.setattr(args, "func", broken)
    monkeypatch.setattr(parser, "parse_args", lambda argv=None: args)
    assert cli.main(["demo"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "vbes: error: cameras.width: expected an image size in 1..1024, got -5"


def test_scenes_writes_views_video_and_summary(tmp_path, capsys):
    assert cli.main(["scenes", "--out", str(tmp_path), "--tasks", "grasp"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [r["task"] for r in summary] == ["grasp"]
    assert summary[0]["success"] is True and summary[0]["final_distance_m"] < 0.05
    assert (tmp_path / "grasp" / "views.png").stat().st_size > 10_000
    assert (tmp_path / "grasp" / "episode.mp4").stat().st_size > 10_000
    assert [p.name for p in tmp_path.rglob(".*")] == [".vbes-output"]  # the marker; no temporary files


def _parsers(parser):
    """Every parser reachable from ``parser`` through its subcommands."""
    import argparse

    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _parsers(sub)


def test_every_help_page_explains_every_option_and_renders_cleanly():
    """Each subcommand's --help formats (no stray %% from an unformatted description), and
    every option says what it does."""
    count = 0
    for parser in _parsers(cli.build_parser()):
        text = parser.format_help()
        assert "%%" not in text, parser.prog
        for action in parser._actions:
            if action.option_strings and action.dest != "help":
                assert action.help, f"{parser.prog} {action.option_strings[0]}: no help"
        count += 1
    assert count > 30
