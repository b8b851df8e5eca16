"""How :func:`vbes.cli.main` reports an error of the system: one line ``vbes: COMMAND: PATH:
REASON`` naming the subcommand and the file as the user named it, and a quiet end when stdout
is closed (``vbes ... | head``)."""

from __future__ import annotations

import argparse
import os
import re
import sys


def command_words(parser: argparse.ArgumentParser, args: argparse.Namespace | None) -> list[str]:
    """The subcommand words ``args`` ran, e.g. ``["data", "info"]``."""
    words: list[str] = []
    while args is not None:
        sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
        if sub is None or getattr(args, sub.dest, None) not in sub.choices:
            break
        words.append(getattr(args, sub.dest))
        parser = sub.choices[words[-1]]
    return words


def os_error(err: BaseException) -> OSError | None:
    """``err`` if it is an OSError, else the OSError it was raised from (``raise ... from err``)."""
    for _ in range(8):
        if isinstance(err, OSError):
            return err
        if err.__cause__ is None:
            return None
        err = err.__cause__
    return None


#: The temporary names a file or folder is written under before its rename (vbes.files, the data store).
_TEMPORARY = re.compile(r"\.(?P<name>.+)\.(?:[a-z0-9_]{8}\.partial|(?:staging|creating)-[\w-]+)")


def shown_path(filename: object) -> str:
    """``filename`` as the user named it: a temporary ``.NAME.*.partial`` beside it shows as NAME."""
    path = os.fsdecode(filename) if isinstance(filename, (str, bytes)) else str(filename)
    head, sep, name = path.rpartition("/")
    temporary = _TEMPORARY.fullmatch(name)
    return head + sep + temporary["name"] if temporary else path


def os_error_line(command: list[str], err: OSError) -> str:
    """``vbes: COMMAND: PATH: REASON`` on one line."""
    parts = ["vbes", " ".join(command)]
    if err.filename is not None:
        parts.append(shown_path(err.filename))
    parts.append(err.strerror or str(err) or type(err).__name__)
    return " ".join(": ".join(p for p in parts if p).splitlines())


def silence_stdout() -> None:
    """Point stdout at os.devnull, so the interpreter's last flush after a broken pipe does not
    fail again (the recipe in the docs of Python's signal module)."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (AttributeError, OSError, ValueError):
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (left open until exit)
    finally:
        os.close(devnull)
