"""System errors and --out guards of the command line: one line on stderr, never a traceback."""

import errno
import os
import shutil
import subprocess
import sys
import tempfile
import types
from pathlib import Path

import pytest

from vbes import cli
from vbes.commands import demo, errors, library, objects
from vbes.commands.evaluation import is_report
from vbes.config import ConfigError
from vbes.files import MARKER, claim_folder, output_kind
from vbes.pipeline.reproduce import is_reproduce_run

VBES = Path(sys.executable).with_name("vbes")


def one_line(err: str) -> str:
    """The single line of ``err`` (asserting there is one, from vbes, with no traceback)."""
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vbes: "), err
    return lines[0]


def snapshot(path: Path) -> dict[str, bytes | None]:
    """Every entry under ``path`` with its content (None for folders)."""
    return {str(p.relative_to(path)): (p.read_bytes() if p.is_file() else None) for p in path.rglob("*")}


@pytest.fixture
def store(tmp_path: Path) -> Path:
    """A folder that looks like a data store."""
    path = tmp_path / "store"
    (path / "scenes" / "c" / "0").mkdir(parents=True)
    (path / "zarr.json").write_text('{"attributes": {"vbes_data": {}}}')
    (path / "scenes" / "c" / "0" / "0").write_bytes(b"chunk")
    return path


GUARDED = {
    "scenes": ["scenes"],
    "objects build": ["objects", "build", "grasp-tiny"],
    "library evaluate": ["library", "evaluate", "grasp-30"],
    "library train-push": ["library", "train-push"],
    "library train-push-library": ["library", "train-push-library"],
    "library zoo retrain": ["library", "zoo", "retrain", "generalist"],
    "evaluate": ["evaluate"],
    "reproduce": ["reproduce"],
    "demo": ["demo"],
}


@pytest.mark.parametrize("command", list(GUARDED))
def test_out_that_is_a_store_or_a_file_is_refused(command, store, tmp_path, capsys):
    before = snapshot(store)
    assert cli.main([*GUARDED[command], "--out", str(store)]) == 2
    line = one_line(capsys.readouterr().err)
    assert line.startswith("vbes: error: --out ") and "--overwrite" in line
    assert snapshot(store) == before and not (store / MARKER).exists()

    file = tmp_path / "notes.txt"
    file.write_text("mine")
    assert cli.main([*GUARDED[command], "--out", str(file)]) == 2
    assert "is a file" in one_line(capsys.readouterr().err)
    assert file.read_text() == "mine"


def fake_scenes(monkeypatch) -> list:
    """Stand in for the scenes run (no simulation); the calls it got."""
    calls: list = []
    demo = types.SimpleNamespace(run_demo=lambda out, seed, tasks: calls.append(out) or [])
    monkeypatch.setitem(sys.modules, "vbes.workflows.scene_check", demo)
    return calls


def test_out_made_before_markers_is_accepted_and_marked(tmp_path, monkeypatch, capsys):
    calls = fake_scenes(monkeypatch)
    old = tmp_path / "scenes"
    (old / "grasp").mkdir(parents=True)
    (old / "summary.json").write_text("[]")
    assert cli.main(["scenes", "--out", str(old)]) == 0
    assert calls == [old] and output_kind(old) == "scene check" and (old / "summary.json").read_text() == "[]"
    assert cli.main(["scenes", "--out", str(old)]) == 0  # marked: accepted again


def test_overwrite_accepts_another_folder(store, monkeypatch, capsys):
    calls = fake_scenes(monkeypatch)
    assert cli.main(["scenes", "--out", str(store), "--overwrite"]) == 0
    assert calls == [store] and output_kind(store) == "scene check"


def test_another_kind_of_output_is_refused(tmp_path, monkeypatch, capsys):
    fake_scenes(monkeypatch)
    out = tmp_path / "o"
    assert cli.main(["scenes", "--out", str(out)]) == 0
    assert cli.main(["library", "evaluate", "grasp-30", "--out", str(out)]) == 2
    assert (
        "holds vbes output of another kind (scene check), not this command's output (library evaluation)"
        in one_line(capsys.readouterr().err)
    )


def test_recognise_rules_of_unmarked_outputs(tmp_path):
    """Each command's folders from before markers are accepted; a data store never is."""

    def folder(name: str, files: list[str]) -> Path:
        for f in files:
            (tmp_path / name / f).parent.mkdir(parents=True, exist_ok=True)
            (tmp_path / name / f).write_text("x")
        return tmp_path / name

    def accepted(path: Path, recognise) -> bool:
        try:
            claim_folder(path, "k", recognise=recognise)
        except ConfigError:
            return False
        return True

    cases = [
        (objects.object_summaries, ["grasp-tiny/catalogue.json", "gallery.png"], ["grasp-tiny/other.json"]),
        (library.library_evaluations, ["grasp-30-grasp-tiny-train/success.csv"], ["notes.txt"]),
        (library.push_runs, ["generalist/config.json", "generalist/curve.csv", "library.json"], ["x/curve.csv"]),
        (is_report, ["rollouts/header.json"], ["rollouts.txt"]),
        (is_report, ["table.md", "summary.json", "index.html"], ["table.md"]),
        (is_reproduce_run, ["stages/objects.json", "library.json", "data/x"], ["stages/a.json", "mine.txt"]),
        (demo.reproduce_runs, ["grasp-tiny/stages/objects.json"], ["grasp-tiny/other"]),
    ]
    for i, (recognise, good, bad) in enumerate(cases):
        assert accepted(folder(f"good{i}", good), recognise), (recognise, good)
        assert not accepted(folder(f"bad{i}", bad), recognise), (recognise, bad)
        assert not accepted(folder(f"store{i}", [*good, "zarr.json"]), recognise), (recognise, "store")


def test_out_under_a_regular_file_is_one_line_and_status_1(tmp_path, capsys):
    file = tmp_path / "file"
    file.write_text("")
    assert cli.main(["scenes", "--out", str(file / "x")]) == 1
    assert one_line(capsys.readouterr().err) == f"vbes: scenes: {file / 'x'}: Not a directory"


def test_debug_raises_with_the_traceback(tmp_path, store):
    file = tmp_path / "file"
    file.write_text("")
    with pytest.raises(NotADirectoryError):
        cli.main(["--debug", "scenes", "--out", str(file / "x")])
    with pytest.raises(ConfigError):
        cli.main(["--debug", "scenes", "--out", str(store)])


@pytest.mark.parametrize("wrapped", [False, True], ids=["direct", "raised-from"])
def test_full_disk_is_one_line_and_status_1(tmp_path, monkeypatch, capsys, wrapped):
    def full(path, data, fsync=False):
        err = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        if wrapped:  # e.g. a worker's error re-raised by the pool
            raise RuntimeError("a worker failed") from err
        raise err

    import vbes.behaviors.base

    monkeypatch.setattr(vbes.behaviors.base, "atomic_write_bytes", full)
    out = tmp_path / "lib.json"
    assert cli.main(["library", "show", "grasp-30", "--save", str(out)]) == 1
    assert one_line(capsys.readouterr().err) == f"vbes: library show: {out}: No space left on device"
    assert not out.exists()


def test_the_line_names_the_command_and_the_file_the_user_named():
    parser = cli.build_parser()
    args = parser.parse_args(["data", "info", "x"])
    assert errors.command_words(parser, args) == ["data", "info"]
    partial = PermissionError(errno.EACCES, "Permission denied", "/d/.lib.json.k3j_x9a2.partial")
    assert errors.os_error_line(["library", "show"], partial) == "vbes: library show: /d/lib.json: Permission denied"
    staging = OSError(errno.EROFS, "Read-only file system", "/d/.out.staging-ab12cd34")
    assert errors.os_error_line(["scenes"], staging) == "vbes: scenes: /d/out: Read-only file system"
    assert errors.os_error_line(["x"], OSError("no file\nat all")) == "vbes: x: no file at all"


def test_unwritable_folder_is_one_line_and_status_1():
    """A read-only folder as --out. Root writes anywhere, so as root the command runs without
    the capabilities that override file permissions (setpriv, util-linux: Essential on Debian);
    any other user meets the folder's mode as it is."""
    prefix: list[str] = []
    if os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        assert setpriv is not None, "setpriv (util-linux) is needed to drop root's permission override"
        prefix = [setpriv, "--bounding-set=-dac_override,-dac_read_search"]
    base = Path(tempfile.mkdtemp(prefix="vbes-ro-"))
    try:
        ro = base / "ro"
        ro.mkdir(mode=0o555)
        ro.chmod(0o555)
        env = {**os.environ, "MUJOCO_GL": "egl"}
        res = subprocess.run(
            [*prefix, str(VBES), "scenes", "--out", str(ro / "x")], env=env, cwd=base, capture_output=True, text=True
        )
        assert res.returncode == 1, res.stderr
        assert one_line(res.stderr) == f"vbes: scenes: {ro / 'x'}: Permission denied"
        assert not list(ro.iterdir())
    finally:
        ro.chmod(0o755)
        shutil.rmtree(base)


def test_stdout_closed_early_ends_quietly_with_status_1():
    read, write = os.pipe()
    os.close(read)  # `vbes objects list --families | head -0`: every write meets a closed pipe
    try:
        res = subprocess.run([str(VBES), "objects", "list", "--families"], stdout=write, stderr=subprocess.PIPE)
    finally:
        os.close(write)
    assert res.returncode == 1 and res.stderr == b""
