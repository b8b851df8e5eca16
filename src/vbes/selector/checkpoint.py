"""Selector checkpoints: one file with the config, the behavior library, weights and (for
resuming) the optimizer, written atomically; a checkpoint of another library is refused: by
its behavior names, and where both sides know it by the library's digest (its behaviors'
parameters and model files), so a library of the same names with other parameters is too.

``model`` holds the weights to use: the moving average where training kept one (``ema_decay``),
whose ``checkpoint.pt`` also carries ``raw_model`` and ``ema_updates`` to resume from."""

from __future__ import annotations

import io
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from vbes.behaviors.zoo import resolve
from vbes.config import ConfigError, from_dict, to_dict
from vbes.files import atomic_write_bytes
from vbes.selector.config import TrainConfig
from vbes.selector.model import SelectorNet

FORMAT = "vbes-selector"
VERSION = 1


def save_checkpoint(
    path: Path,
    config: TrainConfig,
    net: SelectorNet,
    library: str,
    digest: dict[str, Any] | None = None,
    **extra: Any,
) -> None:
    """Write config, library (name, behavior names and, where known, its
    :func:`~vbes.behaviors.base.library_digest`), weights and ``extra`` (step, optimizer...)."""
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "config": to_dict(config),
        "library": {"name": library, "behaviors": list(net.behaviors), "digest": digest},
        "model": net.state_dict(),
        "behavior_prior": net.behavior_prior,
        **extra,
    }
    buf = io.BytesIO()
    torch.save(payload, buf)
    atomic_write_bytes(Path(path), buf.getvalue())


#: The file of a shipped selector in its zoo entry (``zoo:selector/<name>``).
ZOO_FILE = "selector.pt"


def checkpoint_path(path: Path | str) -> Path:
    """The file a checkpoint argument names: a path, or ``zoo:selector/<name>[/selector.pt]``
    (a shipped or user zoo entry, :func:`vbes.behaviors.zoo.resolve`); a folder holding a
    zoo entry's ``selector.pt`` names that file."""
    found = resolve(str(path))
    return found / ZOO_FILE if found.is_dir() and (found / ZOO_FILE).is_file() else found


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Read a selector checkpoint (a path or ``zoo:`` name, :func:`checkpoint_path`); a
    missing, foreign or newer-format file is a one-line ConfigError."""
    path = checkpoint_path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such checkpoint")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for a file that is not its own
        raise ConfigError(f"{path}: not a readable checkpoint ({type(err).__name__})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ConfigError(f"{path}: not a vbes selector checkpoint")
    version = payload.get("version")
    if isinstance(version, int) and version > VERSION:
        raise ConfigError(
            f"{path}: written by a newer vbes (checkpoint format version {version}; this vbes reads "
            f"{VERSION}): upgrade vbes to load it"
        )
    if version != VERSION:
        raise ConfigError(f"{path}: version: expected {VERSION}, got {payload.get('version')!r}")
    return payload


def checkpoint_config(payload: dict[str, Any], path: Path) -> TrainConfig:
    return from_dict(TrainConfig, payload["config"], f"{path}:config")


def check_library(
    payload: dict[str, Any], behaviors: list[str], library: str, path: Path, digest: dict[str, Any] | None = None
) -> None:
    """ConfigError unless the checkpoint's behaviors are exactly ``behaviors`` (in order) and,
    where both the checkpoint (older ones lack it) and the caller know the library's digest,
    the behaviors have the same parameters and model files (the message names the first that
    differs)."""
    have = payload["library"]
    if list(have["behaviors"]) == list(behaviors):
        from vbes.behaviors.base import digest_difference

        recorded = have.get("digest")
        diff = digest_difference(recorded, digest) if recorded and digest else None
        if diff:
            raise ConfigError(
                f"{path}: checkpoint of library {have['name']!r}, not of this {library!r} "
                f"(the same {len(behaviors)} behavior names): {diff}"
            )
        return
    missing = [b for b in behaviors if b not in have["behaviors"]]
    extra = [b for b in have["behaviors"] if b not in behaviors]
    if missing or extra:
        what = f"lacks {missing[:3]}" if missing else f"has no {extra[:3]}"
        diff = f"the checkpoint {what}" if missing else f"the library {what}"
    else:
        diff = "the same behaviors in another order"
    raise ConfigError(
        f"{path}: checkpoint of library {have['name']!r} ({len(have['behaviors'])} behaviors), "
        f"not of {library!r} ({len(behaviors)} behaviors): {diff}"
    )


def load_net(
    path: Path,
    behaviors: list[str] | None = None,
    library: str | None = None,
    digest: dict[str, Any] | None = None,
    **overrides: Any,
) -> tuple[SelectorNet, TrainConfig, dict]:
    """The network of a checkpoint (eval mode), its config and the payload; with ``behaviors``
    (and ``digest``), refuses a checkpoint of another library; ``overrides`` (e.g.
    ``choice_margin``, ``input_views``) replace the config's fields where not None, checked
    like the config."""
    payload = load_checkpoint(path)
    if behaviors is not None:
        check_library(payload, behaviors, library or "?", Path(path), digest)
    config = checkpoint_config(payload, Path(path))
    given = {k: v for k, v in overrides.items() if v is not None}
    if given:
        config = replace(config, **given)
        config.validate()
    net = SelectorNet(config.model, list(payload["library"]["behaviors"]))
    net.load_state_dict(payload["model"])
    net.behavior_prior = _prior(payload, net.behaviors, Path(path))
    net.eval()
    return net, config, payload


def _prior(payload: dict[str, Any], behaviors: list[str], path: Path) -> list[float] | None:
    """The checkpoint's training success per behavior (None in checkpoints older than it)."""
    prior = payload.get("behavior_prior")
    if prior is None:
        return None
    if not isinstance(prior, list) or len(prior) != len(behaviors):
        raise ConfigError(f"{path}: behavior_prior: expected {len(behaviors)} rates, one per behavior")
    return [float(v) for v in prior]


def init_from(net: SelectorNet, path: Path) -> list[str]:
    """Warm-start ``net`` from a checkpoint of the same model config: every weight, and the key
    of every behavior both libraries have; returns the behaviors that got new keys. A behavior
    of the checkpoint missing from ``net``'s library is an error (keys are never dropped)."""
    payload = load_checkpoint(path)
    old = list(payload["library"]["behaviors"])
    dropped = [b for b in old if b not in net.behaviors]
    if dropped:
        raise ConfigError(f"{path}: the library lacks behaviors of the checkpoint {dropped[:3]}; keys are only added")
    config = checkpoint_config(payload, Path(path))
    if to_dict(config.model) != to_dict(net.config):
        raise ConfigError(
            f"{path}: model config differs from this run's ({first_difference(config.model, net.config)})"
        )
    target = list(net.behaviors)
    src = SelectorNet(config.model, old)
    src.load_state_dict(payload["model"])
    new = [b for b in target if b not in old]
    src.keys.add(new)
    src.keys.reorder(target)
    net.load_state_dict(src.state_dict())
    return new


def first_difference(a: Any, b: Any, prefix: str = "model") -> str:
    """``field: x vs y`` of the first field where two configs differ."""
    da, db = to_dict(a), to_dict(b)

    def walk(x: Any, y: Any, where: str) -> str | None:
        if isinstance(x, dict) and isinstance(y, dict):
            for k in x:
                found = walk(x[k], y.get(k), f"{where}.{k}")
                if found:
                    return found
            return None
        return None if x == y else f"{where}: {x!r} vs {y!r}"

    return walk(da, db, prefix) or "no difference"
