"""File helpers every part shares: atomic writes, output folders that never destroy what they
replace until the new one is whole, and the machine-local cache folder."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from vbes.config import ConfigError


def atomic_write_bytes(path: Path, data: bytes, fsync: bool = False) -> None:
    """Write a file so readers see the old content or the whole new one, never a part.
    ``fsync``: flush the data to disk before the rename (so it survives a machine loss).
    A writer killed mid-write leaves a ``.NAME.*.partial`` file beside it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".partial")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def cache_dir() -> Path:
    """Where vbes keeps machine-local caches (``$VBES_CACHE_DIR``, default ``~/.cache/vbes``)."""
    return Path(os.environ.get("VBES_CACHE_DIR") or Path.home() / ".cache" / "vbes")


#: The --help of every command's ``--overwrite`` that writes into an existing --out.
OVERWRITE_HELP = (
    "use --out even if it holds something else (a file, a data store, other files or another kind of "
    "vbes output); files of the same names in it are replaced"
)

#: Marker file naming the kind of output a vbes command made in a folder.
MARKER = ".vbes-output"


def output_kind(path: Path) -> str | None:
    """The kind recorded in a folder's marker (see :func:`claim_folder`), ``data store`` for an
    interaction-label store (whose zarr.json header says so), or None."""
    try:
        return (Path(path) / MARKER).read_text().strip() or None
    except OSError:
        pass
    return "data store" if is_data_store(path) else None


def is_data_store(path: Path) -> bool:
    """Whether ``path`` is the root of a vbes data store (a ``zarr.json`` whose attributes hold
    ``vbes_data``), whatever marker it carries."""
    try:
        meta = json.loads((Path(path) / "zarr.json").read_bytes())
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict) and isinstance(meta.get("attributes"), dict) and "vbes_data" in meta["attributes"]


def refuse_inside_store(path: Path, flag: str = "--out", itself: bool = False) -> None:
    """Refuse (one-line ConfigError, whatever ``--overwrite`` says) a ``path`` that lies inside a
    vbes data store (any ancestor, symlinks followed), or, with ``itself``, that is one."""
    here = Path(path).resolve()
    if itself and is_data_store(here):
        raise ConfigError(f"{flag} {path}: is the data store {here}; vbes never writes into a data store")
    for folder in here.parents:
        if is_data_store(folder):
            raise ConfigError(
                f"{flag} {path}: lies inside the data store {folder}; vbes never writes into a data store, "
                f"choose another {flag}"
            )


def refuse_overlap(out: Path, inputs: list[Path | str | None], flag: str = "--out") -> Path:
    """Refuse (one-line ConfigError, even with ``--overwrite``) an ``out`` that is one of the
    ``inputs``, lies inside one or holds one, or that is the working folder or one of its parents
    (paths resolved, symlinks followed): replacing it would delete what the command reads, or the
    folder the user stands in. Returns ``out`` resolved."""
    here = Path(out).resolve()
    cwd = Path.cwd().resolve()
    if here == cwd or here in cwd.parents:
        what = "is" if here == cwd else "holds"
        raise ConfigError(f"{flag} {out}: {what} the working folder {cwd}; choose another {flag}")
    for name in inputs:
        if name is None or str(name) == "":
            continue
        used = Path(name).resolve()
        if used == here:
            how = "is"
        elif here in used.parents:
            how = "holds"
        elif used in here.parents:
            how = "lies inside"
        else:
            continue
        raise ConfigError(
            f"{flag} {out}: {how} the input {name}; choose another {flag} (--overwrite never replaces an input)"
        )
    return here


def mark_folder(path: Path, kind: str) -> None:
    """Record that ``path`` holds a ``kind`` output of vbes (what :func:`claim_folder` checks)."""
    atomic_write_bytes(Path(path) / MARKER, f"{kind}\n".encode())


def claim_folder(
    path: Path,
    kind: str,
    *,
    overwrite: bool = False,
    flag: str = "--out",
    recognise: Callable[[Path], bool] | None = None,
) -> Path:
    """Check that ``path`` may receive a ``kind`` output, never destroying what it holds.

    Accepted: a path that does not exist, an empty folder, or a folder marked as ``kind``
    (or one ``recognise`` says is such an output, e.g. made before markers existed). Anything
    else (a file, a folder of other content, another kind of vbes output) is a one-line
    ConfigError unless ``overwrite``. Creates nothing and deletes nothing: callers write
    beside and rename (:func:`staging_folder`) or mark the folder once they start writing."""
    path = Path(path)
    if overwrite or not (path.exists() or path.is_symlink()):
        return path
    if not path.is_dir():
        raise ConfigError(
            f"{flag} {path}: is a file, expected a folder for the {kind}; choose another {flag} or pass --overwrite"
        )
    have = output_kind(path)
    if have == kind or (have is None and recognise is not None and recognise(path)):
        return path
    if have is None and not any(path.iterdir()):
        return path
    what = f"vbes output of another kind ({have})" if have else "files vbes did not write"
    raise ConfigError(
        f"{flag} {path}: holds {what}, not this command's output ({kind}); "
        f"choose another {flag} or pass --overwrite to replace it"
    )


def write_path(path: Path) -> Path:
    """The path a rename onto ``path`` lands on, absolute and with a name to stage beside: ``.``
    and ``..`` (anywhere) and the parent folder resolved; a symlink at ``path`` itself stays a link
    (it is what gets replaced). Check the folder there, not ``path``, before replacing it."""
    path = Path(path)
    if path.name in ("", ".", ".."):
        path = Path(path).resolve()
    if not path.name:
        raise ConfigError(f"{path}: the root folder cannot be replaced")
    return path.parent.resolve() / path.name


@contextlib.contextmanager
def staging_folder(dest: Path, kind: str) -> Iterator[Path]:
    """A new folder beside ``dest`` to write a whole output into; on success it is marked as
    ``kind`` and renamed over ``dest`` (a previous output is replaced only then), on any error
    it is removed and ``dest`` is left as it was."""
    dest = write_path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=dest.parent, prefix=f".{dest.name}.staging-"))
    try:
        os.chmod(tmp, 0o755)
        yield tmp
        mark_folder(tmp, kind)
        replace_path(tmp, dest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def replace_path(new: Path, dest: Path) -> None:
    """Move ``new`` to ``dest``, replacing a file or folder there only once ``new`` is in place
    beside it (two renames on one file system; the old one is removed last)."""
    new, dest = Path(new), write_path(dest)
    if not (dest.exists() or dest.is_symlink()):
        os.rename(new, dest)
        return
    old = dest.with_name(f".{dest.name}.old-{os.getpid()}")
    if old.is_dir() and not old.is_symlink():
        shutil.rmtree(old)
    elif old.exists() or old.is_symlink():
        old.unlink()
    os.rename(dest, old)
    try:
        os.rename(new, dest)
    except BaseException:
        os.rename(old, dest)
        raise
    if old.is_dir() and not old.is_symlink():
        shutil.rmtree(old, ignore_errors=True)
    else:
        old.unlink(missing_ok=True)
