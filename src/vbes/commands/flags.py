"""Command flags derived from a config dataclass, and the one merge of preset -> ``--config`` JSON
-> flags.

A flag's name comes from its field (``--batch-size`` for ``batch_size``, the last part of a nested
``model.features``), its type from the field's annotation, its help from the docstring written under
the field (read with :mod:`ast` from the class source) followed by the default of each preset, so a
default and its explanation are written once, in the config. Flags are parsed as strings with
``default=None`` (unset is told apart from a value) and converted in :meth:`ConfigFlags.build`,
which merges the preset, the JSON file and the set flags in that order, builds the config with
:func:`vbes.config.from_dict` and runs its ``validate()``: every refusal is one
:class:`~vbes.config.ConfigError` line naming the flag where a flag set the field
(``--batch-size: expected an integer >= 1, got 0``), else the field.

Why a helper and not tyro or draccus (both checked, tyro 1.0.16 and draccus 0.11.6): each builds
and runs its own parser, so neither mounts as one subcommand among ``vbes``'s argparse groups
(tyro's ``get_parser`` is deprecated in 1.0 and returns only an approximation, without tyro's
conversion behind it; draccus wraps its own ``ArgumentParser``). Their refusals are not vbes's
one-line ``ConfigError``: tyro prints a multi-line box and exits 2, draccus goes through argparse's
usage + error. Their flag names are not today's: draccus writes ``--batch_size`` and
``--model.features``, tyro ``--model.features``, and keeping ``--features``, ``--choice-loss`` or
``--time-limit`` (for ``time_limit_min``) would put their markers (``Annotated[...,
tyro.conf.arg(name=...)]``, ``tyro.conf.Suppress`` on every field not exposed) into the configs,
a dependency of the library's core for its command line. Both also read the JSON (draccus: YAML)
file themselves, where vbes has :func:`~vbes.config.read_json` and :func:`~vbes.config.deep_merge`.

Building the parser imports nothing of the config: the class is named as ``"module:Class"`` and
loaded, with its docstrings and the presets, only when a help page, a usage line or
:meth:`ConfigFlags.build` needs it (vbes.selector.config imports torch; ``vbes --help`` should not).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import importlib
import inspect
import itertools
import re
import textwrap
import types
import typing
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from vbes.config import ConfigError, deep_merge, from_dict, read_json, to_dict


@dataclasses.dataclass(frozen=True)
class Flag:
    """One config field on the command line."""

    field: str
    """Dotted path of the field in the config, e.g. ``batch_size`` or ``loss.choice``."""
    name: str = ""
    """The flag without its dashes; default: the field's last part with ``-`` for ``_``."""
    none: str | None = None
    """A flag value that stands for None, for an optional field (``--swa-from 0``: off); compared
    as the field's type, so ``00`` is ``0`` too."""
    choices: tuple[str, ...] = ()
    """The values the flag takes, for a field whose type does not list them (a ``str``): any other
    is refused naming the flag, as for a ``Literal`` field."""
    nargs: str | None = None
    """argparse's ``nargs`` (``+``: one value or more) for a ``tuple[X, ...]`` field, each value an X."""

    @property
    def option(self) -> str:
        return "--" + (self.name or self.field.rpartition(".")[2].replace("_", "-"))

    @property
    def dest(self) -> str:
        return self.option[2:].replace("-", "_")


def _load(ref: Any) -> Any:
    """``ref`` itself, or the object a ``"module:attr"`` string names."""
    if not isinstance(ref, str):
        return ref
    module, _, attr = ref.partition(":")
    return getattr(importlib.import_module(module), attr)


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """The docstring under each field of dataclass ``cls`` (and its bases), as :func:`inspect.cleandoc`
    leaves it; fields without one are left out."""
    docs: dict[str, str] = {}
    for klass in reversed([k for k in cls.__mro__ if dataclasses.is_dataclass(k)]):
        tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        body = next(n for n in tree.body if isinstance(n, ast.ClassDef)).body
        for node, after in itertools.pairwise(body):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)
            ):
                docs[node.target.id] = inspect.cleandoc(after.value.value)
    return docs


def plain(doc: str) -> str:
    """A docstring as one line of help: roles (``:func:`x```) and literals (````x````) as plain text."""
    doc = re.sub(r":\w+:`~?([^`]+)`", r"\1", doc)
    return " ".join(re.sub(r"``([^`]+)``", r"\1", doc).split())


def _field(cls: type, path: str) -> tuple[type, str, Any]:
    """(the dataclass holding the field, its name, its type) of a dotted ``path`` in ``cls``."""
    *parents, name = path.split(".")
    for part in parents:
        cls = typing.get_type_hints(cls)[part]
        if not dataclasses.is_dataclass(cls):
            raise TypeError(f"{path}: {part} is not a dataclass field")
    hints = typing.get_type_hints(cls)
    if name not in hints:
        raise TypeError(f"{path}: no such field in {cls.__name__}")
    return cls, name, hints[name]


def _get(config: Any, path: str) -> Any:
    for part in path.split("."):
        config = getattr(config, part)
    return config


def _nested(path: str, value: Any) -> dict[str, Any]:
    for part in reversed(path.split(".")):
        value = {part: value}
    return value


def _choices(hint: Any) -> tuple[Any, ...] | None:
    """The values of a ``Literal`` type (also inside ``X | None``), else None."""
    if typing.get_origin(hint) is typing.Literal:
        return typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        inner = [a for a in typing.get_args(hint) if a is not type(None)]
        return _choices(inner[0]) if len(inner) == 1 else None
    return None


def parse_value(text: str, hint: Any, option: str) -> Any:
    """The flag's text as a value of type ``hint``; a one-line ConfigError naming ``option``."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(inner) != 1:
            raise TypeError(f"{option}: no flag for a field of type {hint}")
        return parse_value(text, inner[0], option)
    if origin is typing.Literal:
        for choice in typing.get_args(hint):
            if str(choice) == text:
                return choice
        raise ConfigError(f"{option}: expected one of {', '.join(map(str, typing.get_args(hint)))}, got {text!r}")
    if hint is int:
        try:
            return int(text)
        except ValueError:
            raise ConfigError(f"{option}: expected an integer, got {text!r}") from None
    if hint is float:
        try:
            return float(text)
        except ValueError:
            raise ConfigError(f"{option}: expected a number, got {text!r}") from None
    if hint is str:
        return text
    raise TypeError(f"{option}: no flag for a field of type {hint}")


class _Lazy:
    """Help or metavar text made only when argparse prints it, standing in for the ``str``."""

    def __init__(self, make: Callable[[], str]) -> None:
        self._make = make

    @functools.cached_property
    def text(self) -> str:
        return self._make()

    def __getattr__(self, name: str) -> Any:  # argparse's ``help.strip()`` and the like
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.text, name)

    def __str__(self) -> str:
        return self.text

    def __len__(self) -> int:
        return len(self.text)

    def __contains__(self, part: str) -> bool:
        return part in self.text

    def __mod__(self, params: Any) -> str:  # argparse's ``help % params``: no placeholders here
        return self.text

    def __bool__(self) -> bool:
        return True

    def __eq__(self, other: object) -> bool:
        return str(other) == self.text

    def __hash__(self) -> int:
        return hash(self.text)

    def __repr__(self) -> str:
        return repr(self.text)


class ConfigFlags:
    """The flags of some fields of a config dataclass, and the one merge that builds the config.

    ``config``: the dataclass, or ``"module:Class"`` to load it only when needed; ``flags``: field
    paths or :class:`Flag` s; ``presets``: name -> function returning a config (or
    ``"module:NAME"`` of such a mapping), whose values the help pages show as the defaults (else
    the dataclass's defaults)."""

    def __init__(self, config: type | str, flags: Iterable[str | Flag], presets: Mapping[str, Any] | str | None = None):
        self._config = config
        self._presets = presets
        self.flags = tuple(f if isinstance(f, Flag) else Flag(f) for f in flags)
        options = [f.option for f in self.flags]
        if len(set(options)) != len(options):
            raise TypeError(f"flags named twice: {sorted(o for o in options if options.count(o) > 1)}")

    @functools.cached_property
    def config_class(self) -> type:
        return _load(self._config)

    def defaults(self, flag: Flag) -> dict[str, Any]:
        """The field's default in each preset (``{"": default}`` without presets)."""
        presets = _load(self._presets)
        if presets is None:
            return {"": _get(self.config_class(), flag.field)}
        return {name: _get(make(), flag.field) for name, make in presets.items()}

    def help(self, flag: Flag) -> str:
        """The field's docstring as one line, then its default in each preset."""
        holder, name, _ = _field(self.config_class, flag.field)
        doc = field_docs(holder).get(name)
        if not doc:
            raise TypeError(f"{holder.__name__}.{name}: no docstring under the field for {flag.option}'s help")
        defaults = self.defaults(flag)
        values = {str(v) for v in defaults.values()}
        if len(values) == 1:
            note = f"default: {values.pop()}"
        else:
            note = "default by preset: " + ", ".join(f"{p} {v}" for p, v in defaults.items())
        if flag.none is not None:
            note = f"{flag.none} stands for None; {note}"
        return f"{plain(doc)} ({note})"

    def metavar(self, flag: Flag) -> str:
        choices = flag.choices or _choices(_field(self.config_class, flag.field)[2])
        return "{" + ",".join(map(str, choices)) + "}" if choices else flag.dest.upper()

    def add_to(self, parser: argparse.ArgumentParser, into: Mapping[str, Any] | None = None) -> None:
        """Add the flags to ``parser`` (strings, default None), the flag of a field in ``into`` to the
        argument group it maps to (a mutually exclusive one, say); nothing of the config is loaded."""
        for flag in self.flags:
            group = (into or {}).get(flag.field, parser)
            action = group.add_argument(flag.option, dest=flag.dest, default=None, nargs=flag.nargs, help="")
            action.help = _Lazy(functools.partial(self.help, flag))  # type: ignore[assignment]
            action.metavar = _Lazy(functools.partial(self.metavar, flag))  # type: ignore[assignment]

    def values(self, args: argparse.Namespace) -> dict[str, Any]:
        """Field path -> value of each flag set in ``args``, converted to the field's type."""
        out: dict[str, Any] = {}
        for flag in self.flags:
            text = getattr(args, flag.dest, None)
            if text is None:
                continue
            hint = _field(self.config_class, flag.field)[2]
            if flag.nargs and typing.get_origin(hint) is not tuple:
                raise TypeError(f"{flag.option}: nargs for a field of type {hint}, not a tuple")
            item = typing.get_args(hint)[0] if flag.nargs else hint
            item = typing.Literal[flag.choices] if flag.choices else item
            if flag.nargs:
                out[flag.field] = tuple(parse_value(t, item, flag.option) for t in text)
                continue
            value = parse_value(text, item, flag.option)
            none = flag.none is not None and value == parse_value(flag.none, hint, flag.option)
            out[flag.field] = None if none else value
        return out

    def build(self, args: argparse.Namespace, base: Any, config_file: Any = None, path: str = "") -> Any:
        """The config: ``base`` (a config or a dict of its fields: the preset), then the JSON file
        ``config_file`` over it, then the flags set in ``args``; built by ``from_dict`` (``path``
        prefixes its field names) and checked by its ``validate()``."""
        merged = to_dict(base) if dataclasses.is_dataclass(base) else dict(base)
        if config_file:
            data = read_json(config_file)
            if not isinstance(data, dict):
                raise ConfigError(f"{config_file}: expected a JSON object of {self.config_class.__name__} fields")
            merged = deep_merge(merged, data)
        values = self.values(args)
        merged = deep_merge(merged, *(_nested(p, v) for p, v in values.items()))
        try:
            config = from_dict(self.config_class, merged, path)
            config.validate()
        except ConfigError as err:
            raise self._named(err, set(values), path) from None
        return config

    def _named(self, err: ConfigError, set_fields: set[str], path: str) -> ConfigError:
        """``err`` with its field replaced by the flag that set it."""
        field, sep, rest = str(err).partition(": ")
        field = field.removeprefix(f"{path}.") if path else field
        for flag in self.flags:
            if sep and flag.field == field and field in set_fields:
                return ConfigError(f"{flag.option}: {rest}")
        return err
