"""The behavior interface, the registry of behavior kinds, and declarative library specs.

A *behavior* acts on the abstract state only (object box and centroid, gripper pose,
fingers, goal), never on pixels, and commands end-effector targets through the env's control
interface (:func:`vbes.sim.scripted.pose_action`), so it does not depend on a robot model.

A *kind* is a behavior class registered by name (``@register("grasp")``); its parameters are
a typed dataclass. A *library spec* is a versioned list of (name, kind, parameters), saved
as JSON; :func:`build_library` turns it into behavior instances. Users add kinds from their
own code with the decorator, or from an installed package through the ``vbes.behaviors``
entry-point group (each entry point names a module that registers its kinds on import).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from vbes.config import ConfigError, from_dict, read_json, to_dict
from vbes.files import atomic_write_bytes
from vbes.sim.env import AbstractState, ControlConfig

SPEC_VERSION = 1


class Behavior(ABC):
    """One member of a library: reset on an episode's first state, then one action per step."""

    kind: ClassVar[str]
    Params: ClassVar[type]
    """Dataclass of this kind's parameters."""
    task: ClassVar[str] = "any"
    """Task the kind is made for (``grasp``, ``push`` or ``any``)."""
    needs_observation: ClassVar[bool] = False
    """Whether ``reset``/``act`` read ``state.observation`` (the env then computes it)."""

    def __init__(self, name: str, params: Any) -> None:
        self.name = name
        self.params = params

    @abstractmethod
    def reset(self, state: AbstractState, control: ControlConfig) -> None:
        """Start an episode from ``state`` (its ``goal`` included) under ``control``."""

    @abstractmethod
    def act(self, state: AbstractState) -> np.ndarray:
        """The action for this step."""

    def feedback(self, state: AbstractState) -> np.ndarray:
        """The action at ``state`` read off that state alone, for a teacher labelling states
        some other policy visited (DAgger). A memoryless behavior (a learned policy) already
        is one; a behavior with internal phases overrides this."""
        return self.act(state)

    @property
    def done(self) -> bool:
        """True once the behavior has nothing more to do (the env may still be running)."""
        return False

    def spec(self) -> BehaviorSpec:
        return BehaviorSpec(self.name, self.kind, to_dict(self.params))

    def model_files(self) -> list[Path]:
        """Files this behavior's parameters name (learned weights): part of the library's
        identity (:func:`library_digest`) and checked before a collection starts."""
        return []

    def load_models(self) -> None:
        """Load those files now (a missing or foreign file is a one-line ConfigError), so a
        collection fails before it creates anything rather than when the behavior is drawn."""
        return None

    def mirrored(self) -> Any | None:
        """Parameters of this behavior's mirror image through a vertical x-z plane (what does on
        the mirrored scene what this does here), or None where the kind knows none."""
        return None

    def turned(self, quarter_turns: int) -> Any | None:
        """Parameters of what does, on the scene turned by ``quarter_turns`` x 90 degrees
        (counter-clockwise seen from above) about a vertical axis through the object, what this
        does here; None where the kind knows none or the image is no behavior of its kind."""
        return None

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r})"


_KINDS: dict[str, type[Behavior]] = {}
_ENTRY_POINTS_LOADED = False


def register(kind: str):
    """Class decorator: make a :class:`Behavior` subclass available under ``kind``."""

    def wrap(cls: type[Behavior]) -> type[Behavior]:
        if not (isinstance(cls, type) and issubclass(cls, Behavior)):
            raise TypeError(f"register({kind!r}): expected a Behavior subclass, got {cls!r}")
        if not dataclasses.is_dataclass(getattr(cls, "Params", None)):
            raise TypeError(f"register({kind!r}): {cls.__name__}.Params must be a dataclass")
        existing = _KINDS.get(kind)
        if existing is not None and existing.__qualname__ != cls.__qualname__:
            raise ValueError(f"behavior kind {kind!r} is already registered by {existing.__module__}")
        cls.kind = kind
        _KINDS[kind] = cls
        return cls

    return wrap


def kinds() -> dict[str, type[Behavior]]:
    """All registered kinds: decorated classes, and those of the ``vbes.behaviors`` entry
    points, loaded once. vbes's own kinds register the same way (pyproject.toml, one entry
    point per kind), so this module imports none of them: the grasp and push kinds import it,
    and the imitation baseline's kind lives in a higher layer."""
    global _ENTRY_POINTS_LOADED
    if not _ENTRY_POINTS_LOADED:
        _ENTRY_POINTS_LOADED = True
        for ep in entry_points(group="vbes.behaviors"):
            ep.load()
    return dict(_KINDS)


def kind(name: str) -> type[Behavior] | None:
    """The class of kind ``name``, loading only its entry point where it is not registered yet
    (building a grasp library does not import the learned kinds' dependencies)."""
    if name not in _KINDS:
        for ep in entry_points(group="vbes.behaviors", name=name):
            ep.load()
    return _KINDS.get(name) or kinds().get(name)


@dataclass
class BehaviorSpec:
    name: str
    kind: str
    params: dict[str, Any] = field(default_factory=dict)


@dataclass
class LibrarySpec:
    """A named, versioned list of behaviors."""

    name: str
    task: str
    behaviors: list[BehaviorSpec]
    version: int = SPEC_VERSION
    description: str = ""

    def save(self, path: Path) -> None:
        atomic_write_bytes(Path(path), json.dumps(dataclasses.asdict(self), indent=1).encode())

    @staticmethod
    def load(path: Path) -> LibrarySpec:
        path = Path(path)
        data = read_json(path, missing="no such library spec")
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: expected a JSON object with name, task, behaviors")
        if data.get("version") != SPEC_VERSION:
            raise ConfigError(f"{path}: version: expected {SPEC_VERSION}, got {data.get('version')!r}")
        spec = from_dict(LibrarySpec, data, str(path))
        build_library(spec, where=str(path))  # validate names, kinds and parameters now
        return spec


def make_behavior(spec: BehaviorSpec, where: str = "behavior") -> Behavior:
    """Instantiate one spec; unknown kinds and bad parameters raise a one-line ConfigError."""
    cls = kind(spec.kind)
    if cls is None:
        known = ", ".join(sorted(kinds()))
        raise ConfigError(f"{where}.kind: unknown behavior kind {spec.kind!r} (known: {known})")
    params = from_dict(cls.Params, spec.params, f"{where}.params")
    check = getattr(params, "validate", None)
    if check is not None:
        check(f"{where}.params")
    return cls(spec.name, params)


def build_library(spec: LibrarySpec, where: str = "library") -> list[Behavior]:
    names = [b.name for b in spec.behaviors]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise ConfigError(f"{where}.behaviors: name {dup!r} appears twice")
    if not spec.behaviors:
        raise ConfigError(f"{where}.behaviors: expected at least one behavior")
    return [make_behavior(b, f"{where}.behaviors[{i}]") for i, b in enumerate(spec.behaviors)]


def check_tasks(spec: LibrarySpec, where: str = "library") -> None:
    """ConfigError naming the first behavior whose kind is made for another task than the
    library's (a grasp controller in a push library would run in the push env)."""
    for i, b in enumerate(spec.behaviors):
        cls = kind(b.kind)
        made_for = getattr(cls, "task", "any")
        if spec.task != "any" and made_for not in ("any", spec.task):
            raise ConfigError(
                f"{where}.behaviors[{i}] ({b.name!r}): kind {b.kind!r} is for the {made_for} task, "
                f"the library's task is {spec.task!r}"
            )


def file_digest(path: Path) -> str:
    """sha256 of a file's bytes, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def library_digest(spec: LibrarySpec, where: str = "library") -> dict[str, Any]:
    """The library's identity by content: ``{"digest": hex, "behaviors": {name: hex}}``, each
    behavior's from its name, kind, parameters and the bytes of its model files (a missing
    file is a one-line ConfigError). Two libraries with one digest run the same behaviors."""
    per: dict[str, str] = {}
    for behavior in build_library(spec, where):
        h = hashlib.sha256(_params_key(behavior.kind, behavior.params).encode())
        h.update(behavior.name.encode())
        for path in behavior.model_files():
            if not Path(path).is_file():
                raise ConfigError(f"{where}: behavior {behavior.name!r}: {path}: no such model file")
            h.update(file_digest(Path(path)).encode())
        per[behavior.name] = h.hexdigest()
    whole = hashlib.sha256(json.dumps([spec.task, list(per.items())]).encode()).hexdigest()
    return {"digest": whole, "behaviors": per}


def digest_difference(have: dict[str, Any], want: dict[str, Any]) -> str | None:
    """Which behaviors differ between two :func:`library_digest` results (None: the same):
    the first whose parameters or model files differ, else those missing or in another order."""
    if have.get("digest") == want.get("digest"):
        return None
    a, b = dict(have.get("behaviors", {})), dict(want.get("behaviors", {}))
    changed = [n for n in a if n in b and a[n] != b[n]]
    if changed:
        return f"behavior {changed[0]!r} has other parameters or model files" + (
            f" (and {len(changed) - 1} more)" if len(changed) > 1 else ""
        )
    only_a, only_b = [n for n in a if n not in b], [n for n in b if n not in a]
    if only_a or only_b:
        return f"behaviors {only_a[:3]} only in one, {only_b[:3]} only in the other"
    return "the same behaviors in another order (or another task)"


def _params_key(kind: str, params: Any) -> str:
    rounded = {k: round(v, 9) if isinstance(v, float) else v for k, v in to_dict(params).items()}
    return json.dumps([kind, rounded], sort_keys=True)


def mirror_permutation(spec: LibrarySpec, where: str = "library") -> list[int]:
    """``perm[i]``: the index of behavior ``i``'s mirror image in the library, so a scene mirrored
    through a vertical x-z plane has ``labels[perm]``; a one-line ConfigError names the first
    behavior whose mirror image is not in the library (or whose kind knows none)."""
    behaviors = build_library(spec, where)
    index = {_params_key(b.kind, b.params): i for i, b in enumerate(behaviors)}
    perm = []
    for b in behaviors:
        image = b.mirrored()
        j = None if image is None else index.get(_params_key(b.kind, image))
        if j is None:
            why = f"its kind {b.kind!r} has none" if image is None else "it is not in the library"
            raise ConfigError(f"{where}: behavior {b.name!r} has no mirror image ({why})")
        perm.append(j)
    return perm


def turn_sources(spec: LibrarySpec, quarter_turns: int, where: str = "library") -> list[int]:
    """``src[j]``: the index of the behavior that does on a scene what behavior ``j`` does on
    that scene turned by ``quarter_turns`` x 90 degrees about a vertical axis through the
    object, or -1 where that behavior is not in the library; so the turned scene's labels are
    ``labels[src]``, known only where ``src >= 0``."""
    behaviors = build_library(spec, where)
    index = {_params_key(b.kind, b.params): i for i, b in enumerate(behaviors)}
    back = (-quarter_turns) % 4
    sources = []
    for b in behaviors:
        image = b.params if back == 0 else b.turned(back)
        sources.append(-1 if image is None else index.get(_params_key(b.kind, image), -1))
    return sources
