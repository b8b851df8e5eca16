"""File helpers every part shares: atomic writes and the machine-local cache folder."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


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
