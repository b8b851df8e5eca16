"""What the tests of config-derived flags (tests/test_flags_commands.py, tests/test_flags_eval.py)
share: a command's parser, a config builder's outcome, and the help check."""

import argparse

from vbes import cli
from vbes.commands.flags import field_docs, plain
from vbes.config import ConfigError, to_dict


def subparser(*names: str) -> argparse.ArgumentParser:
    parser = cli.build_parser()
    for name in names:
        parser = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[name]
    return parser


def outcome(build, args) -> dict | str:
    """The config ``build(args)`` makes, as a dict, or its refusal's line."""
    try:
        return to_dict(build(args))
    except ConfigError as err:
        return f"refused: {err}"


def assert_help_is_the_docstring_then_the_default(flags, config, names: tuple[str, ...]) -> None:
    """Every derived flag's help is its field's docstring, then the field's default."""
    parser = subparser(*names)
    actions = {a.option_strings[0]: a for a in parser._actions}
    for flag in flags.flags:
        default = getattr(config(), flag.field)
        assert str(actions[flag.option].help) == f"{plain(field_docs(config)[flag.field])} (default: {default})"
    assert parser.format_help()  # renders, lazy metavars with nargs included
