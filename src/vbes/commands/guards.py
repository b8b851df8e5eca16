"""The ``--out`` guards the command groups share: refuse a folder that holds something other
than what a command writes (:func:`vbes.files.claim_folder`), and mark the folder once a command
writes into it. Each group's module names its kinds of output and how to recognise an
unmarked one from before the markers."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path


def visible(path: Path) -> list[Path]:
    """The entries of a folder that are not hidden (markers, partial files)."""
    return [p for p in path.iterdir() if not p.name.startswith(".")]


def only(path: Path, names: set[str]) -> bool:
    """Whether a folder holds something and only entries named ``names``."""
    entries = visible(path)
    return bool(entries) and all(p.name in names for p in entries)


def claim_out(
    out: str | Path,
    kind: str,
    overwrite: bool,
    recognise: Callable[[Path], bool],
    inputs: Sequence[str | Path | None] = (),
) -> Path:
    """``--out`` checked before a command starts (one line, status 2): never a folder of other
    content unless ``overwrite`` (:func:`vbes.files.claim_folder`); and, even then, never one
    that is, holds or lies inside one of the command's ``inputs`` (paths, several comma-separated
    in one string) or the working folder (:func:`vbes.files.refuse_overlap`), nor one inside a
    data store."""
    from vbes.files import claim_folder, refuse_inside_store, refuse_overlap

    out = Path(out)
    names = [n for spec in inputs for n in str(spec or "").split(",") if n and not n.startswith("sim:")]
    refuse_overlap(out, names)
    refuse_inside_store(out)
    return claim_folder(out, kind, overwrite=overwrite, recognise=recognise)


def clear_out(out: Path) -> None:
    """Remove what ``--out`` holds (``--overwrite``, once the claim and the inputs passed)."""
    import shutil

    if out.is_symlink() or out.is_file():
        out.unlink()
    elif out.is_dir():
        shutil.rmtree(out)


def mark_out(out: str | Path, kind: str) -> None:
    """Create ``out`` and record that it holds a ``kind``."""
    from vbes.files import mark_folder

    Path(out).mkdir(parents=True, exist_ok=True)
    mark_folder(Path(out), kind)


def claim_file(path: str | Path, flag: str, suffix: str, what: str) -> Path:
    """Refuse (one line, status 2) a file output that would land inside a data store, on a
    folder, or over a file of another kind (``what`` files end in ``suffix``): a PNG never
    replaces a user's notes, a JSON figure file never a store's header."""
    from vbes.config import ConfigError
    from vbes.files import refuse_inside_store

    path = Path(path)
    refuse_inside_store(path, flag)
    if path.is_dir():
        raise ConfigError(f"{flag} {path}: is a folder, expected a {what} file path")
    if path.exists() and path.suffix.lower() != suffix:
        raise ConfigError(
            f"{flag} {path}: a {path.suffix or 'suffix-less'} file is there and this writes a {what} ({suffix}); "
            f"choose a {suffix} path"
        )
    return path
