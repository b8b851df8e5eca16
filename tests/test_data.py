"""The interaction-label pipeline: plan, collection (local and killed/resumed), store
refusals, the lazy Dataset contract, and the inspection commands.

Small on purpose: push-tiny with 3 scripted pushers, 2 per scene, a 3-camera 64 x 64 rig
(12 scenes, 24 trials); one grasp test uses the default 30-view rig.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import zarr

from vbes import cli
from vbes.behaviors.base import LibrarySpec
from vbes.behaviors.library import library_spec
from vbes.bench.collect import same_results
from vbes.cli import main
from vbes.commands.data import add_bench, add_commands
from vbes.config import ConfigError
from vbes.data import CollectConfig, SceneDataset, SceneStore, collate
from vbes.data.collect import collect
from vbes.data.inspect import format_info, info, show
from vbes.data.plan import resolve
from vbes.data.schema import layout
from vbes.data.store import SceneEncoder, array_options, chunk_key, make_header
from vbes.files import atomic_write_bytes

SMALL_RIG = {"cameras": {"azimuths_deg": [0, 120, 240], "elevations_deg": [40], "width": 64, "height": 64}}


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("data-config")
    push = library_spec("push-scripted")
    LibrarySpec("push-3", "push", push.behaviors[:3]).save(d / "push-3.json")
    LibrarySpec("push-2", "push", push.behaviors[:2]).save(d / "push-2.json")
    grasp = library_spec("grasp-30")
    LibrarySpec("grasp-2", "grasp", [grasp.behaviors[2], grasp.behaviors[20]]).save(d / "grasp-2.json")
    atomic_write_bytes(d / "rig.json", json.dumps(SMALL_RIG).encode())
    return {"push3": d / "push-3.json", "push2": d / "push-2.json", "grasp2": d / "grasp-2.json", "rig": d / "rig.json"}


@pytest.fixture(scope="module")
def config(files) -> CollectConfig:
    return CollectConfig(
        catalogue="push-tiny", library=str(files["push3"]), split="all", behaviors_per_scene=2, env=SMALL_RIG
    )


@pytest.fixture(scope="module")
def ref(tmp_path_factory, config) -> Path:
    """The uninterrupted 1-worker collection every other run is compared with."""
    out = tmp_path_factory.mktemp("ref") / "store"
    report = collect(config, out, workers=1, progress=False)
    assert (report.new_scenes, report.new_trials) == (12, 24)
    return out


def _copy(store: Path, tmp_path: Path) -> Path:
    dest = tmp_path / "copy"
    shutil.copytree(store, dest)
    return dest


def _committed(path: Path) -> int:
    try:
        return len(SceneStore.open(path).committed)
    except (ConfigError, FileNotFoundError, ValueError, KeyError):
        return 0


def _trial_set(path: Path) -> list[tuple[int, int, int]]:
    st = SceneStore.open(path)
    beh, seed = st.array("trials/behavior")[:], st.array("trials/seed")[:]
    return [(s, int(b), int(k)) for s in st.committed for b, k in zip(beh[s], seed[s], strict=True)]


# ------------------------------------------------------------------ plan
def test_plan_is_a_pure_function_of_the_arguments(config):
    a, b = resolve(config), resolve(config)
    assert a.plan == b.plan and a.digest() == b.digest()
    assert len(a.plan) == 12 and [s.index for s in a.plan] == list(range(12))
    assert [s.split for s in a.plan] == ["train"] * 8 + ["test"] * 4
    for s in a.plan:
        assert len(s.behaviors) == 2 and len(set(s.behaviors)) == 2 and set(s.behaviors) <= {0, 1, 2}
        assert len(set(s.trial_seeds)) == 1  # every behavior of a scene meets the same goal
    other = resolve(CollectConfig(**{**config.__dict__, "seed": 1}))
    assert other.digest() != a.digest()
    reps = resolve(CollectConfig(**{**config.__dict__, "trials_per_behavior": 2, "behaviors_per_scene": None}))
    s = reps.plan[0]
    assert s.behaviors == (0, 1, 2, 0, 1, 2) and len(set(s.trial_seeds)) == 2
    with pytest.raises(ConfigError, match="behaviors_per_scene"):
        resolve(CollectConfig(**{**config.__dict__, "behaviors_per_scene": 4}))


# ------------------------------------------------------------------ collection
def test_two_workers_give_the_same_store_as_one(ref, config, tmp_path):
    out = tmp_path / "two"
    collect(config, out, workers=2, progress=False)
    assert _trial_set(out) == _trial_set(ref)
    assert same_results(ref, out)  # every array, images and labels included
    a, b = SceneDataset(ref), SceneDataset(out)
    np.testing.assert_array_equal(a.labels, b.labels)
    assert a.labels.sum() > 0 and (a.labels * a.label_mask).sum() < a.label_mask.sum()  # a mix of outcomes


def _wait_group_gone(pgid: int, timeout: float = 15.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


def test_sigkill_at_random_points_then_resume_loses_and_duplicates_nothing(ref, files, tmp_path):
    out = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "vbes",
        "collect",
        "--catalogue",
        "push-tiny",
        "--library",
        str(files["push3"]),
        "--split",
        "all",
        "--behaviors-per-scene",
        "2",
        "--env-config",
        str(files["rig"]),
        "--out",
        str(out),
        "--workers",
        "2",
        "--no-progress",
    ]
    rng = random.Random(1234)
    mid_collection_kills, before = 0, 0
    for k in range(3):
        proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        if k == 0:
            time.sleep(rng.uniform(0.3, 2.5))  # anywhere in start-up: imports, store creation, workers
        else:
            deadline = time.monotonic() + 180  # a loaded machine starts slowly
            while _committed(out) <= before and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.1)
            time.sleep(rng.uniform(0.0, 0.4))
        assert proc.poll() is None, f"run {k} ended before it was killed: {proc.stderr.read().decode()[-500:]}"
        if k == 1:
            os.kill(proc.pid, signal.SIGKILL)  # the driver only: its workers must die with it
        else:
            os.killpg(proc.pid, signal.SIGKILL)  # the whole machine, as it were
        proc.wait()
        assert _wait_group_gone(proc.pid), "worker processes outlived the killed collector"
        now = _committed(out)
        assert now >= before, "a kill lost committed scenes"
        mid_collection_kills += 0 < now < 12
        before = now
        if now:  # readers see only whole scenes, even right after a kill
            ds = SceneDataset(out, views=3)
            assert len(ds) == now and all(ds[i]["rgb"].shape == (3, 64, 64, 3) for i in range(len(ds)))
    assert mid_collection_kills >= 2, "kills did not land in the middle of the collection"
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    trials = _trial_set(out)
    assert len(trials) == len(set(trials)) == 24
    assert trials == _trial_set(ref)
    assert same_results(ref, out)
    np.testing.assert_array_equal(SceneDataset(out).labels, SceneDataset(ref).labels)
    assert not list(out.rglob("*.partial")) and not list(out.parent.glob(f".{out.name}.creating-*"))
    sessions = SceneStore.open(out).header["sessions"]
    assert sessions[-1]["scenes"] == 12 - before and all("scenes" not in s for s in sessions[:-1])


def test_resume_redoes_only_uncommitted_or_damaged_scenes(ref, config, tmp_path):
    out = _copy(ref, tmp_path)
    st = SceneStore.open(out)
    mask = st.array("scenes/committed")[:]
    mask[3] = 0  # scene 3 was in flight: written in part, never committed
    zarr.open_array(str(out / "scenes" / "committed"), mode="r+")[:] = mask
    (st.chunk_files(3)[0]).unlink()
    (out / "scenes" / "rgb" / "c.3.0.0.0.0.abc.partial").write_bytes(b"half a chunk")
    (out / "scenes" / "depth" / ".c.3.0.0.0.x1y2.partial").write_bytes(b"what atomic_write_bytes leaves")
    st.chunk_files(5)[-1].unlink()  # scene 5 committed, but a chunk was lost with the machine
    report = collect(config, out, workers=1, progress=False)
    assert (report.committed_before, report.new_scenes) == (10, 2)
    assert not list(out.rglob("*.partial"))
    assert same_results(ref, out)
    again = collect(config, out, workers=1, progress=False)
    assert again.new_scenes == 0


def test_worker_encoded_chunks_are_the_bytes_zarr_writes(ref, tmp_path):
    """Workers encode a scene's chunk files; the writer only moves their bytes. Reference:
    zarr itself writing the same arrays at scene 3 of a 5-scene array on disk."""
    st = SceneStore.open(ref)
    specs = st.result_specs()
    result = {s.name: st.array(s.name)[3] for s in specs}
    chunks = SceneEncoder(st.layout()).encode(result)
    assert set(chunks) == {s.name for s in specs}
    assert len(chunks["scenes/rgb"]) < result["scenes/rgb"].nbytes / 2  # compressed
    group = zarr.create_group(store=str(tmp_path / "z"))
    with zarr.config.set({"array.write_empty_chunks": True}):
        for spec in specs:
            arr = group.create_array(
                spec.name, shape=(5, *spec.shape), dtype=spec.dtype, fill_value=0, **array_options(spec)
            )
            arr[3] = result[spec.name]
            assert chunk_key(spec, 3) == arr.metadata.encode_chunk_key((3,) + (0,) * len(spec.shape))
            assert (tmp_path / "z" / spec.name / chunk_key(spec, 3)).read_bytes() == chunks[spec.name], spec.name
    with pytest.raises(RuntimeError, match="scenes/depth: worker returned shape"):
        SceneEncoder(st.layout()).encode({**result, "scenes/depth": result["scenes/depth"][:1]})
    with pytest.raises(RuntimeError, match="trials/goal: the worker returned no such result"):
        SceneEncoder(layout(3, 64, 64, 2)).encode({k: v for k, v in result.items() if k != "trials/goal"})


def test_writer_refuses_a_scene_without_all_its_chunks(ref, config, tmp_path):
    out = _copy(ref, tmp_path)
    st = SceneStore.open(out)
    chunks = SceneEncoder(st.layout()).encode({s.name: st.array(s.name)[2] for s in st.result_specs()})
    del chunks["trials/success"]
    mask = st.array("scenes/committed")[:]
    mask[2] = 0
    zarr.open_array(str(out / "scenes" / "committed"), mode="r+")[:] = mask
    resolved = resolve(config)
    writer = SceneStore.open_for_writing(out, make_header(resolved), resolved.plan, {})
    with writer, pytest.raises(RuntimeError, match="trials/success: the worker sent no encoded chunk for scene 2"):
        writer.write_encoded(2, chunks)
    assert 2 not in SceneStore.open(out).committed


def test_a_store_from_before_a_catalogue_field_was_added_resumes(ref, config, tmp_path):
    """A header without a catalogue field added later (``extra_train_objects``) had that field's
    default in effect: the store reopens; the same field at another value is refused."""
    out = _copy(ref, tmp_path)
    meta = json.loads((out / "zarr.json").read_text())
    del meta["attributes"]["vbes_data"]["catalogue"]["extra_train_objects"]
    (out / "zarr.json").write_text(json.dumps(meta))
    resolved = resolve(config)
    with SceneStore.open_for_writing(out, make_header(resolved), resolved.plan, {}) as store:
        assert store.committed == SceneStore.open(ref).committed and len(store.committed) == 12
    header = make_header(resolved)
    header["catalogue"] = {**header["catalogue"], "extra_train_objects": 2}
    with pytest.raises(ConfigError, match=r"catalogue.extra_train_objects: 0 in the store, asked 2"):
        SceneStore.open_for_writing(out, header, resolved.plan, {})


# ------------------------------------------------------------------ refusals
def test_refuses_other_schema_version_library_catalogue_and_concurrent_writers(ref, config, files, tmp_path):
    out = _copy(ref, tmp_path)
    other_lib = CollectConfig(**{**config.__dict__, "library": str(files["push2"])})
    with pytest.raises(ConfigError) as err:
        collect(other_lib, out, workers=1, progress=False)
    msg = str(err.value)
    assert msg.startswith(f"{out}: ") and "library" in msg and "push-3" in msg and "\n" not in msg
    with pytest.raises(ConfigError, match=r"another catalogue \(catalogue.name: 'push-tiny' in the store"):
        collect(CollectConfig(**{**config.__dict__, "catalogue": "grasp-tiny"}), out, workers=1, progress=False)
    with pytest.raises(ConfigError, match="another env config"):
        collect(CollectConfig(**{**config.__dict__, "env": {}}), out, workers=1, progress=False)
    resolved = resolve(config)
    header = make_header(resolved)
    with SceneStore.open_for_writing(out, header, resolved.plan, {}), pytest.raises(ConfigError, match="lock"):
        SceneStore.open_for_writing(out, make_header(resolved), resolved.plan, {})
    meta = json.loads((out / "zarr.json").read_text())
    meta["attributes"]["vbes_data"]["schema_version"] = 99
    (out / "zarr.json").write_text(json.dumps(meta))
    for attempt in (
        lambda: SceneStore.open(out),
        lambda: SceneDataset(out),
        lambda: info(out),
        lambda: collect(config, out, workers=1, progress=False),
    ):
        with pytest.raises(ConfigError) as err:
            attempt()
        msg = str(err.value)
        assert msg.startswith(f"{out}: ") and "schema version 99" in msg and "\n" not in msg
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="not a vbes data store"):
        collect(config, junk, workers=1, progress=False)
    assert (junk / "notes.txt").read_text() == "mine"


# ------------------------------------------------------------------ dataset
def test_dataset_contract_and_reproducible_views(ref):
    ds = SceneDataset(ref, views=2, seed=7)
    assert len(ds) == 12 and ds.behaviors == [b.name for b in ds.library.behaviors] and len(ds.behaviors) == 3
    item = ds[0]
    expect = {
        "rgb": ((2, 64, 64, 3), np.uint8),
        "depth": ((2, 64, 64), np.float32),
        "intrinsics": ((2, 3, 3), np.float32),
        "world_T_cam": ((2, 4, 4), np.float32),
        "box_center": ((3,), np.float32),
        "box_half_extents": ((3,), np.float32),
        "labels": ((3,), np.float32),
        "label_mask": ((3,), np.float32),
    }
    for key, (shape, dtype) in expect.items():
        assert item[key].shape == shape and item[key].dtype == dtype, key
    assert isinstance(item["category"], str) and isinstance(item["object"], str) and item["scene"] == 0
    assert 0.2 < float(np.median(item["depth"])) < 1.5  # metres
    np.testing.assert_allclose(item["intrinsics"][0][[0, 1, 0, 1], [0, 1, 2, 2]], [77.25, 77.25, 32, 32], atol=0.01)

    again = SceneDataset(ref, views=2, seed=7)
    for i in range(len(ds)):
        a, b = ds[i], again[i]
        assert np.array_equal(a["view_ids"], b["view_ids"]) and np.array_equal(a["rgb"], b["rgb"])
    first = [tuple(ds[i]["view_ids"]) for i in range(len(ds))]
    ds.set_epoch(1)
    assert [tuple(ds[i]["view_ids"]) for i in range(len(ds))] != first
    assert [tuple(SceneDataset(ref, views=2, seed=8)[i]["view_ids"]) for i in range(len(ds))] != first
    fixed = SceneDataset(ref, view_ids=[2, 0])
    assert fixed[5]["view_ids"].tolist() == [2, 0] and fixed[5]["rgb"].shape == (2, 64, 64, 3)
    assert SceneDataset(ref, views=None)[0]["rgb"].shape[0] == 3
    with pytest.raises(ConfigError, match="views"):
        SceneDataset(ref, views=4)
    with pytest.raises(ConfigError, match="view_ids"):
        SceneDataset(ref, view_ids=[0, 0])
    with pytest.raises(ConfigError, match="split"):
        SceneDataset(ref, split="val")

    train, test = SceneDataset(ref, split="train"), SceneDataset(ref, split="test")
    assert (len(train), len(test)) == (8, 4) and set(test.splits) == {"test"}
    assert [test[i]["scene"] for i in range(4)] == [8, 9, 10, 11]

    st = SceneStore.open(ref)
    beh, suc = st.array("trials/behavior")[:], st.array("trials/success")[:]
    for i in range(len(ds)):
        labels, mask = np.zeros(3), np.zeros(3)
        for b, s in zip(beh[i], suc[i], strict=True):
            labels[b], mask[b] = s, 1
        np.testing.assert_array_equal(ds[i]["labels"], labels)
        np.testing.assert_array_equal(ds[i]["label_mask"], mask)
        assert ds[i]["label_mask"].sum() == 2

    loader = torch.utils.data.DataLoader(ds, batch_size=4, collate_fn=collate)
    batch = next(iter(loader))
    forked = torch.utils.data.DataLoader(ds, batch_size=4, collate_fn=collate, num_workers=2)
    assert [b["view_ids"].tolist() for b in forked] == [b["view_ids"].tolist() for b in loader]
    assert batch["rgb"].shape == (4, 2, 64, 64, 3) and batch["rgb"].dtype == torch.uint8
    assert batch["labels"].shape == (4, 3) and batch["scene"].tolist() == [0, 1, 2, 3]
    assert len(batch["category"]) == 4 and batch["world_T_cam"].dtype == torch.float32


def test_dataset_reads_images_lazily(ref, tmp_path):
    out = _copy(ref, tmp_path)
    ds = SceneDataset(out, view_ids=[0, 1, 2])
    scene_1 = ds[1]["rgb"]
    shard = out / "scenes" / "rgb"
    assert not np.array_equal(ds[4]["rgb"], scene_1)
    shutil.copyfile(shard / "c.1.0.0.0.0", shard / "c.4.0.0.0.0")  # after the dataset was opened
    # item 4 is read (and checked against its digest) at __getitem__, not before: another
    # scene's valid shard in its place is refused, never served as scene 4
    with pytest.raises(ConfigError, match=r"scene 4: scenes/rgb: (truncated|\d+ bytes|content differs)"):
        ds[4]
    assert np.array_equal(ds[1]["rgb"], scene_1)


# ------------------------------------------------------------------ inspection
def test_info_matches_a_hand_count(ref):
    d = info(ref)
    st = SceneStore.open(ref)
    beh, suc = st.array("trials/behavior")[:], st.array("trials/success")[:]
    cat = st.array("scenes/category")[:]
    assert d["scenes"] == {"committed": 12, "planned": 12} and d["trials"] == {"committed": 24, "planned": 24}
    assert d["scenes_per_split"] == {"train": 8, "test": 4}
    assert d["success"]["successes"] == int(suc.sum()) and d["success"]["n"] == 24
    assert d["oracle"]["successes"] == int(suc.max(1).sum())
    for j, name in enumerate(st.header["behaviors"]):
        assert d["per_behavior"][name]["trials"] == int((beh == j).sum())
        assert d["per_behavior"][name]["success"]["successes"] == int(suc[beh == j].sum())
    for c, name in enumerate(st.header["categories"]):
        assert d["per_category"][name]["scenes"] == int((cat == c).sum())
        assert d["per_category"][name]["success"]["successes"] == int(suc[cat == c].sum())
    files = [p for p in ref.rglob("*") if p.is_file()]
    assert d["bytes"] == sum(p.stat().st_size for p in files) and d["bytes_per_scene"] == d["bytes"] / 12
    text = format_info(d)
    assert "scenes 12/12 committed" in text and all(name in text for name in st.header["behaviors"])


def test_show_draws_a_committed_scene(ref, tmp_path):
    out = show(ref, 2, tmp_path / "scene.png", depth=True)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ConfigError, match="--scene"):
        show(ref, 12, tmp_path / "x.png")


def test_cli_commands(ref, capsys):
    import argparse

    parser = argparse.ArgumentParser(prog="vbes")
    sub = parser.add_subparsers(dest="command", required=True)
    add_commands(sub)
    add_bench(sub.add_parser("bench").add_subparsers(dest="bench", required=True))
    for cmd in (["collect", "--out", "x"], ["data", "info", "p"], ["data", "show", "p", "--scene", "0"], ["bench"]):
        args = parser.parse_args(cmd if cmd != ["bench"] else ["bench", "collect"])
        assert callable(args.func)
    for action_group in sub.choices.values():
        for action in action_group._actions:
            assert action.help or isinstance(action, argparse._SubParsersAction), f"{action.dest} has no help"
    assert main(["data", "info", str(ref)]) == 0
    assert "per scene" in capsys.readouterr().out
    assert main(["collect", "--out", str(ref), "--behaviors-per-scene", "0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vbes: error: ") and "--behaviors-per-scene" in err and err.count("\n") == 1


# ------------------------------------------------------------------ grasp, default rig
def test_grasp_collection_with_the_default_rig(files, tmp_path):
    config = CollectConfig(
        catalogue="grasp-tiny", library=str(files["grasp2"]), behaviors_per_scene=None, max_configurations=2
    )
    report = collect(config, tmp_path / "grasp", workers=1, progress=False)
    assert (report.new_scenes, report.new_trials) == (2, 4)
    ds = SceneDataset(tmp_path / "grasp", views=3)
    assert ds.behaviors == [b.name for b in library_spec(str(files["grasp2"])).behaviors]
    item = ds[1]
    assert item["rgb"].shape == (3, 128, 128, 3) and item["label_mask"].tolist() == [1.0, 1.0]
    from vbes import geometry

    for K, T in zip(item["intrinsics"], item["world_T_cam"], strict=True):
        u, v, z = geometry.project(K, T, item["box_center"][None])[0]
        assert z > 0 and 0 <= u < 128 and 0 <= v < 128  # the box is in every view
    assert item["box_center"][2] > 0.4 and np.all(item["box_half_extents"] > 0)


def test_selector_validates_on_a_second_store_of_the_same_library_only(tmp_path, files, ref, config, capsys):
    from vbes.selector.batches import open_data

    other = tmp_path / "other"
    collect(_config_with(files["push2"]), other, workers=1, progress=False)
    second = tmp_path / "second"  # the same library, other scenes of the training objects
    collect(replace(config, seed=1, split="train", max_configurations=1), second, workers=1, progress=False)
    splits = open_data(str(ref), views=2, val_spec=str(second))
    trains = len(SceneDataset(ref, split="train", views=None))
    assert 0 < trains < 12 and len(splits.train) == trains  # ref's test scenes are not trained on
    assert len(splits.val) == len(SceneDataset(second))
    assert splits.behaviors == SceneDataset(ref).behaviors
    assert splits.use["validation_is"] == "--val-data" and splits.use["validation"][0]["store"] == str(second)
    # the catalogue's test objects are sealed: refused as validation unless asked for by name
    sealed = tmp_path / "sealed"
    collect(replace(config, seed=2, split="test", max_configurations=1), sealed, workers=1, progress=False)
    (test_object,) = set(SceneDataset(sealed, views=None).objects)
    message = (
        rf"^--val-data .*sealed: 1 of its objects are sealed test objects \({test_object}: a test object of push-tiny\)"
    )
    with pytest.raises(ConfigError, match=message + ".*--i-know-this-is-the-test-set$"):
        open_data(str(ref), views=2, val_spec=str(sealed))
    run = tmp_path / "run"
    argv = ["train", "selector", "--data", str(ref), "--val-data", str(sealed), "--preset", "tiny", "--out", str(run)]
    assert cli.main([*argv, "--steps", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("vbes: error: --val-data ") and "sealed test objects" in err and "\n" not in err
    assert not run.exists()
    opened = open_data(str(ref), views=2, val_spec=str(sealed), test_set=True)
    assert (
        len(opened.val) == len(SceneDataset(sealed)) and "--i-know-this-is-the-test-set" in opened.use["validation_is"]
    )
    assert len(opened.train) == 12  # with the flag, every scene of --data trains, as asked
    # without --val-data: --data's own test scenes are left out, and a share of its objects validates
    default = open_data(str(ref), views=2, val_fraction=0.5, progress=False)
    val_objects = {default.val[i]["object"] for i in range(len(default.val))}
    test_objects = set(SceneDataset(ref, split="test", views=None).objects)
    assert len(default.train) + len(default.val) == trains and not val_objects & test_objects
    assert default.use["validation_is"] == "a held-out 0.5 of the training objects (by object)"
    assert len(open_data(str(ref), views=2, test_set=True).val) == 12 - trains
    with pytest.raises(ConfigError, match=r"--val-data .*: the same collection plan as --data .* training scenes"):
        open_data(str(ref), views=2, val_spec=str(ref))
    with pytest.raises(ConfigError, match=r"--val-data .*other: library 'push-2' \(2 behaviors\) differs"):
        open_data(str(ref), views=2, val_spec=str(other))
    with pytest.raises(ConfigError, match=r"--val-data .*nowhere: no such scene store"):
        open_data(str(ref), views=2, val_spec=str(tmp_path / "nowhere"))


def test_held_out_objects_keep_their_validation_views_while_training_redraws(config, tmp_path):
    from vbes.selector.batches import open_data, set_epoch

    store = tmp_path / "train-only"
    collect(replace(config, split="train"), store, workers=1, progress=False)
    splits = open_data(str(store), views=2, val_fraction=0.25)

    def drawn(source):
        return [tuple(source[i]["view_ids"]) for i in range(len(source))]

    objects = {split: {s[i]["object"] for i in range(len(s))} for split, s in (("t", splits.train), ("v", splits.val))}
    assert objects["t"] and objects["v"] and not objects["t"] & objects["v"]
    train, val = drawn(splits.train), drawn(splits.val)
    set_epoch(splits.train, 3)
    assert drawn(splits.train) != train and drawn(splits.val) == val


def _config_with(library: Path) -> CollectConfig:
    return CollectConfig(
        catalogue="push-tiny",
        library=str(library),
        split="all",
        behaviors_per_scene=1,
        max_configurations=1,
        env=SMALL_RIG,
    )


def test_selector_trains_on_several_stores_of_one_library(config, files, tmp_path):
    """Stores from two collection seeds concatenate; objects are held out across both; the same
    plan twice, another library or a missing store is refused by name."""
    from vbes.selector.batches import behavior_prior, label_table, open_data, set_epoch

    small = replace(config, split="train", behaviors_per_scene=1)
    a, b = tmp_path / "a", tmp_path / "b"
    collect(small, a, workers=1, progress=False)
    collect(replace(small, seed=1), b, workers=1, progress=False)
    one, both = open_data(str(a), views=2), open_data(f"{a},{b}", views=2)
    sizes = [len(SceneDataset(p, views=None)) for p in (a, b)]
    assert len(both.train) + len(both.val) == sum(sizes) and len(one.train) + len(one.val) == sizes[0]
    assert both.behaviors == one.behaviors and both.library == one.library

    def objects(source):
        return [source[i]["object"] for i in range(len(source))]

    held = set(objects(both.val))
    assert held == set(objects(one.val)) and not held & set(objects(both.train))
    assert len(objects(both.val)) > len(objects(one.val))  # the held-out objects' scenes of both stores
    # labels read from the stores' tables (no views) are the items' own, through concat and subset
    labels, mask = label_table(both.train)
    items = [both.train[i] for i in range(len(both.train))]
    np.testing.assert_array_equal(labels, np.stack([it["labels"] for it in items]))
    np.testing.assert_array_equal(mask, np.stack([it["label_mask"] for it in items]))
    tried = mask.sum(0)
    np.testing.assert_allclose(behavior_prior(both.train), np.where(tried > 0, (labels * mask).sum(0) / tried, 0.0))
    boxes = {tuple(np.round(both.train[i]["box_center"], 6)) for i in range(len(both.train))}
    assert len(boxes) == len(both.train)  # no scene twice
    before = [tuple(both.train[i]["view_ids"]) for i in range(len(both.train))]
    set_epoch(both.train, 5)
    after = [tuple(both.train[i]["view_ids"]) for i in range(len(both.train))]
    n = len(one.train)
    assert before[:n] != after[:n] and before[n:] != after[n:]  # both stores redraw
    with pytest.raises(ConfigError, match=r"^--data .*a: the same collection plan as .*a \(the same scenes twice\)$"):
        open_data(f"{a},{a}", views=2)
    other = tmp_path / "other"
    collect(_config_with(files["push2"]), other, workers=1, progress=False)
    with pytest.raises(ConfigError, match=r"^--data .*other: library 'push-2' \(2 behaviors\) differs from .*a's"):
        open_data(f"{a},{other}", views=2)
    with pytest.raises(ConfigError, match=r"^--data .*nowhere: no such scene store"):
        open_data(f"{a},{tmp_path / 'nowhere'}", views=2)


def test_sealed_objects_are_the_held_out_and_the_test_only_ones(ref, tmp_path):
    """sealed_objects reads the split off the catalogue (no meshes built); a test-only imported
    set is sealed as such; an imported set this machine lacks seals every test scene's object."""
    from types import SimpleNamespace

    from vbes.config import to_dict
    from vbes.objects.catalogue import catalogue_config, choose_split, object_specs
    from vbes.selector.batches import sealed_objects

    tiny = catalogue_config("push-tiny")
    held = {n for n, s in choose_split(tiny, object_specs(tiny)).items() if s == "test"}
    store = SceneDataset(ref, views=None)
    assert sealed_objects(store) == dict.fromkeys(held, "test") and held

    def with_catalogue(catalogue: dict) -> SimpleNamespace:  # the store's scenes under another header
        return SimpleNamespace(header={"catalogue": catalogue}, objects=store.objects, splits=store.splits)

    real = tmp_path / "real"
    real.mkdir()
    entry = {"name": "mug-real", "category": "mug", "file": "mug-real.npz"}
    (real / "manifest.json").write_text(json.dumps({"version": 1, "objects": [entry]}))
    found = sealed_objects(with_catalogue({**to_dict(tiny), "imported_test": [str(real)]}))
    assert found == {**dict.fromkeys(held, "test"), "mug-real": "test-only"}
    fallback = sealed_objects(with_catalogue({**to_dict(tiny), "imported_test": [str(tmp_path / "elsewhere")]}))
    assert fallback == dict.fromkeys(set(SceneDataset(ref, split="test", views=None).objects), "test")


def test_sessions_record_mujoco_and_a_resume_under_another_version_says_so(ref, config, tmp_path, capsys):
    import mujoco

    out = _copy(ref, tmp_path)
    meta = json.loads((out / "zarr.json").read_text())
    sessions = meta["attributes"]["vbes_data"]["sessions"]
    assert sessions[0]["mujoco_version"] == mujoco.__version__
    sessions[0]["mujoco_version"] = "3.9.9"  # as if collected under another MuJoCo
    (out / "zarr.json").write_text(json.dumps(meta))
    report = collect(config, out, workers=1, progress=True)
    assert report.new_scenes == 0
    text = capsys.readouterr().out
    assert f"resuming scenes collected under MuJoCo 3.9.9 with {mujoco.__version__}" in text
    assert SceneStore.open(out).header["sessions"][-1]["mujoco_version"] == mujoco.__version__
