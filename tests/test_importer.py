"""Mesh import: normalisation, rejection with reasons, round trip into catalogues and the env."""

from __future__ import annotations

import json
import os
import shutil

import gymnasium as gym
import numpy as np
import pytest
import trimesh

from helpers import inside_pieces
from vbes.cli import main
from vbes.config import ConfigError
from vbes.objects.catalogue import CatalogueConfig, build_catalogue
from vbes.objects.importer import ImportConfig, import_meshes, load_imported, read_manifest
from vbes.sim import ENV_IDS
from vbes.sim.settle import SettleCheck


@pytest.fixture(scope="module")
def mesh_dir(tmp_path_factory):
    """A folder like a user's: two categories of good meshes in three formats, and broken files."""
    root = tmp_path_factory.mktemp("meshes")
    (root / "box").mkdir()
    (root / "tube").mkdir()
    trimesh.creation.box(extents=(60.0, 40.0, 30.0)).export(root / "box" / "brick_mm.stl")  # millimetres
    trimesh.creation.box(extents=(0.12, 0.05, 0.03)).export(root / "box" / "slab.ply")
    # ShapeNet style: y up, unit size; a tall cylinder along y
    tube = trimesh.creation.cylinder(radius=0.1, height=0.9, sections=24)
    tube.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    tube.export(root / "tube" / "tall.obj")
    trimesh.creation.annulus(r_min=0.3, r_max=0.5, height=0.4).export(root / "tube" / "ring.glb")
    # broken ones
    (root / "tube" / "empty.obj").write_text("# nothing here\n")
    (root / "tube" / "garbage.stl").write_bytes(b"\x00\x01 not a mesh at all" * 3)
    (root / "tube" / "nan.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv nan 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    plane = trimesh.Trimesh(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 0]], [[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]]
    )
    plane.export(root / "tube" / "flat.obj")
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.1)
    keep = sphere.triangles_center[:, 2] > -0.02  # an open bowl-like surface with a large hole
    trimesh.Trimesh(sphere.vertices, sphere.faces[keep]).export(root / "tube" / "open.obj")
    return root


@pytest.fixture(scope="module")
def imported(mesh_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("sets") / "mine"
    return import_meshes(mesh_dir, out, ImportConfig(), validator=SettleCheck())


def test_good_meshes_are_imported_normalised(imported):
    names = {e["name"]: e for e in imported.accepted}
    assert set(names) == {"box-brick_mm", "box-slab", "tube-tall", "tube-ring", "tube-open"}
    assert names["tube-open"]["remeshed"] and not names["tube-ring"]["remeshed"]
    objs = {o.name: o for o in load_imported(imported.out)}
    brick = objs["box-brick_mm"]
    # 60 mm file units -> 6 cm, then scaled up into the default 8-25 cm size range
    assert brick.extents == pytest.approx([0.08, 0.08 * 40 / 60, 0.08 * 30 / 60], rel=1e-6)
    assert names["box-brick_mm"]["scale"] == pytest.approx(0.08 / 60)
    slab = objs["box-slab"]
    assert slab.extents.max() == pytest.approx(0.12) and slab.extents[2] == pytest.approx(0.03)
    for obj in objs.values():
        if obj.name != "tube-open":  # remeshed: its collision solid rests on z = 0 (below)
            assert obj.vertices[:, 2].min() == pytest.approx(0.0, abs=1e-9)
        assert np.allclose((obj.vertices.min(0) + obj.vertices.max(0))[:2] / 2, 0, atol=1e-9)
    ring = objs["tube-ring"]
    assert len(ring.collision) > 1  # concave: decomposed
    # the open hemisphere is closed by remeshing for collision but drawn as it was: a shell
    # whose cavity stays empty, resting on the table with its collision pieces
    shell = objs["tube-open"]
    assert len(shell.faces) == 198 and len(shell.collision) > 1
    lowest = min(v[:, 2].min() for v, _ in shell.collision)
    assert lowest == pytest.approx(0.0, abs=1e-7)
    cavity = np.array([[0.0, 0.0, shell.extents[2] * 0.8]])
    assert not inside_pieces(shell, cavity)[0]


def test_up_axis_and_resting_face(mesh_dir, tmp_path):
    # as +z the y-up cylinder lies on its side; declared +y it stands (and rests on its end)
    lying = import_meshes(mesh_dir, tmp_path / "z", ImportConfig(rest="as-is"))
    standing = import_meshes(mesh_dir, tmp_path / "y", ImportConfig(up_axis="+y"))
    ext_lying = {o.name: o.extents for o in load_imported(lying.out)}["tube-tall"]
    ext_standing = {o.name: o.extents for o in load_imported(standing.out)}["tube-tall"]
    assert np.argmax(ext_lying) == 1 and np.argmax(ext_standing) == 2
    assert ext_standing[2] == pytest.approx(0.25)  # 0.9 m file size clamps to the range top


def test_broken_meshes_are_rejected_with_a_reason_naming_the_file(imported):
    reasons = {r["source"].rsplit("/", 1)[-1]: r["reason"] for r in imported.rejected}
    assert set(reasons) == {"empty.obj", "garbage.stl", "nan.obj", "flat.obj"}
    for name, reason in reasons.items():
        assert name in reason and "\n" not in reason
    assert "empty mesh" in reasons["empty.obj"] or "unreadable" in reasons["empty.obj"]
    assert "unreadable" in reasons["garbage.stl"] or "empty" in reasons["garbage.stl"]
    assert "NaN" in reasons["nan.obj"]
    assert "zero volume" in reasons["flat.obj"]
    manifest = json.loads((imported.out / "manifest.json").read_text())
    assert len(manifest["rejected"]) == 4 and len(manifest["objects"]) == 5


def test_open_meshes_are_rejected_when_remeshing_is_off(mesh_dir, tmp_path):
    report = import_meshes(mesh_dir, tmp_path / "strict", ImportConfig(remesh_open=False))
    reasons = {r["source"].rsplit("/", 1)[-1]: r["reason"] for r in report.rejected}
    assert "open surface" in reasons["open.obj"] and "open.obj" in reasons["open.obj"]


def test_imported_sets_join_catalogues_and_run_in_the_env(imported):
    config = CatalogueConfig(
        name="mixed", categories=("can",), objects=2, test_objects=1, imported=(str(imported.out),)
    )
    cat = build_catalogue(config, workers=1)
    assert {o.category for o in cat.objects.values()} == {"can", "box", "tube"}
    assert {cat.split[n] for n in cat.objects if cat.category_of[n] == "box"} == {"train", "test"}
    obj, tilt = cat.instantiate(cat.configurations["test"][0])
    env = gym.make(ENV_IDS["push"])
    _, info = env.reset(seed=0, options={"object": obj, "object_tilt": tilt})
    assert info["object"] == obj.name
    env.close()


def test_absurd_sizes_and_bad_options(mesh_dir, tmp_path):
    tiny = tmp_path / "tiny"
    tiny.mkdir()
    trimesh.creation.box(extents=(1e-4, 1e-4, 1e-4)).export(tiny / "speck.stl")
    report = import_meshes(tiny, tmp_path / "out", ImportConfig(units="m"))
    assert report.accepted == [] and "absurd size" in report.rejected[0]["reason"]
    with pytest.raises(ConfigError, match=r"import\.size_range"):
        import_meshes(mesh_dir, tmp_path / "o2", ImportConfig(size_range=(0.3, 0.1)))
    assert not (tmp_path / "out").exists()  # nothing accepted: nothing written
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="no mesh files"):
        import_meshes(tmp_path / "empty", tmp_path / "o3")
    with pytest.raises(ConfigError, match=r"manifest\.json: missing"):
        read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text(json.dumps({"version": 1, "objects": [{"name": "a"}]}))
    with pytest.raises(ConfigError, match=r"objects\[0\].category"):
        read_manifest(tmp_path)


def test_import_cli(mesh_dir, tmp_path, capsys):
    assert main(["objects", "import", str(mesh_dir), "--out", str(tmp_path / "set"), "--no-validate"]) == 0
    out = capsys.readouterr().out
    assert "5 imported, 4 rejected" in out and "NaN" in out
    assert main(["objects", "import", str(tmp_path / "nope"), "--out", str(tmp_path / "x")]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


KIND_MARKER = ".vbes-output"


def _tree(root):
    """Every path under ``root`` with its bytes (None for folders) and permission bits."""
    return {
        str(p.relative_to(root)): (None if p.is_dir() else p.read_bytes(), p.stat().st_mode & 0o777)
        for p in sorted(root.rglob("*"))
    }


@pytest.fixture
def box_dir(tmp_path):
    """One small good mesh (a convex box: cheap to decompose)."""
    src = tmp_path / "src_box"
    src.mkdir()
    trimesh.creation.box(extents=(0.1, 0.06, 0.04)).export(src / "brick.stl")
    return src


def _flat_dir(tmp_path):
    """Only flat meshes: a single triangle and a tilted square (not axis-aligned)."""
    src = tmp_path / "src_flat"
    src.mkdir()
    (src / "tri.obj").write_text("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nf 1 2 3\n")
    tilt = trimesh.transformations.rotation_matrix(0.7, [1, 1, 0])
    square = trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]], [[0, 1, 2], [0, 2, 3]])
    square.apply_transform(tilt)
    square.export(src / "square.obj")
    return src


def _import(src, out, *extra):
    return main(["objects", "import", str(src), "--out", str(out), "--no-validate", *extra])


def test_all_rejected_import_keeps_the_previous_set(box_dir, tmp_path, capsys):
    out = tmp_path / "sets" / "mine"
    assert _import(box_dir, out) == 0
    before, siblings = _tree(out), sorted(p.name for p in out.parent.iterdir())
    assert {"manifest.json", "objects/misc-brick.npz"} <= set(before)
    capsys.readouterr()
    assert _import(_flat_dir(tmp_path), out) == 1
    printed = capsys.readouterr().out
    assert _tree(out) == before
    assert sorted(p.name for p in out.parent.iterdir()) == siblings  # no staging folder left
    assert "tri.obj: flat mesh: its only face is a single triangle (zero volume)" in printed
    assert f"0 imported, 2 rejected -> nothing written, {out} left as it was" in printed


def test_all_rejected_import_creates_nothing(tmp_path):
    report = import_meshes(_flat_dir(tmp_path), tmp_path / "new")
    assert not report.written and report.accepted == [] and len(report.rejected) == 2
    assert not (tmp_path / "new").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["src_flat"]


def test_flat_meshes_are_named_flat(tmp_path):
    report = import_meshes(_flat_dir(tmp_path), tmp_path / "out")
    reasons = {r["source"].rsplit("/", 1)[-1]: r["reason"] for r in report.rejected}
    src = tmp_path / "src_flat"
    assert reasons == {
        "square.obj": f"{src / 'square.obj'}: flat mesh: all 2 faces lie in one plane (zero volume); "
        "an object needs thickness",
        "tri.obj": f"{src / 'tri.obj'}: flat mesh: its only face is a single triangle (zero volume); "
        "an object needs thickness",
    }


def test_out_holding_a_data_store_is_refused_unless_overwrite(box_dir, tmp_path, capsys):
    store = tmp_path / "store"
    (store / "obs" / "c").mkdir(parents=True)
    (store / "zarr.json").write_text(json.dumps({"attributes": {"vbes_data": {}}}))
    (store / "obs" / "c" / "0").write_bytes(b"\x01\x02chunk")
    before = _tree(store)
    assert _import(box_dir, store) == 2
    err = capsys.readouterr().err
    assert err.startswith("vbes: error: --out ") and "--overwrite" in err and err.count("\n") == 1
    assert _tree(store) == before
    assert _import(box_dir, store, "--overwrite") == 0
    assert sorted(p.name for p in store.iterdir()) == [KIND_MARKER, "manifest.json", "objects"]
    assert [e["name"] for e in read_manifest(store)] == ["misc-brick"]
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_regular_file_as_out_is_refused(box_dir, tmp_path, capsys):
    target = tmp_path / "notes.txt"
    target.write_text("keep me\n")
    assert _import(box_dir, target) == 2
    assert "is a file" in capsys.readouterr().err
    assert target.is_file() and target.read_text() == "keep me\n"


def test_reimport_over_its_own_set_needs_no_overwrite(box_dir, tmp_path):
    out = tmp_path / "mine"
    assert _import(box_dir, out) == 0
    assert (out / KIND_MARKER).read_text() == "imported object set\n"
    (out / "objects" / "stale.npz").write_bytes(b"old")
    assert _import(box_dir, out) == 0
    assert not (out / "objects" / "stale.npz").exists()  # replaced as a whole, not merged
    (out / KIND_MARKER).unlink()  # a set written before markers existed: known by its manifest
    assert _import(box_dir, out) == 0
    assert [e["name"] for e in read_manifest(out)] == ["misc-brick"]


def test_imported_sets_are_world_readable(box_dir, tmp_path):
    old = os.umask(0o077)
    try:
        assert _import(box_dir, tmp_path / "mine") == 0
    finally:
        os.umask(old)
    modes = {k: m for k, (data, m) in _tree(tmp_path / "mine").items()}
    assert (tmp_path / "mine").stat().st_mode & 0o777 == 0o755
    assert modes == {
        KIND_MARKER: 0o644,
        "manifest.json": 0o644,
        "objects": 0o755,
        "objects/misc-brick.npz": 0o644,
    }


def test_units_auto_says_what_it_took(tmp_path, capsys):
    src = tmp_path / "big"
    src.mkdir()
    trimesh.creation.box(extents=(100.0, 100.0, 100.0)).export(src / "cube.stl")
    assert _import(src, tmp_path / "auto") == 0
    printed = capsys.readouterr().out
    assert "units auto: took it as mm (largest extent 100.0 -> 0.100 m)" in printed
    (entry,) = read_manifest(tmp_path / "auto")
    assert (entry["units"], entry["units_auto"], entry["file_extent"]) == ("mm", True, pytest.approx(100.0))
    assert _import(src, tmp_path / "given", "--units", "mm") == 0
    assert "units auto" not in capsys.readouterr().out
    (entry,) = read_manifest(tmp_path / "given")
    assert (entry["units"], entry["units_auto"]) == ("mm", False)
    assert _import(src, tmp_path / "metres", "--units", "m") == 1  # a real 100 m cube is absurd
    assert "absurd size 100 m" in capsys.readouterr().out


def _error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("vbes: error: ") and "\n" not in err, err
    return err


def test_reimport_refuses_a_set_holding_what_an_import_does_not_write(box_dir, tmp_path, capsys):
    out = tmp_path / "imp"
    assert _import(box_dir, out) == 0
    capsys.readouterr()
    (out / "sources" / "box").mkdir(parents=True)
    (out / "sources" / "box" / "b1.stl").write_bytes((box_dir / "brick.stl").read_bytes())
    (out / "NOTES.md").write_text("n\n")
    before = _tree(out)
    # its own sources inside it: never, even with --overwrite
    for extra in ([], ["--overwrite"]):
        assert _import(out / "sources", out, *extra) == 2
        assert f"--out {out}: holds the input {out / 'sources'}" in _error(capsys)
    # other files beside the set: refused naming the first, unless --overwrite
    assert _import(box_dir, out) == 2
    err = _error(capsys)
    assert f"--out {out}: holds NOTES.md, which an import does not write" in err and "--overwrite" in err
    (out / "NOTES.md").unlink()
    assert _import(box_dir, out) == 2
    assert "holds sources, which" in _error(capsys)
    (out / "NOTES.md").write_text("n\n")
    assert _tree(out) == before
    shutil.rmtree(out / "sources")
    (out / "NOTES.md").unlink()
    (out / "objects" / "mine.txt").write_text("mine")
    assert _import(box_dir, out) == 2
    assert "holds objects/mine.txt, which" in _error(capsys)
    assert (out / "objects" / "mine.txt").read_text() == "mine"
    assert _import(box_dir, out, "--overwrite") == 0
    assert sorted(_tree(out)) == [KIND_MARKER, "manifest.json", "objects", "objects/misc-brick.npz"]
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_out_overlapping_the_source_or_the_working_folder_is_always_refused(tmp_path, capsys, monkeypatch):
    top = tmp_path / "m"
    (top / "meshes").mkdir(parents=True)
    trimesh.creation.box(extents=(0.1, 0.06, 0.04)).export(top / "meshes" / "brick.stl")
    link = tmp_path / "link"
    link.symlink_to(top / "meshes")
    before = _tree(tmp_path)
    src = top / "meshes"
    cases = [
        (src, top, f"--out {top}: holds the input {src}"),
        (src, src, f"--out {src}: is the input {src}"),
        (src, src / "set", f"--out {src / 'set'}: lies inside the input {src}"),
        (src, link, f"--out {link}: is the input {src}"),  # a symlink to it
        (link, top / "x" / ".." / "meshes", "is the input"),
    ]
    for source, out, message in cases:
        for extra in ([], ["--overwrite"]):
            assert _import(source, out, *extra) == 2
            assert message in _error(capsys)
    monkeypatch.chdir(top)
    for out, message in (
        (top, f"--out {top}: is the working folder {top.resolve()}"),
        (".", f"--out .: is the working folder {top.resolve()}"),
        ("..", f"--out ..: holds the working folder {top.resolve()}"),
        ("/", "--out /: holds the working folder"),
        ("meshes/..", "--out meshes/..: is the working folder"),
    ):
        assert _import("meshes", out, "--overwrite") == 2
        assert message in _error(capsys)
    assert _tree(tmp_path) == before
    # relative and dotted --out that is none of those: imported where it names
    assert _import("meshes", "nope/../sets/../mine") == 0
    assert [e["name"] for e in read_manifest(top / "mine")] == ["misc-brick"]


def test_out_inside_a_data_store_is_refused_even_with_overwrite(box_dir, tmp_path, capsys):
    store = tmp_path / "store"
    (store / "obs").mkdir(parents=True)
    (store / "zarr.json").write_text(json.dumps({"attributes": {"vbes_data": {}}}))
    before = _tree(store)
    for out in (store / "obs", store / "new"):
        assert _import(box_dir, out, "--overwrite") == 2
        assert f"--out {out}: lies inside the data store {store}" in _error(capsys)
    assert _tree(store) == before
