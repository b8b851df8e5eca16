"""Fault injection on a tiny store: every kind of chunk deleted, truncated or altered is found by
``vbes data verify``, refused by every reader (never read as zeros) and repaired by running the
collection again, which ends byte-identical to the undamaged store.

The store: push-tiny, 2 scripted pushers, one per scene, 2 configurations per split (4 scenes),
a 3-camera 64 x 64 rig.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from vbes.behaviors.base import BehaviorSpec, LibrarySpec
from vbes.behaviors.library import library_spec
from vbes.cli import main
from vbes.config import ConfigError
from vbes.data import CollectConfig, SceneDataset, SceneStore
from vbes.data.collect import collect
from vbes.data.inspect import info, show
from vbes.data.schema import COMMITTED, DIGEST

RIG = {"cameras": {"azimuths_deg": [0, 120, 240], "elevations_deg": [40], "width": 64, "height": 64}}
FAULTS = ("delete", "truncate", "alter")


@pytest.fixture(scope="module")
def config(tmp_path_factory) -> CollectConfig:
    d = tmp_path_factory.mktemp("integrity-config")
    LibrarySpec("push-2", "push", library_spec("push-scripted").behaviors[:2]).save(d / "push-2.json")
    return CollectConfig(
        catalogue="push-tiny",
        library=str(d / "push-2.json"),
        split="all",
        behaviors_per_scene=1,
        max_configurations=2,
        env=RIG,
    )


@pytest.fixture(scope="module")
def clean(tmp_path_factory, config) -> Path:
    out = tmp_path_factory.mktemp("integrity") / "store"
    report = collect(config, out, workers=1, progress=False)
    assert report.new_scenes == 4
    return out


def _kinds(store: Path) -> list[tuple[str, int | None, Path]]:
    """Every kind of chunk file of the store: (array, scene or None for store-wide, file)."""
    st = SceneStore.open(store)
    n = len(st.committed)
    out: list[tuple[str, int | None, Path]] = []
    scene_arrays = [s.name for s in st.result_specs()] + [DIGEST]
    for i, name in enumerate(scene_arrays):
        out.append((name, i % n, st.chunk_file(name, i % n)))
    for name, spec in st.specs.items():
        if spec.plan:
            chunk = next(p for p in (store / name).iterdir() if p.name != "zarr.json")
            out.append((name, None, chunk))
    out.append(("scenes/rgb", None, store / "scenes" / "rgb" / "zarr.json"))  # array and group metadata
    out.append(("trials/success", None, store / "trials" / "success" / "zarr.json"))
    out.append(("scenes", None, store / "scenes" / "zarr.json"))
    return out


def _damage(path: Path, fault: str) -> None:
    data = path.read_bytes()
    if fault == "delete":
        path.unlink()
    elif fault == "truncate":
        path.write_bytes(data[: len(data) // 2])
    else:  # one byte changed, size kept
        i = len(data) // 2
        path.write_bytes(data[:i] + bytes([data[i] ^ 0x5A]) + data[i + 1 :])


def _files(store: Path) -> dict[str, bytes]:
    """Every file of a store by relative path; the root header without its session log."""
    out = {str(p.relative_to(store)): p.read_bytes() for p in sorted(store.rglob("*")) if p.is_file()}
    meta = json.loads(out.pop("zarr.json"))
    meta["attributes"]["vbes_data"].pop("sessions")
    out["zarr.json"] = json.dumps(meta, sort_keys=True).encode()
    return out


def _readers_refuse(store: Path, scene: int | None) -> dict[str, bool]:
    """Which readers refuse the damaged store (a ConfigError): True for each that does."""

    def refuses(fn) -> bool:
        try:
            fn()
        except ConfigError:
            return True
        return False

    def every_item() -> None:
        ds = SceneDataset(store, views=None)
        for i in range(len(ds)):
            ds[i]

    shown = scene if scene is not None else 0
    return {
        "info": refuses(lambda: info(store)),
        "show": refuses(lambda: show(store, shown, store.parent / "scene.png")),
        "dataset": refuses(every_item),
    }


#: Result arrays each reader checks in full when it reads them (the rest by size only).
FULLY_READ = {
    "info": {"trials/success", "trials/blowup"},
    "dataset": {"scenes/rgb", "scenes/depth", "scenes/intrinsics", "scenes/world_T_cam", "scenes/box_center"}
    | {"scenes/box_half_extents", "trials/success"},
}


def _must_refuse(reader: str, name: str, scene: int | None, fault: str) -> bool:
    """Store-wide damage and a missing or cut chunk stop every reader; an altered chunk (same size)
    stops the readers that read it (``show`` checks its whole scene). No reader reads zeros."""
    if reader == "show" or scene is None or fault != "alter" or name == DIGEST:
        return True
    return name in FULLY_READ[reader]


def test_every_fault_is_found_refused_and_repaired(clean, config, tmp_path, capsys):
    """For each chunk kind x fault: verify lists it, the readers refuse it, and one collection per
    fault repairs every kind at once, byte for byte. ``VBES_FAULT_TABLE=1`` prints the table."""
    reference = _files(clean)
    kinds = _kinds(clean)
    assert len(kinds) == 14 + 12 + 3  # 13 result arrays + digest, 11 plan arrays + commit record, metadata
    table = []
    for fault in FAULTS:
        damaged = tmp_path / fault / "store"
        shutil.copytree(clean, damaged)
        cases = []
        for name, scene, path in kinds:
            label = f"{name}/zarr.json" if path.name == "zarr.json" else name
            one = tmp_path / fault / "one" / "store"
            shutil.rmtree(one.parent, ignore_errors=True)
            shutil.copytree(clean, one)
            _damage(one / path.relative_to(clean), fault)
            found, _ = SceneStore.open(one, check=False).verify()
            assert any(d.array == name and d.scene == scene for d in found), (fault, name, scene, found)
            refused = _readers_refuse(one, scene)
            must = {r for r in refused if _must_refuse(r, name, scene, fault)}
            assert {r for r, v in refused.items() if v} == must, (fault, name, scene, refused)
            _damage(damaged / path.relative_to(clean), fault)
            cases.append((label, scene, sorted(r for r, v in refused.items() if v)))
        code = main(["data", "verify", str(damaged), "--no-progress"])
        assert code == 1
        report = collect(config, damaged, workers=1, progress=False)
        assert report.repaired, fault
        assert main(["data", "verify", str(damaged), "--no-progress"]) == 0
        after = _files(damaged)
        differ = sorted(k for k in set(after) | set(reference) if after.get(k) != reference.get(k))
        assert not differ, (fault, differ)
        table += [(fault, name, scene, refused, "repaired") for name, scene, refused in cases]
    capsys.readouterr()
    if not os.environ.get("VBES_FAULT_TABLE"):
        return
    with capsys.disabled():
        print(f"\nfault-injection: {len(table)} cases, lost 0")
        for fault, name, scene, refused, outcome in table:
            where = "store-wide" if scene is None else f"scene {scene}"
            print(f"  {fault:<8} {name:<28} {where:<10} refused by {','.join(refused) or '-':<18} {outcome}")


@pytest.mark.parametrize("fault", ["delete", "alter"])
def test_training_refuses_a_damaged_store_in_one_line(clean, tmp_path, capsys, fault):
    """A deleted chunk stops training before its first step; an altered image when it is read."""
    out = tmp_path / "store"
    shutil.copytree(clean, out)
    _damage(out / "scenes" / "rgb" / "c.1.0.0.0.0", fault)
    run = tmp_path / "run"
    argv = ["train", "selector", "--data", str(out), "--preset", "tiny", "--steps", "2", "--out", str(run)]
    assert main([*argv, "--no-progress", "--threads", "1"]) == 2
    err = capsys.readouterr().err.strip()
    problem = "missing" if fault == "delete" else "content differs from its recorded digest"
    assert err.count("\n") == 0 and f"scene 1: scenes/rgb: {problem}" in err, err
    assert not (run / "best.pt").exists()


def test_resume_repairs_without_being_asked_and_reports_it(clean, config, tmp_path, capsys):
    out = tmp_path / "store"
    shutil.copytree(clean, out)
    (out / "trials" / "success" / "c.2.0").unlink()
    assert main(["data", "info", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "scene 2: trials/success: missing" in err and "vbes data verify" in err
    code = main(
        ["collect", "--out", str(out), "--catalogue", "push-tiny", "--library", config.library, "--split", "all"]
        + ["--behaviors-per-scene", "1", "--max-configurations", "2", "--workers", "1", "--no-progress"]
        + ["--env-config", _rig_file(tmp_path)]
    )
    text = capsys.readouterr().out
    assert code == 0 and "repaired 1 damaged piece(s)" in text and "scene 2: trials/success: missing" in text
    assert "4/4 scenes" in text and "this run: 1 scenes" in text
    assert _files(out) == _files(clean)
    sessions = SceneStore.open(out).header["sessions"]
    assert sessions[-1]["repaired"] == ["scene 2: trials/success: missing"]


def _rig_file(tmp_path: Path) -> str:
    path = tmp_path / "rig.json"
    path.write_text(json.dumps(RIG))
    return str(path)


def test_verify_reports_by_scene_and_as_json(clean, tmp_path, capsys):
    out = tmp_path / "store"
    shutil.copytree(clean, out)
    assert main(["data", "verify", str(out), "--no-progress"]) == 0
    assert "4 committed scenes, chunk sizes and digests checked: intact" in capsys.readouterr().out
    _damage(out / "scenes" / "depth" / "c.1.0.0.0", "alter")
    (out / "scenes" / "rgb" / "c.3.0.0.0.0").unlink()
    assert main(["data", "verify", str(out), "--quick", "--no-progress"]) == 1  # sizes only: the deletion
    quick = capsys.readouterr().out
    assert "scene 3: scenes/rgb: missing" in quick and "depth" not in quick
    assert main(["data", "verify", str(out), "--json", "--no-progress"]) == 1
    d = json.loads(capsys.readouterr().out)
    assert d["scenes_checked"] == 4
    assert {(x["scene"], x["array"], x["problem"]) for x in d["damage"]} == {
        (1, "scenes/depth", "content differs from its recorded digest"),
        (3, "scenes/rgb", "missing"),
    }


def test_readers_refuse_a_lost_commit_record_instead_of_reading_zeros(clean, tmp_path):
    out = tmp_path / "store"
    shutil.copytree(clean, out)
    (out / COMMITTED / "c.0").unlink()
    with pytest.raises(ConfigError, match=r"scenes/committed: missing \(the record of which scenes are complete\)"):
        info(out)
    with pytest.raises(ConfigError, match="scenes/committed"):
        SceneDataset(out)


def test_collect_refuses_a_library_whose_kinds_are_for_another_task_before_creating_anything(config, tmp_path):
    grasp = library_spec("grasp-30").behaviors[0]
    push = library_spec("push-scripted").behaviors[0]
    LibrarySpec("mixed", "push", [push, grasp]).save(tmp_path / "mixed.json")
    out = tmp_path / "store"
    with pytest.raises(ConfigError, match=r"behaviors\[1\] \('[^']+'\): kind 'grasp' is for the grasp task"):
        collect(replace(config, library=str(tmp_path / "mixed.json")), out, workers=1, progress=False)
    assert not out.exists()


def test_collect_checks_every_model_file_before_creating_the_store(config, tmp_path):
    missing = BehaviorSpec("learned", "sb3-policy", {"checkpoint": str(tmp_path / "nope" / "policy.zip")})
    LibrarySpec("with-policy", "push", [library_spec("push-scripted").behaviors[0], missing]).save(
        tmp_path / "lib.json"
    )
    (tmp_path / "junk.zip").write_bytes(b"not a policy")
    foreign = replace(missing, params={"checkpoint": str(tmp_path / "junk.zip")})
    LibrarySpec("with-junk", "push", [library_spec("push-scripted").behaviors[0], foreign]).save(tmp_path / "junk.json")
    out = tmp_path / "store"
    with pytest.raises(ConfigError, match="no such policy checkpoint"):
        collect(replace(config, library=str(tmp_path / "lib.json")), out, workers=1, progress=False)
    with pytest.raises(ConfigError, match="not a td3 policy"):
        collect(replace(config, library=str(tmp_path / "junk.json")), out, workers=1, progress=False)
    assert not out.exists()


def test_workers_must_be_positive(config, tmp_path, capsys):
    with pytest.raises(ConfigError, match=r"workers: expected an integer >= 1 \(leave it out for all cores\), got 0"):
        collect(config, tmp_path / "s", workers=0, progress=False)
    assert not (tmp_path / "s").exists()


def test_a_store_of_an_edited_library_is_not_resumed(clean, config, tmp_path):
    """Same behavior names, one parameter changed: the header's library (and its digest) differ."""
    spec = LibrarySpec.load(Path(config.library))
    edited = replace(spec.behaviors[1], params={**spec.behaviors[1].params, "margin": 0.031})
    LibrarySpec(spec.name, spec.task, [spec.behaviors[0], edited]).save(tmp_path / "edited.json")
    out = tmp_path / "store"
    shutil.copytree(clean, out)
    before = _files(out)
    with pytest.raises(ConfigError, match=r"collected with another library spec \(library\.behaviors\[1\]\.params"):
        collect(replace(config, library=str(tmp_path / "edited.json")), out, workers=1, progress=False)
    assert _files(out) == before


def test_stored_digests_match_the_chunk_bytes(clean):
    """The digest rows are the size and BLAKE2b of each result file, independently recomputed."""
    import hashlib

    st = SceneStore.open(clean)
    for scene in st.committed:
        rows = st.array(DIGEST)[scene]
        for (size, h), path in zip(rows, st.chunk_files(scene), strict=True):
            data = path.read_bytes()
            assert int(size) == len(data)
            assert int(h) == int.from_bytes(hashlib.blake2b(data, digest_size=8).digest(), "little")
    assert np.asarray(st.array(DIGEST)[:]).shape == (4, 13, 2)


def test_bench_store_times_checked_against_unchecked_reads(clean):
    from vbes.bench.store import bench_store, format_results

    b = bench_store(str(clean), rounds=1)
    assert b.scenes == 4 and [c.name for c in b.comparisons] == ["item (3 views)", "open"]
    assert all(c.baseline > 0 and c.candidate > 0 for c in b.comparisons)
    text = format_results(b)
    assert "item (3 views)" in text and "MB/s" in text and text.count("x\n") == 2


def test_metadata_altered_but_valid_json_is_found_and_rebuilt(clean, config, tmp_path, capsys):
    """Another byte order or dtype in an array's zarr.json would read as garbage: it is checked
    against the size and hash the store recorded at creation, refused and rebuilt."""
    out = tmp_path / "store"
    shutil.copytree(clean, out)
    meta = out / "scenes" / "box_center" / "zarr.json"
    text = meta.read_text()
    assert '"little"' in text
    meta.write_text(text.replace('"little"', '"big"'))
    found, _ = SceneStore.open(out, check=False).verify()
    assert [str(d) for d in found] == [
        "scenes/box_center: array metadata (zarr.json) is altered "
        "(it differs from the layout the store was created with)"
    ]
    with pytest.raises(ConfigError, match="scenes/box_center: array metadata"):
        SceneDataset(out)
    report = collect(config, out, workers=1, progress=False)
    assert report.repaired and report.new_scenes == 0
    assert _files(out) == _files(clean)


def test_a_header_without_its_fields_is_one_line(clean, tmp_path):
    out = tmp_path / "store"
    shutil.copytree(clean, out)
    (out / "zarr.json").write_text(json.dumps({"attributes": {"vbes_data": {"schema_version": 2}}}))
    with pytest.raises(ConfigError, match=r"zarr.json: the vbes_data header lacks collect, catalogue, library, env"):
        info(out)


def test_file_outputs_never_replace_a_store_header_or_other_files(clean, tmp_path, capsys):
    out = tmp_path / "store"
    shutil.copytree(clean, out)
    before = _files(out)
    notes = tmp_path / "notes.txt"
    notes.write_text("mine")
    cases = [
        (["data", "show", str(out), "--scene", "0", "--out", str(out / "zarr.json")], "lies inside the data store"),
        (["data", "show", str(out), "--scene", "0", "--out", str(notes)], "a .txt file is there"),
        (["data", "show", str(out), "--scene", "0", "--out", str(tmp_path)], "is a folder"),
        (["data", "show", str(out), "--scene", "0", "--columns", "0"], "--columns: expected views per row >= 1"),
        (["library", "show", "push-scripted", "--save", str(out / "zarr.json")], "lies inside the data store"),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and message in err, (argv, err)
    assert _files(out) == before and notes.read_text() == "mine"
    assert main(["data", "show", str(out), "--scene", "0", "--out", str(tmp_path / "scene.png")]) == 0
    assert main(["data", "show", str(out), "--scene", "1", "--out", str(tmp_path / "scene.png")]) == 0  # its own kind


def test_ctrl_c_is_one_line_and_status_130(monkeypatch, capsys):
    import vbes.commands.data as data_commands

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(data_commands, "_cmd_data_info", interrupted)
    assert main(["data", "info", "anywhere"]) == 130
    assert capsys.readouterr().err == "vbes: data info: interrupted\n"
    with pytest.raises(KeyboardInterrupt):
        main(["--debug", "data", "info", "anywhere"])


def test_a_store_path_under_a_file_or_at_the_working_folder_is_one_line(tmp_path, monkeypatch):
    from vbes.data.store import _store_path

    (tmp_path / "afile").write_text("x")
    (tmp_path / "empty").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "empty")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match=r"afile/S: .*afile is a file, not a folder"):
        _store_path(Path("afile/S"))
    for where in (".", str(tmp_path.parent)):
        with pytest.raises(ConfigError, match=r"(is|holds) the working folder"):
            _store_path(Path(where))
    assert _store_path(Path("link")) == (tmp_path / "empty").resolve()  # a link to an empty folder is its target
    assert _store_path(Path("new/store")) == (tmp_path / "new" / "store").resolve()


def test_a_store_of_an_env_config_before_a_new_field_compares_as_its_default():
    from vbes.config import to_dict
    from vbes.data.store import _with_new_defaults, first_difference
    from vbes.sim.env import grasp_config

    now = to_dict(grasp_config())
    before = {**now, "cameras": {k: v for k, v in now["cameras"].items() if k != "noise"}}
    assert first_difference(before, now, "env") is not None  # as written, the new key differs
    assert first_difference(_with_new_defaults("env", before), now, "env") is None
    other = {**before, "cameras": {**before["cameras"], "width": 64}}
    assert "env.cameras.width: 64 in the store, asked 128" in first_difference(
        _with_new_defaults("env", other), now, "env"
    )
