"""Data-parallel selector training (``vbes.distributed``): N gloo processes compute the steps of
one process on the same batch, their checkpoint resumes in one process, and bad setups are
refused in one line."""

import json
import re
from dataclasses import replace

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from vbes import distributed
from vbes.cli import main
from vbes.config import ConfigError
from vbes.selector.batches import collate, to_batch
from vbes.selector.checkpoint import load_checkpoint
from vbes.selector.config import preset
from vbes.selector.simdata import SimSceneConfig, sim_splits
from vbes.selector.train import check_processes, train_selector

torch.set_num_threads(1)

CAMERAS = (0, 4, 8, 12, 16, 20, 24, 28)


@pytest.fixture(scope="module")
def scenes():
    return sim_splits(SimSceneConfig(train_scenes=6, val_scenes=3, camera_ids=CAMERAS))


def every_draw(steps):
    """Tiny, with every part of a step's draw and every loss with a data-dependent count on:
    mirror flips, turns (masked labels), crop jitter, a second view set, the choice loss, and
    weight averaging from step 2 (rank 0 validates each step while the other waits)."""
    config = replace(
        preset("tiny"),
        steps=steps,
        batch_size=4,
        val_every=1,
        checkpoint_every=1,
        log_every=1,
        swa_from=2,
        mirror="on",
        turn="on",
        crop_jitter=0.01,
    )
    config.loss.consistency = 1.0
    config.loss.choice = 0.5
    return config


def _process(rank, world, store, config, data, out):
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{store}", rank=rank, world_size=world)
    try:
        train_selector(config, data, out, progress=False)
    finally:
        dist.destroy_process_group()


def in_processes(world, config, data, out, tmp_path):
    mp.spawn(_process, args=(world, str(tmp_path / "store"), config, data, out), nprocs=world)


def assert_same_weights(a, b, what):
    assert a.keys() == b.keys()
    for name in a:  # float tolerance: the sums over the batch are added in another order
        torch.testing.assert_close(a[name], b[name], rtol=1e-5, atol=1e-6, msg=f"{what}: {name}")


def logged(run):
    events = EventAccumulator(str(run / "tb"))
    events.Reload()
    tags = [t for t in events.Tags()["scalars"] if t.startswith("train/") and t != "train/samples_per_s"]
    return {t: [e.value for e in events.Scalars(t)] for t in tags}


def test_two_processes_step_as_one_and_their_checkpoint_resumes_in_one(scenes, tmp_path):
    config = every_draw(3)
    in_processes(2, config, scenes, tmp_path / "two", tmp_path)
    train_selector(config, scenes, tmp_path / "one", progress=False)
    two, one = (load_checkpoint(tmp_path / r / "checkpoint.pt") for r in ("two", "one"))
    assert two["step"] == one["step"] == 3 and two["world_size"] == 2 and one["world_size"] == 1
    assert_same_weights(two["raw_model"], one["raw_model"], "trained weights")
    assert_same_weights(two["model"], one["model"], "weight average")
    assert two["ema_updates"] == one["ema_updates"] == 2
    summary = json.loads((tmp_path / "two" / "summary.json").read_text())
    assert summary["world_size"] == 2 and summary["steps"] == 3
    # rank 0 logs the whole batch's loss terms and validates as one process does
    for tag, values in logged(tmp_path / "one").items():
        np.testing.assert_allclose(logged(tmp_path / "two")[tag], values, rtol=1e-4, err_msg=tag)
    for h2, h1 in zip(two["history"], one["history"], strict=True):
        assert h2["step"] == h1["step"] and h2["auc"] == pytest.approx(h1["auc"], abs=1e-6)
    # the 2-process checkpoint, resumed in one process, continues as one uninterrupted process
    train_selector(every_draw(5), scenes, tmp_path / "two", progress=False)
    train_selector(every_draw(5), scenes, tmp_path / "five", progress=False)
    resumed, straight = (load_checkpoint(tmp_path / r / "checkpoint.pt") for r in ("two", "five"))
    assert resumed["step"] == straight["step"] == 5 and resumed["world_size"] == 1
    assert_same_weights(resumed["raw_model"], straight["raw_model"], "resumed weights")
    assert_same_weights(resumed["model"], straight["model"], "resumed weight average")


def test_each_process_draws_the_whole_batch_and_lifts_its_own_rows(scenes):
    """to_batch with ``rows``: the views of rows 2-3 of a batch of 4 are those the whole batch
    gives them, and the generator ends where the whole batch's draw leaves it."""
    config = preset("tiny")
    items = [scenes.train[i] for i in range(4)]
    whole_rng, part_rng = np.random.default_rng(7), np.random.default_rng(7)
    whole = to_batch(collate(items), config.input_views, config.target_views, whole_rng, others=True)
    part = to_batch(collate(items[2:]), config.input_views, config.target_views, part_rng, others=True, rows=(2, 4))
    for name in ("inputs", "query", "targets", "others"):
        a, b = getattr(whole, name), getattr(part, name)
        for field in ("rgb", "depth", "K", "world_T_cam"):
            torch.testing.assert_close(getattr(a, field)[2:], getattr(b, field), rtol=0, atol=0)
    torch.testing.assert_close(whole.labels[2:], part.labels, rtol=0, atol=0)
    assert whole_rng.random() == part_rng.random()
    with pytest.raises(ConfigError, match=r"^rows: expected 2 rows from 3 within a batch of 4$"):
        to_batch(collate(items[2:]), config.input_views, config.target_views, part_rng, rows=(3, 4))


def test_without_a_process_group_the_global_counts_are_the_local_ones():
    assert not dist.is_initialized() and distributed.world_size() == 1 and distributed.rank() == 0
    t = torch.tensor([3.0, 4.0])
    assert distributed.global_sum(t) is t and distributed.global_mean(t) is t
    assert torch.equal(distributed.mean_share(t.sum(), torch.tensor(0.0)), t.sum())  # an empty count is 1
    assert torch.equal(distributed.mean_share(t.sum(), torch.tensor(2.0)), t.mean())
    assert distributed.agree(True) and not distributed.agree(False)
    assert distributed.broadcast_object({"step": 3}) == {"step": 3}
    distributed.barrier()
    with distributed.alone():
        assert distributed.world_size() == 1
    assert distributed.device(torch.device("cpu")) == torch.device("cpu")


def test_a_batch_that_does_not_split_evenly_over_the_processes_is_refused(tmp_path, monkeypatch, capsys):
    message = "batch_size: expected a multiple of the world size (2 processes), got 3"
    with pytest.raises(ConfigError, match=f"^{re.escape(message)}$"):
        check_processes(replace(preset("tiny"), batch_size=3), 2)
    check_processes(replace(preset("tiny"), batch_size=4), 2)
    train = ["train", "selector", "--data", "sim:grasp-tiny:2", "--preset", "tiny", "--out", str(tmp_path / "r")]
    assert main([*train, "--batch-size", "3", "--ddp", "2"]) == 2
    assert capsys.readouterr().err == f"vbes: error: {message}\n"
    assert main([*train, "--ddp", "0"]) == 2
    assert capsys.readouterr().err == "vbes: error: --ddp: expected a number of processes >= 1, got 0\n"
    monkeypatch.setenv("WORLD_SIZE", "2")  # under torchrun: refused before joining the group
    assert main([*train, "--batch-size", "3"]) == 2
    assert capsys.readouterr().err == f"vbes: error: {message}\n"
    assert main([*train, "--ddp", "2"]) == 2
    assert "already runs in a process group" in capsys.readouterr().err
    assert not (tmp_path / "r").exists() and not dist.is_initialized()


def test_train_selector_help_names_both_launchers(capsys):
    with pytest.raises(SystemExit):
        main(["train", "selector", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--ddp N" in text and "torchrun --nproc-per-node N -m vbes train selector" in text


def test_bf16_autocast_trains_close_to_fp32_and_auto_is_fp32_on_cpu(scenes, tmp_path):
    """The mixed-precision path GPUs take (bf16 autocast), run on the CPU: the same steps
    give finite losses within bf16's rounding of the fp32 ones, and checkpoints hold fp32."""
    assert not replace(preset("tiny"), precision="auto").autocast()  # a CPU run stays fp32
    assert replace(preset("tiny"), precision="bf16").autocast()
    with pytest.raises(ConfigError, match="precision: expected auto, fp32 or bf16, got 'fp16'"):
        replace(preset("tiny"), precision="fp16").validate()
    first = {}
    for precision in ("fp32", "bf16"):
        config = replace(preset("tiny"), steps=2, val_every=2, checkpoint_every=2, log_every=1, precision=precision)
        out = tmp_path / precision
        train_selector(config, scenes, out, progress=False)
        events = EventAccumulator(str(out / "tb"))
        events.Reload()
        first[precision] = events.Scalars("train/total")[0].value
        state = load_checkpoint(out / "checkpoint.pt")["model"]
        assert all(v.dtype != torch.bfloat16 for v in state.values())
    assert np.isfinite(first["bf16"]) and first["bf16"] != first["fp32"]
    assert first["bf16"] == pytest.approx(first["fp32"], rel=0.05)


def test_prefetched_batches_train_the_same_weights(scenes, tmp_path):
    """Drawing each next batch in a background thread (``prefetch``, auto on a GPU) changes
    when the batches are drawn, never which: the same weights bit for bit."""
    assert not replace(preset("tiny"), prefetch="auto").prefetches()  # a CPU run draws in line
    with pytest.raises(ConfigError, match="prefetch: expected auto, on or off, got 'yes'"):
        replace(preset("tiny"), prefetch="yes").validate()
    weights = {}
    for prefetch in ("off", "on"):
        config = replace(every_draw(3), prefetch=prefetch, swa_from=None)
        train_selector(config, scenes, tmp_path / prefetch, progress=False)
        weights[prefetch] = load_checkpoint(tmp_path / prefetch / "checkpoint.pt")["model"]
    assert weights["on"].keys() == weights["off"].keys()
    assert all(torch.equal(weights["on"][k], weights["off"][k]) for k in weights["on"])
