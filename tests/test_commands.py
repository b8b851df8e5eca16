"""The command line after its split into vbes.commands: every command that existed before is
still there, answers --help, and runs a handler; vbes.cli stays a short registry."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

import vbes.cli
from vbes.cli import build_parser, main

BEFORE = Path(__file__).with_name("commands_before.txt")


def listed() -> list[tuple[str, ...]]:
    """The commands of tests/commands_before.txt, each as its words."""
    return [tuple(line.split()) for line in BEFORE.read_text().splitlines() if line.strip()]


def commands(parser: argparse.ArgumentParser, words: tuple[str, ...] = ()):
    """Every command reachable from ``parser`` as (words, its parser), ``parser`` itself excluded."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield (*words, name), sub
                yield from commands(sub, (*words, name))


@pytest.mark.parametrize("words", listed(), ids=" ".join)
def test_each_command_answers_help(words, capsys):
    with pytest.raises(SystemExit) as err:
        main([*words, "--help"])
    assert err.value.code == 0
    usage = capsys.readouterr().out.splitlines()[0]
    assert (usage + " ").startswith(f"usage: vbes {' '.join(words)} "), usage


def test_the_commands_are_those_of_before():
    now = {words for words, _ in commands(build_parser())}
    before = set(listed())
    assert len(before) == len(listed()), "a command listed twice"
    assert sorted(before - now) == [], "commands lost"
    assert sorted(now - before) == [], "commands not in tests/commands_before.txt"


def test_every_command_without_actions_runs_a_handler():
    for words, parser in commands(build_parser()):
        if not any(isinstance(a, argparse._SubParsersAction) for a in parser._actions):
            assert callable(parser.get_default("func")), " ".join(words)


def test_cli_is_a_short_registry():
    assert len(Path(vbes.cli.__file__).read_text().splitlines()) < 150
