"""The stage machinery of ``vbes reproduce``: a stage, the run it belongs to, and the records.

Each stage writes ``stages/<name>.json`` with the digest of its inputs (its configs and the
digests of the stages it reads); a rerun skips a stage whose record matches and whose outputs
exist.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

from vbes.files import atomic_write_bytes

if TYPE_CHECKING:
    from vbes.pipeline.scales import Scale

S = TypeVar("S", bound="Stage")


def digest(value: Any) -> str:
    """A short hash of a JSON-able value (keys sorted, so their order does not count)."""
    return hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()[:16]


class Pipeline:
    """Runs stages, skipping those whose recorded digest matches."""

    def __init__(self, out: Path):
        self.out = out
        self.records: dict[str, dict[str, Any]] = {}

    def stage(self, name: str, inputs: Any, outputs: list[Path], run: Callable[[], Any]) -> Any:
        path = self.out / "stages" / f"{name}.json"
        key = digest(inputs)
        if path.is_file():
            record = json.loads(path.read_text())
            if record.get("digest") == key and all(p.exists() for p in outputs):
                print(f"[reproduce] {name}: up to date, skipped ({path})")
                self.records[name] = record
                return record.get("result")
        print(f"[reproduce] {name}: running")
        start = time.perf_counter()
        result = run()
        record = {"digest": key, "inputs": inputs, "result": result, "seconds": round(time.perf_counter() - start, 1)}
        atomic_write_bytes(path, json.dumps(record, indent=1, default=str).encode())
        self.records[name] = record
        print(f"[reproduce] {name}: done in {record['seconds']:.0f} s")
        return result


@dataclass
class Context:
    """One run of the pipeline: what it makes, where, how, and the stages done so far."""

    task: str
    scale: Scale
    out: Path
    """The run folder, absolute: the stage records hold paths under it."""
    pipeline: Pipeline
    workers: int | None = None
    backend: str = "local"
    ray_address: str | None = None
    progress: bool = True
    done: dict[str, Stage] = field(default_factory=dict)

    @property
    def baselines_dir(self) -> Path:
        return self.out / "baselines"

    @property
    def report_dir(self) -> Path:
        return self.out / "report"

    def get(self, stage: type[S]) -> S:
        """The finished (run or skipped) stage of that class, for its configs and outputs."""
        found = self.done[stage.name]
        assert isinstance(found, stage)
        return found

    def digest(self, stage: type[Stage]) -> str:
        """The recorded digest of a finished stage: a later stage's inputs name it."""
        return self.pipeline.records[stage.name]["digest"]

    def run(self, stage: type[Stage]) -> Any:
        """Set up ``stage`` for this run, run it unless its record is up to date, and keep it."""
        made = stage(self)
        result = made() if not made.recorded else self.pipeline.stage(made.name, made.inputs, made.outputs, made)
        self.done[made.name] = made
        return result


class Stage:
    """One step of the pipeline. A subclass builds its configs and output paths from the
    context (and earlier stages) in ``__init__``, where later stages read them, and sets there
    ``inputs``, what its digest covers (its configs and the digests of the stages it reads), and
    ``outputs``, what must exist for a matching record to skip it."""

    name: ClassVar[str]
    recorded: ClassVar[bool] = True
    """Whether the stage keeps a record and is skipped when it matches (False: always runs)."""
    inputs: Any = {}
    outputs: list[Path] = []

    def __init__(self, ctx: Context):
        self.ctx = ctx

    def __call__(self) -> Any:
        """The work; its JSON-able result goes into the record."""
        raise NotImplementedError
