"""Opening, creating and committing to an interaction-label store (layout: :mod:`vbes.data.schema`).

One writer at a time holds the store's lock; readers need none and see only committed
scenes. A store of another schema version, or collected for another library, catalogue, env
or plan, is refused with one line naming the path and the first field that differs.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import fcntl
import hashlib
import json
import os
import shutil
import socket
import subprocess
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from tqdm import tqdm
from zarr.codecs import BloscCodec, BloscShuffle, Crc32cCodec
from zarr.storage import MemoryStore

from vbes.behaviors.base import library_digest
from vbes.config import ConfigError, from_dict, read_json, to_dict
from vbes.data.plan import Resolved, ScenePlan
from vbes.data.schema import COMMITTED, DIGEST, HEADER_KEY, POSES, SCHEMA_VERSION, SPLITS, ArraySpec, layout
from vbes.files import atomic_write_bytes, refuse_overlap

_KEYS = {"name": "default", "separator": "."}
_IMAGES = BloscCodec(cname="zstd", clevel=5, shuffle=BloscShuffle.shuffle)
#: Arrays whose damage would be silent otherwise carry a CRC32C of each chunk.
_CHECKED = Crc32cCodec()


class StoreDamagedError(ConfigError):
    """A chunk a reader needs is missing or damaged (never read as zeros)."""


@dataclasses.dataclass(frozen=True)
class Damage:
    """One damaged piece of a store: a scene's chunk, or (``scene`` None) a store-wide array."""

    scene: int | None
    array: str
    problem: str

    def __str__(self) -> str:
        return f"{'' if self.scene is None else f'scene {self.scene}: '}{self.array}: {self.problem}"


def chunk_digest(data: bytes) -> int:
    """64-bit BLAKE2b of a chunk file's bytes (what ``scenes/digest`` records)."""
    return int.from_bytes(hashlib.blake2b(data, digest_size=8).digest(), "little")


def git_commit() -> str | None:
    """The source checkout's commit (``+dirty`` with uncommitted changes), or None."""
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        status = subprocess.run(
            ["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+dirty" if status.strip() else "")


def make_header(resolved: Resolved) -> dict[str, Any]:
    """The header a store collected for ``resolved`` carries (see the schema)."""
    from vbes import __version__

    plan = resolved.plan
    h, w = resolved.image_size
    return {
        "schema_version": SCHEMA_VERSION,
        "vbes_version": __version__,
        "git_commit": git_commit(),
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "collect": resolved.config.plan_fields(),
        "catalogue": to_dict(resolved.catalogue_config),
        "library": dataclasses.asdict(resolved.library),
        "library_digest": library_digest(resolved.library),
        "env": resolved.env,
        "plan_digest": resolved.digest(),
        "behaviors": resolved.behaviors,
        "objects": sorted({s.object for s in plan}),
        "categories": sorted({s.category for s in plan}),
        "poses": list(POSES),
        "splits": list(SPLITS),
        "cameras": resolved.cameras,
        "scenes": len(plan),
        "trials_per_scene": resolved.trials_per_scene,
        "views": len(resolved.cameras),
        "height": h,
        "width": w,
    }


#: Header entries a resumed collection must match, with what they are called in messages.
_MUST_MATCH = (
    ("library", "library spec"),
    ("library_digest", "library content (model files or parameters)"),
    ("catalogue", "catalogue"),
    ("env", "env config"),
    ("collect", "collection config"),
    ("plan_digest", "work plan (the catalogue's configurations changed?)"),
)


def first_difference(a: Any, b: Any, where: str, have: str = "in the store") -> str | None:
    """Dotted path and both values of the first place where ``a`` (``have``) and ``b`` differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b), key=str):
            if k not in a or k not in b:
                return f"{where}.{k}: {a.get(k, 'nothing')!r} {have}, asked {b.get(k, 'nothing')!r}"
            diff = first_difference(a[k], b[k], f"{where}.{k}", have)
            if diff:
                return diff
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{where}: {len(a)} entries {have}, asked {len(b)}"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            diff = first_difference(x, y, f"{where}[{i}]", have)
            if diff:
                return diff
        return None
    if a != b:
        return f"{where}: {a!r} {have}, asked {b!r}"
    return None


def _with_new_defaults(key: str, section: Any) -> Any:
    """A stored catalogue or env section with the defaults of fields added since it was written
    (an older store had, in effect, each new field's default), so adding a field keeps stores."""
    if not isinstance(section, dict):
        return section
    if key == "env":
        from vbes.sim.env import EnvConfig
        from vbes.sim.transport import TransportConfig

        transport = "region_center_xy" in (section.get("scene") or {})
        try:
            return to_dict(from_dict(TransportConfig if transport else EnvConfig, section, "env"))
        except ConfigError:  # not a config this vbes reads: compared as it is, and refused
            return section
    if key != "catalogue":
        return section
    from vbes.objects.catalogue import CatalogueConfig
    from vbes.objects.transport_items import TransportCatalogueConfig, is_transport_config

    defaults = TransportCatalogueConfig() if is_transport_config(section) else CatalogueConfig()
    return {**to_dict(defaults), **section}


def _summary(section: Any) -> Any:
    """The name of a config section, compared first so that messages say the obvious."""
    return {"name": section.get("name")} if isinstance(section, dict) and "name" in section else None


def _shorten(text: str, limit: int = 200) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _read_header(path: Path) -> dict[str, Any]:
    meta = read_json(path / "zarr.json", missing="not a vbes data store (no zarr.json)")
    header = meta.get("attributes", {}).get(HEADER_KEY) if isinstance(meta, dict) else None
    if not isinstance(header, dict):
        raise ConfigError(f"{path}: not a vbes data store (zarr.json has no {HEADER_KEY!r} attributes)")
    version = header.get("schema_version")
    if version != SCHEMA_VERSION:
        raise ConfigError(
            f"{path}: store schema version {version!r}, this vbes reads version {SCHEMA_VERSION} only; "
            "collect into another folder"
        )
    lacking = [k for k in _HEADER_FIELDS if k not in header]
    if lacking:
        raise ConfigError(
            f"{path}/zarr.json: the {HEADER_KEY} header lacks {', '.join(lacking[:4])}: not a whole store"
        )
    return header


#: Header entries every reader relies on.
_HEADER_FIELDS = (
    "collect",
    "catalogue",
    "library",
    "env",
    "plan_digest",
    "behaviors",
    "objects",
    "categories",
    "cameras",
    "scenes",
    "trials_per_scene",
    "views",
    "height",
    "width",
)


class SceneStore:
    """A store opened for reading (:meth:`open`) or by the one writer (:meth:`open_for_writing`).

    Readers get data through :meth:`read` / :meth:`read_views`, which check each chunk
    against the scene's digest first and raise :class:`StoreDamagedError` (one line naming
    the scene and array) for a missing or damaged one; :meth:`verify` lists all damage."""

    def __init__(self, path: Path, header: dict[str, Any], writable: bool = False, check: bool = True):
        self.path = Path(path)
        self.header = header
        self.specs = {s.name: s for s in self.layout()}
        self._writable = writable
        self._lock: int | None = None
        self._arrays: dict[str, zarr.Array] = {}
        self._digests: dict[int, np.ndarray] = {}
        self.repaired: list[str] = []
        """What the writer found damaged and repaired when it opened the store."""
        if writable or not check:  # the writer repairs what a reader refuses (see _recover)
            self._committed = np.zeros(int(header["scenes"]), dtype=bool)
            return
        for damage in self._store_wide():
            raise self._refuse(damage)
        self._committed = self._read_committed()

    # ------------------------------------------------------------------ opening
    @classmethod
    def open(cls, path: Path | str, check: bool = True) -> SceneStore:
        """Open for reading: the header, array metadata, plan arrays and commit record are
        checked (unless not ``check``: for :meth:`verify` to list that damage too), the
        committed scenes are read once."""
        path = Path(path)
        if not path.is_dir():
            raise ConfigError(f"{path}: no such data store")
        return cls(path, _read_header(path), check=check)

    @classmethod
    def open_for_writing(
        cls, path: Path | str, header: dict[str, Any], plan: list[ScenePlan], session: dict[str, Any]
    ) -> SceneStore:
        """Create the store for ``header`` and ``plan`` or reopen it (it must match), take
        its lock, drop leftovers of a killed writer and log ``session`` in the header."""
        path = _store_path(Path(path))
        if not (path / "zarr.json").exists():
            if path.exists() and (not path.is_dir() or any(path.iterdir())):
                raise ConfigError(f"{path}: exists and is not a vbes data store; collect into another folder")
            _create(path, header, plan)
        stored = _read_header(path)
        for key, what in _MUST_MATCH:
            have = _with_new_defaults(key, stored.get(key))
            diff = first_difference(_summary(have), _summary(header[key]), key)
            diff = diff or first_difference(have, header[key], key)
            if diff:
                raise ConfigError(
                    f"{path}: collected with another {what} ({_shorten(diff)}); "
                    "rerun with the same arguments or collect into another folder"
                )
        store = cls(path, stored, writable=True)
        store._take_lock()
        store.repaired = store._recover(plan)
        if store.repaired:
            session = {**session, "repaired": store.repaired}
        store.header.setdefault("sessions", []).append(session)
        store._write_header()
        return store

    def _take_lock(self) -> None:
        """flock on the store folder itself (released by the kernel if the writer dies)."""
        fd = os.open(self.path, os.O_RDONLY | os.O_DIRECTORY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise ConfigError(f"{self.path}: another vbes collect is writing this store (its lock is held)") from None
        self._lock = fd

    def _recover(self, plan: list[ScenePlan]) -> list[str]:
        """Make the store whole before writing: remove half-written chunk files, rewrite
        missing array metadata and damaged plan arrays (both follow from the header and plan),
        rebuild a lost commit record from the scenes that verify, and un-commit every scene
        with a missing or damaged chunk so that it is collected again. Returns what it found."""
        for tmp in self.path.rglob("*.partial"):
            tmp.unlink(missing_ok=True)
        found = self._store_wide()
        if found:
            self._rebuild(found, plan)
        if any(d.array == COMMITTED for d in found):  # any scene with a digest may be complete
            candidates = [i for i in range(len(self._committed)) if self.chunk_file(DIGEST, i).exists()]
        else:
            self._committed = self._read_committed()
            candidates = self.committed
        scene_damage = [d for i in candidates for d in self.check_scene(i)]
        bad = {d.scene for d in scene_damage}
        self._committed[:] = False
        self._committed[[i for i in candidates if i not in bad]] = True
        if found or scene_damage:
            self._write_committed()
        return [str(d) for d in found + scene_damage]

    def _rebuild(self, damage: list[Damage], plan: list[ScenePlan]) -> None:
        """Rewrite the array metadata and plan-array chunks named in ``damage`` from the
        header and ``plan``, exactly as a new store has them (the commit record is rebuilt by
        the caller)."""
        template = _template(self.header, plan)
        for name in dict.fromkeys(d.array for d in damage):
            spec = self.specs.get(name)  # None: a group
            for key, buf in template.items():
                if key == f"{name}/zarr.json" or (
                    spec is not None and spec.plan and name != COMMITTED and key.startswith(f"{name}/")
                ):
                    atomic_write_bytes(self.path / key, buf.to_bytes(), fsync=True)
            self._arrays.pop(name, None)
        left = [d for d in self._store_wide() if d.array != COMMITTED]
        if left:
            raise self._refuse(left[0], "could not be rebuilt from the plan")

    def close(self) -> None:
        if self._lock is not None:
            os.close(self._lock)
            self._lock = None

    def __enter__(self) -> SceneStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ layout
    def layout(self) -> list[ArraySpec]:
        h = self.header
        return layout(h["views"], h["height"], h["width"], h["trials_per_scene"])

    @property
    def committed(self) -> list[int]:
        """Committed scene indices, ascending (as read when opened, or as written since)."""
        return [int(i) for i in np.flatnonzero(self._committed)]

    def array(self, name: str) -> zarr.Array:
        """One array of the layout (opened once; writers may write empty chunks)."""
        if name not in self._arrays:
            with zarr.config.set({"array.write_empty_chunks": True}):
                group = zarr.open_group(str(self.path), mode="r+" if self._writable else "r")
                try:
                    self._arrays[name] = group[name]  # type: ignore[assignment]
                except (KeyError, ValueError) as err:
                    raise StoreDamagedError(
                        f"{self.path}: {name}: array metadata missing or unreadable ({type(err).__name__})"
                    ) from None
        return self._arrays[name]

    def result_specs(self) -> list[ArraySpec]:
        """The arrays a worker fills for each scene, in layout order (the rows of a digest)."""
        return [spec for spec in self.specs.values() if not spec.plan and not spec.index]

    def chunk_files(self, scene: int) -> list[Path]:
        """The files holding one scene's results, in :meth:`result_specs` order."""
        return [self.chunk_file(spec.name, scene) for spec in self.result_specs()]

    def chunk_file(self, name: str, scene: int) -> Path:
        """The file of one scene's chunk (or shard) of array ``name``."""
        return self.path / name / chunk_key(self.specs[name], scene)

    # ------------------------------------------------------------------ checking
    def _store_wide(self) -> list[Damage]:
        """Damage to what every scene depends on: array metadata, plan arrays (against the
        header's ``plan_chunks``, metadata against its ``metadata_files``) and the commit record."""
        out: list[Damage] = []
        recorded = self.header.get("plan_chunks", {})
        meta = self.header.get("metadata_files", {})
        for group in dict.fromkeys(name.split("/")[0] for name in self.specs):
            problem = _metadata_problem(self.path / group / "zarr.json", meta.get(f"{group}/zarr.json"))
            if problem:
                out.append(Damage(None, group, f"group metadata (zarr.json) is {problem}"))
        for spec in self.specs.values():
            problem = _metadata_problem(self.path / spec.name / "zarr.json", meta.get(f"{spec.name}/zarr.json"))
            if problem:
                out.append(Damage(None, spec.name, f"array metadata (zarr.json) is {problem}"))
                continue
            if spec.name == COMMITTED:
                try:
                    self._read_committed()
                except StoreDamagedError as err:
                    out.append(Damage(None, COMMITTED, str(err).split(f"{COMMITTED}: ", 1)[-1]))
            elif spec.plan:
                for key, (size, digest) in recorded.get(spec.name, {}).items():
                    problem = _file_problem(self.path / spec.name / key, size, int(digest, 16))
                    if problem:
                        out.append(Damage(None, spec.name, f"chunk {key} {problem}"))
        return out

    def _read_committed(self) -> np.ndarray:
        if not (self.path / COMMITTED / "c.0").is_file():
            raise StoreDamagedError(f"{self.path}: {COMMITTED}: missing (the record of which scenes are complete)")
        try:
            return np.asarray(self.array(COMMITTED)[:], dtype=bool)
        except StoreDamagedError:
            raise
        except Exception as err:  # zarr/numcodecs raise many types for a damaged chunk
            raise StoreDamagedError(f"{self.path}: {COMMITTED}: unreadable ({type(err).__name__})") from None

    def _digest(self, scene: int) -> np.ndarray | Damage:
        """The scene's recorded (size, hash) per result chunk, or the damage of its digest."""
        if scene in self._digests:
            return self._digests[scene]
        if not self.chunk_file(DIGEST, scene).is_file():
            return Damage(scene, DIGEST, "missing")
        try:
            value = np.asarray(self.array(DIGEST)[scene], dtype=np.uint64)
        except StoreDamagedError:
            raise
        except Exception as err:  # a CRC32C mismatch or a truncated chunk
            return Damage(scene, DIGEST, f"unreadable ({type(err).__name__})")
        self._digests[scene] = value
        return value

    def check_scene(self, scene: int, names: list[str] | None = None, full: bool = True) -> list[Damage]:
        """Damage to scene ``scene``'s result chunks (``names``: only those arrays), checked
        against its digest: missing, of another size, or (``full``) of other content."""
        digest = self._digest(scene)
        if isinstance(digest, Damage):
            return [digest]
        out = []
        for k, spec in enumerate(self.result_specs()):
            if names is not None and spec.name not in names:
                continue
            size, h = (int(v) for v in digest[k])
            problem = _file_problem(self.chunk_file(spec.name, scene), size, h if full else None)
            if problem:
                out.append(Damage(scene, spec.name, problem))
        return out

    def verify(self, full: bool = True, progress: bool = False) -> tuple[list[Damage], int]:
        """Every damaged piece of the store (store-wide arrays, then each committed scene or,
        with the commit record lost, each scene that has a digest), and the scenes checked."""
        out = self._store_wide()
        try:
            scenes = [int(i) for i in np.flatnonzero(self._read_committed())]
        except StoreDamagedError:
            scenes = [i for i in range(int(self.header["scenes"])) if self.chunk_file(DIGEST, i).exists()]
        for scene in tqdm(scenes, desc="verify", unit="scene", disable=not progress):
            out += self.check_scene(scene, full=full)
        return out, len(scenes)

    def _refuse(self, damage: Damage, what: str = "") -> StoreDamagedError:
        return StoreDamagedError(
            f"{self.path}: {damage}{f' ({what})' if what else ''}; `vbes data verify {self.path}` lists all "
            "damage, and rerunning the `vbes collect` command that made the store repairs it"
        )

    # ------------------------------------------------------------------ reading
    def read(self, name: str, scenes: int | list[int] | np.ndarray | None = None) -> np.ndarray:
        """Array ``name`` for ``scenes`` (one index, a list, or None: every committed scene),
        each result chunk checked against its digest first (plan arrays are checked when the
        store is opened); a missing or damaged chunk raises :class:`StoreDamagedError`."""
        spec = self.specs.get(name)
        if spec is None or spec.index:
            raise ConfigError(f"{self.path}: no array {name!r} in the store layout")
        one = isinstance(scenes, (int, np.integer))
        rows = np.atleast_1d(np.asarray(self.committed if scenes is None else scenes, dtype=np.int64))
        if spec.plan:
            data = np.asarray(self.array(name)[:])
            return data[int(rows[0])] if one else data[rows]
        for scene in rows:
            for damage in self.check_scene(int(scene), [name]):
                raise self._refuse(damage)
        if one:
            return np.asarray(self.array(name)[int(rows[0])])
        if not len(rows):
            return np.zeros((0, *spec.shape), dtype=spec.dtype)
        return np.asarray(self.array(name).get_orthogonal_selection((rows,)))

    def read_views(self, name: str, scene: int, views: np.ndarray | list[int]) -> np.ndarray:
        """Views ``views`` of scene ``scene`` of a per-camera array, its chunk checked first."""
        for damage in self.check_scene(int(scene), [name]):
            raise self._refuse(damage)
        return np.asarray(self.array(name).get_orthogonal_selection((int(scene), np.asarray(views, dtype=np.int64))))

    def check_readable(self, scenes: list[int] | np.ndarray, full: bool = False) -> None:
        """Refuse (one line) if any result chunk of ``scenes`` is missing or of the wrong size
        (``full``: or of other content): a check for a reader about to use those scenes."""
        for scene in scenes:
            for damage in self.check_scene(int(scene), full=full):
                raise self._refuse(damage)

    # ------------------------------------------------------------------ writing
    def write_encoded(self, scene: int, chunks: dict[str, bytes]) -> None:
        """Write one scene's encoded chunk files (from :class:`SceneEncoder`, usually in the
        worker that ran it), each flushed to disk and renamed into place, then commit the scene."""
        assert self._writable, "store opened read-only"
        if self._committed[scene]:
            raise RuntimeError(f"{self.path}: scene {scene} is already committed")
        digest = np.zeros((len(self.result_specs()), 2), dtype=np.uint64)
        for k, (spec, path) in enumerate(zip(self.result_specs(), self.chunk_files(scene), strict=True)):
            data = chunks.get(spec.name)
            if not isinstance(data, bytes):
                raise RuntimeError(f"{spec.name}: the worker sent no encoded chunk for scene {scene}")
            atomic_write_bytes(path, data, fsync=True)
            digest[k] = (len(data), chunk_digest(data))
        self.array(DIGEST)[scene] = digest
        _fsync(self.chunk_file(DIGEST, scene))
        self._digests[scene] = digest
        self._committed[scene] = True
        self._write_committed()

    def update_session(self, **fields: Any) -> None:
        """Add ``fields`` to this writer's session entry in the header."""
        self.header["sessions"][-1].update(fields)
        self._write_header()

    def _write_committed(self) -> None:
        """Rewrite the one chunk of the commit mask (zarr replaces it atomically), flushed."""
        arr = self.array(COMMITTED)
        arr[:] = self._committed.astype(np.uint8)
        _fsync(self.path / COMMITTED / arr.metadata.encode_chunk_key((0,)))
        _fsync(self.path / COMMITTED)

    def _write_header(self) -> None:
        zarr.open_group(str(self.path), mode="r+").attrs.update({HEADER_KEY: self.header})


def _store_path(path: Path) -> Path:
    """Where a collection writes ``path`` (a symlink: its target), refusing one line for a path
    under a file, or the working folder (or one above it), which a new store would replace."""
    for parent in path.absolute().parents:
        if parent.exists() and not parent.is_dir():
            raise ConfigError(f"{path}: {parent} is a file, not a folder")
    return refuse_overlap(path, [])


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def array_options(spec: ArraySpec) -> dict[str, Any]:
    """Chunking and codecs of a per-scene result array (the store and the encoder share them)."""
    if spec.index:
        return {"chunk_key_encoding": _KEYS, "chunks": (1, *spec.shape), "compressors": _CHECKED}
    if spec.per_view:
        return {
            "chunk_key_encoding": _KEYS,
            "chunks": (1, 1, *spec.shape[1:]),
            "shards": (1, *spec.shape),
            "compressors": _IMAGES,
        }
    return {"chunk_key_encoding": _KEYS, "chunks": (1, *spec.shape)}


def chunk_key(spec: ArraySpec, scene: int) -> str:
    """The file name, inside its array's folder, of one scene's chunk (or shard)."""
    return ".".join(["c", str(scene)] + ["0"] * len(spec.shape))


class SceneEncoder:
    """Turns one scene's result arrays into the bytes of its chunk files, exactly as zarr
    writes them into the store. Workers encode (the compression of 30 views is most of the
    writer's work), so the one writer only moves bytes and scales to many workers."""

    def __init__(self, specs: list[ArraySpec]):
        self.specs = [s for s in specs if not s.plan and not s.index]
        self._files: dict[str, Any] = {}
        with zarr.config.set({"array.write_empty_chunks": True}):
            group = zarr.create_group(store=MemoryStore(self._files))
            self._arrays = {
                s.name: group.create_array(s.name, shape=(1, *s.shape), dtype=s.dtype, fill_value=0, **array_options(s))
                for s in self.specs
            }

    def encode(self, result: dict[str, np.ndarray]) -> dict[str, bytes]:
        """``{array name: chunk file bytes}`` for one scene's ``result`` (shapes checked)."""
        out: dict[str, bytes] = {}
        for spec in self.specs:
            if spec.name not in result:
                raise RuntimeError(f"{spec.name}: the worker returned no such result")
            value = np.asarray(result[spec.name])
            if value.shape != spec.shape:
                raise RuntimeError(f"{spec.name}: worker returned shape {value.shape}, the store has {spec.shape}")
            self._arrays[spec.name][0] = value.astype(spec.dtype, copy=False)
            out[spec.name] = self._files[f"{spec.name}/{chunk_key(spec, 0)}"].to_bytes()
        return out


def _build(store: Any, header: dict[str, Any], plan: list[ScenePlan]) -> None:
    """Write a new store's group, every array's metadata, the plan arrays and an empty commit
    record into ``store`` (a folder path or a MemoryStore): one recipe for creating a store
    and for rebuilding pieces of a damaged one."""
    group = zarr.create_group(store=store, attributes={HEADER_KEY: header})
    arrays = _plan_arrays(header, plan)
    for spec in layout(header["views"], header["height"], header["width"], header["trials_per_scene"]):
        if spec.plan:  # every chunk written, zeros too: a chunk that is not there is a lost one
            checked = {"compressors": _CHECKED, "chunks": (header["scenes"],)} if spec.name == COMMITTED else {}
            data = arrays[spec.name].astype(spec.dtype)
            with zarr.config.set({"array.write_empty_chunks": True}):
                group.create_array(spec.name, data=data, chunk_key_encoding=_KEYS, **checked)
        else:
            shape = (header["scenes"], *spec.shape)
            group.create_array(spec.name, shape=shape, dtype=spec.dtype, fill_value=0, **array_options(spec))


def _template(header: dict[str, Any], plan: list[ScenePlan]) -> dict[str, Any]:
    """The files of a new store for ``header`` and ``plan``, in memory (key: relative path)."""
    files: dict[str, Any] = {}
    _build(MemoryStore(files), header, plan)
    return files


def _recorded_files(header: dict[str, Any], plan: list[ScenePlan]) -> dict[str, Any]:
    """What a new store records of its fixed files: ``plan_chunks`` (size and BLAKE2b, hex, of
    every chunk file of every plan array but the commit record) and ``metadata_files`` (the same
    of every group and array zarr.json but the root's, which holds the header itself)."""
    chunks: dict[str, dict[str, list]] = {}
    meta: dict[str, list] = {}
    for key, buf in sorted(_template(header, plan).items()):
        name, _, file = key.rpartition("/")
        data = buf.to_bytes()
        entry = [len(data), f"{chunk_digest(data):016x}"]
        if file == "zarr.json" and name:
            meta[key] = entry
        elif file != "zarr.json" and name and name != COMMITTED:
            chunks.setdefault(name, {})[file] = entry
    return {"plan_chunks": chunks, "metadata_files": meta}


def _metadata_problem(path: Path, recorded: list | None = None) -> str | None:
    """What is wrong with a group's or array's zarr.json (missing, not JSON, or, against its
    ``recorded`` size and hash, altered: another dtype or byte order would read as garbage)."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return "missing"
    except OSError as err:
        return f"unreadable ({err.strerror})"
    if recorded is not None and (len(data) != recorded[0] or chunk_digest(data) != int(recorded[1], 16)):
        return "altered (it differs from the layout the store was created with)"
    try:
        json.loads(data)
    except ValueError:
        return "unreadable"
    return None


def _file_problem(path: Path, size: int, digest: int | None) -> str | None:
    """What is wrong with a chunk file recorded as ``size`` bytes hashing to ``digest``
    (None: the size only), or None."""
    try:
        have = path.stat().st_size
    except FileNotFoundError:
        return "missing"
    except OSError as err:
        return f"unreadable ({err.strerror})"
    if have != size:
        return f"truncated ({have} of {size} bytes)" if have < size else f"{have} bytes, {size} recorded"
    if digest is not None:
        try:
            data = path.read_bytes()
        except OSError as err:
            return f"unreadable ({err.strerror})"
        if chunk_digest(data) != digest:
            return "content differs from its recorded digest"
    return None


def _create(path: Path, header: dict[str, Any], plan: list[ScenePlan]) -> None:
    """Build a new store (header, every array, the plan arrays, an empty commit mask) in a
    temporary folder and rename it into place, so a store is never seen half-created."""
    path.parent.mkdir(parents=True, exist_ok=True)
    for stale in path.parent.glob(f".{path.name}.creating-*"):
        pid = stale.name.rsplit("-", 2)[-2]
        if not (pid.isdigit() and _alive(int(pid))):
            shutil.rmtree(stale, ignore_errors=True)
    tmp = path.parent / f".{path.name}.creating-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    header = {**header, **_recorded_files(header, plan)}
    try:
        _build(str(tmp), header, plan)
        with contextlib.suppress(FileNotFoundError):
            path.rmdir()  # an empty folder the user made is replaced
        os.rename(tmp, path)
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)
        if not (path / "zarr.json").exists():
            raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _plan_arrays(header: dict[str, Any], plan: list[ScenePlan]) -> dict[str, np.ndarray]:
    """The plan arrays of a new store."""
    objects, categories = header["objects"], header["categories"]
    return {
        "scenes/split": np.array([SPLITS.index(s.split) for s in plan]),
        "scenes/configuration": np.array([s.configuration for s in plan]),
        "scenes/object": np.array([objects.index(s.object) for s in plan]),
        "scenes/category": np.array([categories.index(s.category) for s in plan]),
        "scenes/pose": np.array([POSES.index(s.pose) for s in plan]),
        "scenes/scale": np.array([s.scale for s in plan]),
        "scenes/yaw": np.array([s.yaw for s in plan]),
        "scenes/xy": np.array([s.xy for s in plan]),
        "scenes/seed": np.array([s.seed for s in plan]),
        "trials/behavior": np.array([s.behaviors for s in plan]),
        "trials/seed": np.array([s.trial_seeds for s in plan]),
        COMMITTED: np.zeros(len(plan)),
    }


def host_session(**fields: Any) -> dict[str, Any]:
    """A session entry of the header: when, where and with which vbes and MuJoCo a collection
    ran (outcomes can differ between MuJoCo versions: a resume under another one is noted)."""
    import mujoco

    from vbes import __version__

    now = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    host = {"started": now, "host": socket.gethostname(), "pid": os.getpid(), "vbes_version": __version__}
    return {**host, "mujoco_version": mujoco.__version__, **fields}


def other_mujoco(header: dict[str, Any]) -> list[str]:
    """The MuJoCo versions of a store's earlier sessions that differ from this process's."""
    import mujoco

    seen = {str(s["mujoco_version"]) for s in header.get("sessions", [])[:-1] if "mujoco_version" in s}
    return sorted(seen - {mujoco.__version__})


def disk_usage(path: Path) -> tuple[int, int]:
    """(bytes in files, bytes allocated on disk) under ``path``."""
    size = alloc = 0
    for root, _, files in os.walk(path):
        for name in files:
            st = os.stat(os.path.join(root, name))
            size += st.st_size
            alloc += st.st_blocks * 512
    return size, alloc
