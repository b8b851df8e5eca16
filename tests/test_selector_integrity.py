"""Data integrity of the selector: stores and checkpoints of a library are known by content (a
behavior with other parameters is another library), resumed runs keep their config unless
asked, and --out never writes into a data store or other files.

Two tiny push stores (2 scripted pushers, 2 scenes, a 4-camera 64 x 64 rig) whose libraries
have the same name and behavior names and differ in one pusher's margin."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from vbes.behaviors.base import BehaviorSpec, LibrarySpec
from vbes.behaviors.library import library_spec
from vbes.cli import main
from vbes.config import ConfigError
from vbes.data import CollectConfig, SceneDataset
from vbes.data.collect import collect
from vbes.files import output_kind
from vbes.selector.batches import library_difference, open_data
from vbes.selector.checkpoint import load_checkpoint
from vbes.selector.config import preset
from vbes.selector.train import refused_changes

torch.set_num_threads(1)

RIG = {"cameras": {"azimuths_deg": [0, 90, 180, 270], "elevations_deg": [40], "width": 64, "height": 64}}
CHANGED = "pusher-h15-m40"


@pytest.fixture(scope="module")
def stores(tmp_path_factory) -> dict[str, Path]:
    """Store ``a`` of push-2 and ``b`` of push-2 with CHANGED's margin 0.04 -> 0.05."""
    d = tmp_path_factory.mktemp("integrity")
    first = library_spec("push-scripted").behaviors[:2]
    assert first[1].name == CHANGED
    other = [first[0], BehaviorSpec(CHANGED, first[1].kind, {**first[1].params, "margin": 0.05})]
    LibrarySpec("push-2", "push", first).save(d / "a.json")
    LibrarySpec("push-2", "push", other).save(d / "b.json")
    out = {}
    for name in ("a", "b"):
        config = CollectConfig(
            catalogue="push-tiny",
            library=str(d / f"{name}.json"),
            split="all",
            behaviors_per_scene=None,
            max_configurations=1,
            env=RIG,
        )
        collect(config, d / name, workers=1, progress=False)
        out[name] = d / name
    return out


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def train(data: Path, out: Path, *flags: str) -> int:
    """Two steps on ``data``, validating on its test scenes (one object per split here: no object
    to hold out of training, so the sealed test split is opened on purpose)."""
    argv = ["train", "selector", "--data", str(data), "--preset", "tiny", "--out", str(out), "--no-progress"]
    return main([*argv, "--steps", "2", "--threads", "1", "--i-know-this-is-the-test-set", *flags])


def error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("vbes: error: ") and "\n" not in err, err
    return err


def test_stores_of_libraries_differing_in_one_behaviors_parameters_do_not_mix(stores, tmp_path, capsys):
    a, b = stores["a"], stores["b"]
    assert SceneDataset(a, views=None).behaviors == SceneDataset(b, views=None).behaviors
    assert train(f"{a},{b}", tmp_path / "run") == 2
    err = error_line(capsys)
    assert f"{b}: library 'push-2' differs" in err and repr(CHANGED) in err and "other parameters" in err
    assert not (tmp_path / "run").exists()
    with pytest.raises(ConfigError, match=rf"^--val-data .*b: library 'push-2' differs .*'{CHANGED}'"):
        open_data(str(a), views=2, val_spec=str(b))
    # stores from before library digests: their library specs, behavior by behavior
    ha, hb = (dict(SceneDataset(p, views=None).header) for p in (a, b))
    for h in (ha, hb):
        del h["library_digest"]
    assert CHANGED in library_difference(ha, hb) and "other parameters" in library_difference(ha, hb)
    assert library_difference(ha, dict(ha)) is None
    assert library_difference(ha, SceneDataset(a, views=None).header) is None  # one without a digest
    kind = json.loads(json.dumps(hb))
    kind["library"]["behaviors"][0]["kind"] = "grasp"
    assert "of kind 'grasp'" in library_difference(kind, ha)


def test_validate_and_resume_refuse_a_checkpoint_of_another_library(stores, tmp_path, capsys):
    a, b = stores["a"], stores["b"]
    run = tmp_path / "run"
    assert train(a, run) == 0
    capsys.readouterr()
    ckpt = run / "best.pt"
    assert load_checkpoint(ckpt)["library"]["digest"] == SceneDataset(a, views=None).header["library_digest"]
    assert main(["selector", "validate", str(ckpt), "--data", str(a), "--split", "all"]) == 0
    capsys.readouterr()
    assert main(["selector", "validate", str(ckpt), "--data", str(b), "--split", "all"]) == 2
    err = error_line(capsys)
    assert "best.pt: checkpoint of library 'push-2'" in err and repr(CHANGED) in err
    assert train(b, run, "--steps", "4") == 2
    err = error_line(capsys)
    assert "checkpoint.pt: checkpoint of library" in err and repr(CHANGED) in err
    assert load_checkpoint(run / "checkpoint.pt")["step"] == 2
    # a checkpoint from before digests: behavior names only, as before
    for old in (None, "no key"):
        payload = load_checkpoint(ckpt)
        if old is None:
            payload["library"]["digest"] = None
        else:
            del payload["library"]["digest"]
        torch.save(payload, tmp_path / "old.pt")
        assert main(["selector", "validate", str(tmp_path / "old.pt"), "--data", str(b), "--split", "all"]) == 0
        capsys.readouterr()


def test_a_resume_with_another_config_is_refused_unless_allowed_and_then_recorded(stores, tmp_path, capsys):
    a, run = stores["a"], tmp_path / "run"
    assert train(a, run) == 0
    assert "resumed" not in capsys.readouterr().out
    assert output_kind(run) == "selector run"
    assert train(a, run, "--steps", "4", "--batch-size", "3", "--seed", "1") == 2
    err = error_line(capsys)
    assert "checkpoint.pt: resumed with another config: batch_size: 2 in the checkpoint, 3 asked; " in err
    assert "seed: 0 in the checkpoint, 1 asked" in err and "steps" not in err and "--allow-config-change" in err
    assert load_checkpoint(run / "checkpoint.pt")["step"] == 2
    # the model and the mode never change, even when asked
    assert train(a, run, "--features", "crops2d", "--allow-config-change") == 2
    assert "model.features" in error_line(capsys)
    assert train(a, run, "--steps", "4", "--batch-size", "3", "--seed", "1", "--allow-config-change") == 0
    printed = capsys.readouterr().out
    assert f"resumed from step 2 of 4 ({run / 'checkpoint.pt'})" in printed
    assert "config changed at step 2: batch_size: 2 before, 3 now; steps: 2 before, 4 now; seed: 0" in printed
    change = {"step": 2, "changed": {"batch_size": [2, 3], "steps": [2, 4], "seed": [0, 1]}}
    payload = load_checkpoint(run / "checkpoint.pt")
    assert payload["step"] == 4 and payload["config"]["batch_size"] == 3 and payload["config_changes"] == [change]
    assert json.loads((run / "summary.json").read_text())["config_changes"] == [change]
    # extending the run and a time limit need no flag, and are recorded too
    assert train(a, run, "--steps", "5", "--batch-size", "3", "--seed", "1", "--time-limit", "9") == 0
    assert "resumed from step 4 of 5" in capsys.readouterr().out
    later = {"step": 4, "changed": {"steps": [4, 5], "time_limit_min": [None, 9.0]}}
    assert load_checkpoint(run / "checkpoint.pt")["config_changes"] == [change, later]


def test_which_fields_may_change_on_resume():
    old = preset("tiny")
    free = replace(old, steps=99, time_limit_min=5.0, device="cpu:0", log_every=3, checkpoint_every=7)
    assert refused_changes(old, free) == {}
    assert set(refused_changes(old, replace(old, val_every=3, val_scenes=2, lr=1e-4, batch_size=5))) == {
        "val_every",
        "val_scenes",
        "lr",
        "batch_size",
    }
    cosine = replace(old, lr_schedule="cosine")
    assert refused_changes(cosine, replace(cosine, steps=99)) == {"steps": [old.steps, 99]}
    deep = replace(old, loss=replace(old.loss, choice=0.5))
    assert refused_changes(old, deep) == {"loss.choice": [0.0, 0.5]}


def test_out_never_writes_into_a_data_store_or_other_files(stores, tmp_path, capsys):
    a, b = stores["a"], stores["b"]
    before = {p: snapshot(p) for p in (a, b)}
    assert train(a, b) == 2
    err = error_line(capsys)
    assert (
        f"--out {b}: holds" in err
        and "holds vbes output of another kind (data store), not this command's output (selector run)" in err
        and "--overwrite" in err
    )
    assert main(["train", "imitation", "--data", str(a), "--out", str(b), "--no-progress"]) == 2
    err = error_line(capsys)
    assert f"--out {b}: holds" in err and "imitation run" in err
    # --overwrite never deletes an input of the run
    assert train(a, a, "--overwrite") == 2
    assert f"is the input {a}" in error_line(capsys)
    assert main(["train", "imitation", "--data", str(a), "--out", str(a), "--overwrite"]) == 2
    assert f"is the input {a}" in error_line(capsys)
    assert {p: snapshot(p) for p in (a, b)} == before
    # other files: refused, and replaced when asked
    other = tmp_path / "notes"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    assert train(a, other) == 2
    assert "holds files vbes did not write, not this command's output (selector run)" in error_line(capsys)
    assert (other / "notes.txt").read_text() == "mine" and len(list(other.iterdir())) == 1
    assert train(a, other, "--overwrite") == 0
    assert not (other / "notes.txt").exists() and (other / "best.pt").is_file()
    assert output_kind(other) == "selector run"


def test_overwrite_never_deletes_part_of_an_input_or_writes_inside_a_store(stores, tmp_path, capsys, monkeypatch):
    a, b = stores["a"], stores["b"]
    before = {p: snapshot(p) for p in (a, b)}
    imitation = ["train", "imitation", "--data", str(a), "--iterations", "0", "--epochs", "1"]
    imitation += ["--expert-search", "0", "--no-progress"]
    # --out inside an input: an array folder of the store, with --overwrite or without
    for flags in (["--overwrite"], []):
        assert train(a, a / "trials", *flags) == 2
        assert f"--out {a / 'trials'}: lies inside the input {a}" in error_line(capsys)
        assert main([*imitation, "--out", str(a / "scenes"), *flags]) == 2
        assert f"--out {a / 'scenes'}: lies inside the input {a}" in error_line(capsys)
    # the same through a symlink, and an --out holding a --val-data store
    link = tmp_path / "link"
    link.symlink_to(a)
    assert train(a, link / "trials", "--overwrite") == 2
    assert f"--out {link / 'trials'}: lies inside the input" in error_line(capsys)
    assert train(a, b.parent, "--overwrite", "--val-data", str(b)) == 2
    assert f"--out {b.parent}: holds the input {a}" in error_line(capsys)
    # inside a data store that is no input of the run: refused even with --overwrite
    for out in (b / "trials", b / "new" / "run"):
        assert train(a, out, "--overwrite") == 2
        assert f"--out {out}: lies inside the data store {b}" in error_line(capsys)
    assert main([*imitation, "--out", str(b / "scenes"), "--overwrite"]) == 2
    assert f"lies inside the data store {b}" in error_line(capsys)
    assert {p: snapshot(p) for p in (a, b)} == before
    assert not (b / "new").exists()
    # an --out holding the --init checkpoint, or the working folder
    run = tmp_path / "run"
    run.mkdir()
    (run / "best.pt").write_bytes(b"weights")
    assert train(a, run, "--overwrite", "--init", str(run / "best.pt")) == 2
    assert f"--out {run}: holds the input {run / 'best.pt'}" in error_line(capsys)
    assert (run / "best.pt").read_bytes() == b"weights"
    here = tmp_path / "here"
    here.mkdir()
    (here / "notes.txt").write_text("mine")
    monkeypatch.chdir(here)
    for out, how in ((".", "is"), ("..", "holds"), (str(here), "is")):
        assert train(a, out, "--overwrite") == 2
        assert f"--out {out}: {how} the working folder {here.resolve()}" in error_line(capsys)
    assert (here / "notes.txt").read_text() == "mine"


def test_a_run_that_lost_its_checkpoint_is_not_restarted_over_its_best(stores, tmp_path, capsys):
    from vbes.selector.train import train_selector

    a, run = stores["a"], tmp_path / "run"
    assert train(a, run) == 0
    capsys.readouterr()
    (run / "checkpoint.pt").unlink()
    before = snapshot(run)
    assert {"best.pt", "history.json", "summary.json"} <= set(before)
    assert train(a, run, "--steps", "4") == 2
    message = f"{run} holds a run without its checkpoint.pt: it cannot resume; pass --overwrite"
    assert message in error_line(capsys)
    config = preset("tiny")
    data = open_data(str(a), config.views_per_scene, config.val_fraction, config.seed, False, test_set=True)
    with pytest.raises(ConfigError, match=r"without its checkpoint\.pt: it cannot resume"):
        train_selector(config, data, run, progress=False)
    assert snapshot(run) == before
    assert train(a, run, "--overwrite") == 0
    assert load_checkpoint(run / "checkpoint.pt")["step"] == 2


def test_pictures_never_write_into_a_store_or_other_files_unasked(stores, tmp_path, capsys):
    a, run = stores["a"], tmp_path / "run"
    assert train(a, run) == 0
    capsys.readouterr()
    ckpt = str(run / "best.pt")
    before = snapshot(a)

    def pictures(out: Path, *flags: str) -> int:
        argv = ["selector", "pictures", ckpt, "--data", str(a), "--split", "train", "--scenes", "1"]
        return main([*argv, "--threads", "1", "--out", str(out), *flags])

    for out in (a, a / "pictures", a / "scenes"):
        for flags in ([], ["--overwrite"]):
            assert pictures(out, *flags) == 2
            assert f"--out {out}: " in error_line(capsys)
    assert snapshot(a) == before and not (a / "pictures").exists()
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    assert pictures(mine) == 2
    assert "holds files vbes did not write, not this command's output (selector pictures)" in error_line(capsys)
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]
    assert pictures(mine, "--overwrite") == 0
    assert (mine / "notes.txt").read_text() == "mine" and (mine / "scene-0.png").is_file()
    # a folder of pictures only is taken as such
    old = tmp_path / "old"
    old.mkdir()
    (old / "scene-0.png").write_bytes(b"old")
    assert pictures(old) == 0
    assert (old / "scene-0.png").read_bytes()[:4] == b"\x89PNG" and [p.name for p in old.iterdir()] == ["scene-0.png"]
    assert pictures(old) == 0
    assert pictures(tmp_path / "new" / "pics") == 0 and pictures(tmp_path / "new" / "pics") == 0
    # --overwrite into a run writes its PNGs and keeps the run's marker (it still resumes)
    assert pictures(run) == 2
    assert "(selector run)" in error_line(capsys)
    assert pictures(run, "--overwrite") == 0 and output_kind(run) == "selector run"


def test_a_resume_on_other_scenes_of_the_same_library_is_refused_unless_allowed(stores, tmp_path, capsys):
    """The checkpoint records the collection plans it trained and validated on; a resume on a
    store of other scenes (here: a copy whose header names another plan) would mix two runs."""
    a, run = stores["a"], tmp_path / "run"
    other = tmp_path / "other"
    shutil.copytree(a, other)
    meta = json.loads((other / "zarr.json").read_text())
    meta["attributes"]["vbes_data"]["plan_digest"] = "another-plan"
    (other / "zarr.json").write_text(json.dumps(meta))
    assert train(a, run) == 0
    plans = load_checkpoint(run / "checkpoint.pt")["data_plans"]
    assert plans["train"] == plans["val"] and len(plans["train"]) == 1
    assert train(other, run, "--steps", "3") == 2
    assert "resumed with another config: data (collection plans): {'train'" in error_line(capsys)
    assert load_checkpoint(run / "checkpoint.pt")["step"] == 2
    assert train(other, run, "--steps", "3", "--allow-config-change") == 0
    changes = load_checkpoint(run / "checkpoint.pt")["config_changes"]
    assert changes[-1]["changed"]["data (collection plans)"][1]["train"] == ["another-plan"]
