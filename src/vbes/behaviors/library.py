"""The built-in libraries by name, and library specs from JSON files: what ``--library`` takes."""

from __future__ import annotations

from pathlib import Path

from vbes.behaviors import zoo
from vbes.behaviors.base import BehaviorSpec, LibrarySpec
from vbes.behaviors.grasp import grasp_library_spec
from vbes.behaviors.push import scripted_push_library_spec
from vbes.behaviors.transport import transport_library_spec
from vbes.config import ConfigError


def push_zoo_library_spec() -> LibrarySpec:
    """The shipped push library: every zoo push policy (:func:`vbes.behaviors.zoo.entries`: the
    shipped ones and the user's, a user's entry shadowing a shipped one of its name, or those of
    ``$VBES_ZOO_DIR`` alone), then the engineered pushers. Without ``$VBES_ZOO_DIR`` the shipped
    zoo (package ``vbes_zoo``) must be installed: a one-line ConfigError says so."""
    zoo.require_shipped("library push-zoo")
    cards = zoo.entries("push")
    if not cards:
        raise ConfigError(f"library push-zoo: the model zoo has no push policies (searched {zoo.describe()})")
    learned = [
        BehaviorSpec(name, "sb3-policy", {"checkpoint": f"{zoo.PREFIX}push/{name}/policy.zip", "algo": card["algo"]})
        for name, card in cards.items()
    ]
    return LibrarySpec(
        name="push-zoo",
        task="push",
        behaviors=learned + scripted_push_library_spec().behaviors,
        description="the model zoo's push policies (generalist + specialists) and the engineered pushers",
    )


LIBRARIES = {
    "grasp-30": grasp_library_spec,
    "push-scripted": scripted_push_library_spec,
    "push-zoo": push_zoo_library_spec,
    "transport-26": transport_library_spec,
}


def library_spec(name_or_path: str) -> LibrarySpec:
    """A built-in library by name, or a saved library spec (JSON)."""
    if name_or_path in LIBRARIES:
        return LIBRARIES[name_or_path]()
    if not Path(name_or_path).is_file():
        raise ConfigError(f"library {name_or_path!r}: not a built-in library ({', '.join(LIBRARIES)}) nor a JSON file")
    return LibrarySpec.load(Path(name_or_path))
