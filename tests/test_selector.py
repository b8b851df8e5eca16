"""The selector on simulator scenes: keys, losses, gradients, training (the tiny preset), resuming,
checkpoints of another library, bad input, inference, metrics and the commands."""

import argparse
import json
import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from vbes.commands.selector import _train_config, add_bench, add_commands
from vbes.config import ConfigError
from vbes.perception.detector import box_iou, refine_with_depth
from vbes.selector.batches import (
    Concat,
    DataSplits,
    Subset,
    ViewBatch,
    behavior_prior,
    collate,
    object_weights,
    split_by_object,
    to_batch,
    view_batch,
)
from vbes.selector.checkpoint import init_from, load_checkpoint, load_net, save_checkpoint
from vbes.selector.config import preset
from vbes.selector.inference import Selector
from vbes.selector.metrics import average_precision, best_elsewhere, choose, roc_auc, selection
from vbes.selector.model import SelectorNet, afford_loss, choice_loss, losses
from vbes.selector.simdata import SimSceneConfig, sim_splits
from vbes.selector.train import _Run, learning_rate, train_selector
from vbes.selector.validate import validate
from vbes.sim.render import View

torch.set_num_threads(1)

CAMERAS = (0, 4, 8, 12, 16, 20, 24, 28)


@pytest.fixture(scope="module")
def scenes() -> DataSplits:
    return sim_splits(SimSceneConfig(train_scenes=6, val_scenes=3, camera_ids=CAMERAS))


def tiny(**changes):
    return replace(preset("tiny"), **changes)


def batch_of(data, config, seed=0, index=(0, 1)):
    rng = np.random.default_rng(seed)
    return to_batch(collate([data.train[i] for i in index]), config.input_views, config.target_views, rng)


def test_sim_scenes_follow_the_data_contract(scenes):
    item = scenes.train[0]
    s = len(CAMERAS)
    assert item["rgb"].shape == (s, 128, 128, 3) and item["rgb"].dtype == np.uint8
    assert item["depth"].shape == (s, 128, 128) and item["depth"].dtype == np.float32
    assert item["intrinsics"].shape == (s, 3, 3) and item["world_T_cam"].shape == (s, 4, 4)
    assert item["labels"].shape == item["label_mask"].shape == (len(scenes.behaviors),)
    assert {it["object"] for it in scenes.train.items}.isdisjoint({it["object"] for it in scenes.val.items})
    labels = np.stack([it["labels"] for it in scenes.train.items + scenes.val.items])
    assert 0.1 < labels.mean() < 0.9


def test_keys_extension_keeps_every_existing_score(scenes, tmp_path):
    config = tiny()
    torch.manual_seed(0)
    net = SelectorNet(config.model, scenes.behaviors[:5])
    batch = batch_of(scenes, config)
    with torch.no_grad():
        scene = net.encode(batch.inputs)
        before = net.score(scene, batch.box_center)
        net.keys.add(["new-a", "new-b"])
        after = net.score(scene, batch.box_center)
    assert after.shape == (2, 7) and net.behaviors[-2:] == ["new-a", "new-b"]
    torch.testing.assert_close(after[:, :5], before, rtol=0, atol=0)
    with pytest.raises(ConfigError, match="appears twice"):
        net.keys.add(["new-a"])
    # through a checkpoint: a library with a behavior inserted in the middle keeps the old keys by name
    net.keys.reorder(scenes.behaviors[:5] + ["new-a", "new-b"])
    save_checkpoint(tmp_path / "old.pt", config, net, "old")
    grown = ["new-c", *scenes.behaviors[:3], "new-d", *scenes.behaviors[3:5], "new-a", "new-b"]
    bigger = SelectorNet(config.model, grown)
    assert init_from(bigger, tmp_path / "old.pt") == ["new-c", "new-d"]
    with torch.no_grad():
        scores = bigger.score(bigger.encode(batch.inputs), batch.box_center)
    old = dict(zip(net.behaviors, after.T, strict=True))
    for j, name in enumerate(grown):
        if name in old:
            torch.testing.assert_close(scores[:, j], old[name], rtol=1e-5, atol=1e-5)
    smaller = SelectorNet(config.model, scenes.behaviors[:4])
    with pytest.raises(ConfigError, match="keys are only added"):
        init_from(smaller, tmp_path / "old.pt")


def test_views_are_drawn_with_a_held_out_query_and_every_scene_is_cropped_at_its_own_box(scenes):
    from vbes.selector.batches import choose_views

    inputs, query, targets, others = choose_views(8, 5, 3, 6, np.random.default_rng(0))
    assert inputs.shape == (5, 3) and query.shape == (5, 1) and targets.shape == (5, 6)
    for b in range(5):
        assert query[b, 0] not in inputs[b] and set(inputs[b].tolist()) | {int(query[b, 0])} <= set(targets[b].tolist())
    assert choose_views(3, 2, 3, 8, np.random.default_rng(0))[1] is None  # no view to spare
    assert others.shape == (5, 3) and choose_views(6, 2, 3, 8, np.random.default_rng(0))[3] is None
    for b in range(5):
        assert not set(others[b].tolist()) & (set(inputs[b].tolist()) | {int(query[b, 0])})
    config = tiny()
    net = SelectorNet(config.model, scenes.behaviors)
    batch = batch_of(scenes, config)
    assert not torch.equal(batch.box_center[0], batch.box_center[1])
    with torch.no_grad():
        scene = net.encode(batch.inputs)
        both, scores = net.object_features(scene, batch.box_center), net.score(scene, batch.box_center)
        for b in range(2):
            alone = net.encode(ViewBatch(*(t[b : b + 1] for t in vars(batch.inputs).values())))
            center = batch.box_center[b : b + 1]
            torch.testing.assert_close(net.object_features(alone, center)[0], both[b])
            torch.testing.assert_close(net.score(alone, center)[0], scores[b])


def test_afford_loss_is_bce_over_the_tried_behaviors_only():
    logits = torch.tensor([[2.0, -1.0, 0.3], [0.0, 4.0, -2.0]])
    labels = torch.tensor([[1.0, 0.0, 1.0], [0.0, 1.0, 1.0]])
    mask = torch.tensor([[1.0, 1.0, 0.0], [1.0, 0.0, 1.0]])
    p = 1 / (1 + np.exp(-logits.numpy()))
    bce = -(labels.numpy() * np.log(p) + (1 - labels.numpy()) * np.log(1 - p))
    expected = (bce * mask.numpy()).sum() / mask.sum().item()
    assert float(afford_loss(logits, labels, mask)) == pytest.approx(expected, rel=1e-6)
    flipped = labels.clone()
    flipped[0, 2] = 0.0  # an untried behavior's label does not matter
    assert float(afford_loss(logits, flipped, mask)) == pytest.approx(expected, rel=1e-6)


def test_choice_loss_is_the_softmax_mass_on_tried_successes():
    logits = torch.tensor([[2.0, -1.0, 0.3, 1.0], [0.0, 4.0, -2.0, 1.0], [1.0, 1.0, 1.0, 1.0]])
    labels = torch.tensor([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.5, 0.0], [0.0, 0.0, 0.0, 0.0]])
    mask = torch.tensor([[1.0, 1.0, 0.0, 1.0], [1.0, 0.0, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0]])
    x, y, m = (t.numpy().astype(np.float64) for t in (logits, labels, mask))
    rows = []
    for b in range(2):  # the third scene has no success: left out
        e = np.exp(x[b]) * m[b]
        rows.append(-np.log((e * y[b]).sum() / e.sum()))
    assert float(choice_loss(logits, labels, mask)) == pytest.approx(np.mean(rows), rel=1e-5)
    # scene 0: behavior 2 succeeded but was not tried; scene 1: behavior 1 likewise; only 2 at 0.5
    assert rows[1] == pytest.approx(-np.log(0.5 * np.exp(-2.0) / (1 + np.exp(-2.0) + np.exp(1.0))))
    assert float(choice_loss(logits[2:], labels[2:], mask[2:])) == 0.0
    # only the mass on successes counts, not how it is shared: equivalent successes may stay tied
    two = torch.tensor([[1.0, 1.0, 0.0]])
    tied = choice_loss(torch.tensor([[3.0, 3.0, -3.0]]), two, torch.ones(1, 3))
    shared = choice_loss(torch.tensor([[3.0 + np.log(1.5), 3.0 + np.log(0.5), -3.0]]), two, torch.ones(1, 3))
    assert float(tied) == pytest.approx(float(shared), rel=1e-4) and float(tied) > 0
    config = tiny()
    config.loss.choice = -1.0
    with pytest.raises(ConfigError, match=r"loss\.choice: expected a weight >= 0"):
        config.validate()


def test_view_consistency_compares_two_disjoint_view_sets_of_the_same_object(scenes):
    config = tiny()
    config.loss.consistency, config.loss.choice = 0.5, 0.25
    torch.manual_seed(0)
    net = SelectorNet(config.model, scenes.behaviors)
    items = collate([scenes.train[i] for i in (0, 1)])
    plain = to_batch(items, config.input_views, config.target_views, np.random.default_rng(3))
    batch = to_batch(items, config.input_views, config.target_views, np.random.default_rng(3), others=True)
    torch.testing.assert_close(batch.inputs.world_T_cam, plain.inputs.world_T_cam, rtol=0, atol=0)
    assert batch.others.depth.shape[1] == config.input_views and config.views_per_scene == 5
    out = net.forward_batch(batch)
    terms = losses(net, out, batch, config.loss)
    other = net.score(net.encode(batch.others), batch.box_center)
    torch.testing.assert_close(terms["consistency"], ((out.logits - other) ** 2).mean())
    halves = [afford_loss(lg, batch.labels, batch.label_mask) for lg in (out.logits, other)]
    torch.testing.assert_close(terms["afford"], 0.5 * (halves[0] + halves[1]))
    choices = [choice_loss(lg, batch.labels, batch.label_mask) for lg in (out.logits, other)]
    torch.testing.assert_close(terms["choice"], 0.5 * (choices[0] + choices[1]))
    parts = sum(terms[k] for k in ("occupancy", "view", "afford", "detector"))
    parts = parts + 0.5 * terms["consistency"] + 0.25 * terms["choice"]
    torch.testing.assert_close(terms["total"], parts)
    assert "consistency" not in losses(net, net.forward_batch(plain), plain, config.loss)
    # keys mode: the gradient of the consistency term reaches the keys and nothing else
    net.zero_grad()
    losses(net, net.forward_batch(batch, "keys"), batch, config.loss)["consistency"].backward()
    assert net.keys.keys.grad.abs().sum() > 0 and net.grnn.encoder.out.weight.grad is None
    with pytest.raises(ConfigError, match="a second input set needs 5"):
        to_batch(
            collate([{**scenes.train[0], **_first_views(scenes.train[0], 4)}]),
            2,
            4,
            np.random.default_rng(0),
            others=True,
        )


def test_crop_jitter_moves_the_crops_but_not_the_detector_target(scenes, tmp_path):
    config = tiny()
    config.loss.consistency = 0.5
    torch.manual_seed(0)
    net = SelectorNet(config.model, scenes.behaviors)
    items = collate([scenes.train[i] for i in (0, 1)])
    batch = to_batch(items, config.input_views, config.target_views, np.random.default_rng(3), others=True)
    moved = batch.box_center + torch.tensor([[0.03, -0.02, 0.01], [-0.01, 0.0, 0.02]])
    with torch.no_grad():
        plain, out = net.forward_batch(batch), net.forward_batch(batch, "joint", moved)
        torch.testing.assert_close(out.logits, net.score(out.scene, moved))
        torch.testing.assert_close(out.logits_other, net.score(net.encode(batch.others), moved))
        assert not torch.allclose(out.logits, plain.logits)
        a, b = losses(net, plain, batch, config.loss), losses(net, out, batch, config.loss)
    torch.testing.assert_close(a["detector"], b["detector"], rtol=0, atol=0)
    assert not torch.isclose(a["afford"], b["afford"])
    # in training: the same data and initial weights, other crops, so other trained weights
    runs = {j: tmp_path / f"jitter{j}" for j in (0.0, 0.02)}
    for j, out_dir in runs.items():
        train_selector(tiny(steps=2, val_every=2, checkpoint_every=2, crop_jitter=j), scenes, out_dir, progress=False)
    keys = [load_checkpoint(p / "checkpoint.pt")["model"]["keys.keys"] for p in runs.values()]
    assert not torch.allclose(keys[0], keys[1])
    with pytest.raises(ConfigError, match="crop_jitter: expected a std >= 0"):
        tiny(crop_jitter=-0.01).validate()


def test_a_mirrored_scene_lifts_to_the_flipped_grid_with_the_mirror_images_labels(scenes, tmp_path):
    from vbes.behaviors.base import mirror_permutation
    from vbes.perception.geometry import occupancy_target
    from vbes.selector.batches import mirror_item, view_batch

    config = tiny()
    perm = mirror_permutation(scenes.spec)
    names = scenes.behaviors
    assert names[perm[names.index("top-y030-d10")]] == "top-y150-d10"
    assert names[perm[names.index("right-e63-d23")]] == "left-e63-d23"
    item = scenes.train[0]
    y0 = float(config.model.table_top_center[1])
    mirrored = mirror_item(item, y0, perm)
    assert mirrored["box_center"][1] == pytest.approx(2 * y0 - item["box_center"][1])
    np.testing.assert_array_equal(mirrored["labels"], item["labels"][perm])
    assert item["labels"][perm].tolist() != item["labels"].tolist()  # some pair differs on this scene
    # the grid is symmetric about y0: the mirrored views' occupancy is the original's flipped in y
    grid = config.model.grid.voxel_grid(config.model.table_top_center)

    def occupied(it):
        views = view_batch(*(torch.as_tensor(it[k][None]) for k in ("rgb", "depth", "intrinsics", "world_T_cam")))
        return occupancy_target(views.depth, views.K, views.world_T_cam, grid)[0]

    a, b = occupied(item).flip(-2), occupied(mirrored)
    assert a.sum() > 20 and (a == b).float().mean() > 0.995
    # training mirrors half its scenes; a library with a behavior lacking its mirror image is refused
    runs = {m: tmp_path / f"mirror-{m}" for m in ("off", "on")}
    for m, out_dir in runs.items():
        train_selector(tiny(steps=2, val_every=2, checkpoint_every=2, mirror=m), scenes, out_dir, progress=False)
    keys = [load_checkpoint(p / "checkpoint.pt")["model"]["keys.keys"] for p in runs.values()]
    assert not torch.allclose(keys[0], keys[1])
    lopsided = replace(scenes.spec, behaviors=[b for b in scenes.spec.behaviors if b.name != "left-e45-d10"])
    with pytest.raises(ConfigError, match="'right-e45-d10' has no mirror image"):
        train_selector(tiny(steps=1, mirror="on"), replace(scenes, spec=lopsided), tmp_path / "bad", progress=False)
    # auto: mirrors the grasp library as on does, and trains unmirrored where a library has none
    auto = tmp_path / "mirror-auto"
    two = tiny(steps=2, val_every=2, checkpoint_every=2, mirror="auto")
    summary = train_selector(two, scenes, auto, progress=False)
    torch.testing.assert_close(load_checkpoint(auto / "checkpoint.pt")["model"]["keys.keys"], keys[1])
    assert summary["mirrored"]
    off = train_selector(tiny(steps=1, mirror="auto"), replace(scenes, spec=lopsided), tmp_path / "off", progress=False)
    assert not off["mirrored"]
    with pytest.raises(ConfigError, match="mirror: expected off, on or auto"):
        tiny(mirror="yes").validate()


def test_a_turned_scene_keeps_its_images_and_object_points_inside_the_turned_box(scenes, tmp_path):
    from vbes import geometry
    from vbes.behaviors.base import turn_sources
    from vbes.selector.batches import turn_item

    item = scenes.train[0]
    center, half = np.asarray(item["box_center"]), np.asarray(item["box_half_extents"])

    def object_points(it):
        """Depth points of view 0 within 5 mm of the item's box (the object, not the table)."""
        pts = geometry.unproject_depth(it["depth"][0], it["intrinsics"][0], it["world_T_cam"][0])
        inside = np.all(np.abs(pts - it["box_center"]) <= np.asarray(it["box_half_extents"]) + 0.005, axis=1)
        return pts[inside & (pts[:, 2] > it["box_center"][2] - half[2] + 0.01)]

    assert len(object_points(item)) > 50
    for k in (1, 2, 3):
        src = turn_sources(scenes.spec, k)
        turned = turn_item(item, k, src)
        np.testing.assert_array_equal(turned["depth"], item["depth"])
        np.testing.assert_allclose(turned["box_center"], center)
        np.testing.assert_allclose(turned["box_half_extents"], half[[1, 0, 2]] if k % 2 else half)
        # every object point seen from the turned poses is the turned point, inside the turned box
        pts = object_points(item)
        expected = geometry.transform_points(geometry.quarter_turn_z(center, k), pts)
        assert len(object_points(turned)) == len(pts)
        np.testing.assert_allclose(np.sort(object_points(turned), axis=0), np.sort(expected, axis=0), atol=1e-4)
        known = np.asarray(src) >= 0
        np.testing.assert_array_equal(turned["labels"][known], item["labels"][np.asarray(src)[known]])
        assert not turned["label_mask"][~known].any() and known.sum() == 24
        unmasked = turn_item({k: v for k, v in item.items() if k != "label_mask"}, k, src)
        np.testing.assert_array_equal(unmasked["label_mask"], known.astype(np.float32))
    # training turns scenes where asked; a library with no turned images is refused, or (auto) left as is
    runs = {t: tmp_path / f"turn-{t}" for t in ("off", "on")}
    summaries = {
        t: train_selector(tiny(steps=2, val_every=2, checkpoint_every=2, turn=t), scenes, out, progress=False)
        for t, out in runs.items()
    }
    keys = [load_checkpoint(p / "checkpoint.pt")["model"]["keys.keys"] for p in runs.values()]
    assert not torch.allclose(keys[0], keys[1]) and summaries["on"]["turned"] and not summaries["off"]["turned"]
    far_only = replace(scenes.spec, behaviors=[b for b in scenes.spec.behaviors if b.name.startswith("far")])
    with pytest.raises(ConfigError, match=r"turn: no behavior of library .* has a turned image"):
        train_selector(tiny(steps=1, turn="on"), replace(scenes, spec=far_only), tmp_path / "bad", progress=False)
    with pytest.raises(ConfigError, match="turn: expected off, on or auto"):
        tiny(turn="yes").validate()


def _first_views(item, n):
    return {k: item[k][:n] for k in ("rgb", "depth", "intrinsics", "world_T_cam")}


def test_the_selector_loss_alone_trains_the_3d_network(scenes):
    config = tiny()
    net = SelectorNet(config.model, scenes.behaviors)
    batch = batch_of(scenes, config)
    out = net.forward_batch(batch, "joint")
    afford = losses(net, out, batch, replace(config.loss, occupancy=0, view=0, detector=0))["afford"]
    afford.backward()
    first_conv = net.grnn.encoder.down[0][0].weight
    assert first_conv.grad is not None and first_conv.grad.abs().sum() > 0
    assert net.keys.keys.grad.abs().sum() > 0
    assert net.view.decoder[0].weight.grad is None  # untouched by the afford term
    # keys mode freezes the features: no gradient reaches the network
    net.zero_grad(set_to_none=True)
    out = net.forward_batch(batch, "keys")
    losses(net, out, batch, config.loss)["total"].backward()
    assert first_conv.grad is None and net.keys.keys.grad.abs().sum() > 0


def test_tiny_preset_trains_and_the_loss_drops(scenes, tmp_path):
    config = tiny(steps=40, val_every=20, checkpoint_every=20)
    fixed = batch_of(scenes, config, seed=99, index=(2, 3))

    def loss_of(net):
        with torch.no_grad():
            return float(losses(net, net.forward_batch(fixed), fixed, config.loss)["total"])

    summary = train_selector(config, scenes, tmp_path / "run", progress=False)
    torch.manual_seed(config.seed)
    net0 = SelectorNet(config.model, scenes.behaviors)  # the run's initial weights (seeded the same)
    trained, _, _ = load_net(tmp_path / "run" / "checkpoint.pt")
    assert loss_of(trained) < 0.8 * loss_of(net0)
    assert summary["steps"] == 40 and summary["samples_per_s"] > 0
    history = json.loads((tmp_path / "run" / "history.json").read_text())
    assert [h["step"] for h in history] == [20, 40]
    last = history[-1]
    for key in ("auc", "selection", "oracle", "best_single", "random", "occupancy_iou", "view_l2", "detector_iou"):
        assert key in last
    assert last["oracle"] >= last["selection"] and last["oracle"] >= last["best_single"] >= last["random"]
    by = last["selection_by_category"]
    assert sum(v["scenes"] for v in by.values()) == last["selection_scenes"]
    picked = sum(v["selection"] * v["scenes"] for v in by.values()) / last["selection_scenes"]
    assert picked == pytest.approx(last["selection"])
    assert (tmp_path / "run" / "best.pt").is_file() and list((tmp_path / "run" / "tb").iterdir())
    # the checkpoint keeps each behavior's success rate on the training scenes (the choice's prior)
    labels = np.stack([scenes.train[i]["labels"] for i in range(len(scenes.train))])
    mask = np.stack([scenes.train[i]["label_mask"] for i in range(len(scenes.train))])
    expect = (labels * mask).sum(0) / np.maximum(mask.sum(0), 1)
    np.testing.assert_allclose(trained.behavior_prior, expect, atol=1e-6)
    np.testing.assert_allclose(load_net(tmp_path / "run" / "best.pt")[0].behavior_prior, expect, atol=1e-6)
    np.testing.assert_allclose(behavior_prior(scenes.train), expect, atol=1e-6)


def test_a_resumed_run_equals_an_uninterrupted_one(scenes, tmp_path):
    config = tiny(steps=8, val_every=4, checkpoint_every=4)
    train_selector(replace(config, steps=4), scenes, tmp_path / "a", progress=False)
    resumed = train_selector(config, scenes, tmp_path / "a", progress=False)
    train_selector(config, scenes, tmp_path / "b", progress=False)
    a, _, pa = load_net(tmp_path / "a" / "checkpoint.pt")
    b, _, pb = load_net(tmp_path / "b" / "checkpoint.pt")
    assert resumed["steps"] == 8 and pa["step"] == pb["step"] == 8
    for (name, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
        torch.testing.assert_close(x, y, rtol=1e-5, atol=1e-6, msg=name)
    # a finished run only reports; a run with another model config is refused
    assert train_selector(config, scenes, tmp_path / "a", progress=False)["steps"] == 8
    other = tiny(steps=8)
    other.model.crop_cells = 2
    with pytest.raises(ConfigError, match="crop_cells"):
        train_selector(other, scenes, tmp_path / "a", progress=False)


def test_the_cosine_schedule_falls_from_lr_to_zero_and_constant_stays():
    cosine = tiny(steps=100, lr=2e-3, lr_schedule="cosine")
    assert [learning_rate(cosine, s) for s in (0, 50, 100)] == pytest.approx([2e-3, 1e-3, 0.0], abs=1e-12)
    assert learning_rate(cosine, 25) == pytest.approx(1e-3 * (1 + math.sqrt(0.5)))
    assert {learning_rate(tiny(lr=3e-4), s) for s in (0, 10, 20)} == {3e-4}
    with pytest.raises(ConfigError, match="lr_schedule: expected constant or cosine"):
        tiny(lr_schedule="step").validate()
    with pytest.raises(ConfigError, match="ema_decay: expected a decay in"):
        tiny(ema_decay=1.0).validate()


def test_the_moving_average_is_what_validation_and_best_pt_see(scenes, tmp_path):
    """After two steps the average is ``d * w1 + (1 - d) * w2`` of the raw weights (the first
    update copies); best.pt holds it, checkpoint.pt holds both, and resuming continues both."""
    d = 0.75
    config = tiny(steps=2, val_every=1, checkpoint_every=1, ema_decay=d)
    train_selector(replace(config, steps=1), scenes, tmp_path / "one", progress=False)
    train_selector(config, scenes, tmp_path / "two", progress=False)
    one, two = load_checkpoint(tmp_path / "one" / "checkpoint.pt"), load_checkpoint(tmp_path / "two" / "checkpoint.pt")
    assert one["ema_updates"] == 1 and two["ema_updates"] == 2
    name = "grnn.encoder.out.weight"
    torch.testing.assert_close(one["model"][name], one["raw_model"][name], rtol=0, atol=0)
    w1, w2 = one["raw_model"], two["raw_model"]
    for k, avg in two["model"].items():
        torch.testing.assert_close(avg, d * w1[k] + (1 - d) * w2[k], rtol=1e-5, atol=1e-7, msg=k)
    assert not torch.allclose(two["model"][name], w2[name])
    best = load_checkpoint(tmp_path / "two" / "best.pt")
    assert best["step"] in (1, 2)
    served = one["model"] if best["step"] == 1 else two["model"]
    torch.testing.assert_close(best["model"][name], served[name], rtol=0, atol=0)
    # resumed from step 1 = uninterrupted, for the raw weights and their average
    train_selector(config, scenes, tmp_path / "one", progress=False)
    resumed = load_checkpoint(tmp_path / "one" / "checkpoint.pt")
    for key in ("model", "raw_model"):
        for k, v in resumed[key].items():
            torch.testing.assert_close(v, two[key][k], rtol=1e-5, atol=1e-7, msg=f"{key}.{k}")


def test_weight_averaging_serves_the_mean_of_the_weights_at_each_validation_since_swa_from(scenes, tmp_path):
    """With validations at steps 1..4 and ``swa_from=2``, checkpoint.pt and best.pt serve the
    mean of the raw weights of steps 2, 3 and 4 (each from a run stopped there), step 1 is
    validated raw, and a run resumed at step 3 ends with the same mean."""
    config = tiny(steps=4, val_every=1, checkpoint_every=1, swa_from=2)
    raw = {}
    for n in (1, 2, 3):
        train_selector(tiny(steps=n, val_every=1, checkpoint_every=1), scenes, tmp_path / f"raw{n}", progress=False)
        raw[n] = load_checkpoint(tmp_path / f"raw{n}" / "checkpoint.pt")["model"]
    summary = train_selector(config, scenes, tmp_path / "swa", progress=False)
    four = load_checkpoint(tmp_path / "swa" / "checkpoint.pt")
    raw[4] = four["raw_model"]
    history = json.loads((tmp_path / "swa" / "history.json").read_text())
    assert four["ema_updates"] == 3 and [h.get("averaged") for h in history] == [None, 1, 2, 3]
    for k, avg in four["model"].items():
        torch.testing.assert_close(avg, (raw[2][k] + raw[3][k] + raw[4][k]) / 3, rtol=1e-5, atol=1e-7, msg=k)
    name = "grnn.encoder.out.weight"
    assert not torch.allclose(four["model"][name], raw[4][name])
    best = load_checkpoint(tmp_path / "swa" / "best.pt")
    assert best["step"] == 4 and summary["best"]["step"] == 4
    torch.testing.assert_close(best["model"][name], four["model"][name], rtol=0, atol=0)
    train_selector(replace(config, steps=3), scenes, tmp_path / "resumed", progress=False)
    train_selector(config, scenes, tmp_path / "resumed", progress=False)
    resumed = load_checkpoint(tmp_path / "resumed" / "checkpoint.pt")
    for k, v in resumed["model"].items():
        torch.testing.assert_close(v, four["model"][k], rtol=1e-5, atol=1e-7, msg=k)
    with pytest.raises(ConfigError, match="swa_from: expected a step >= 1"):
        tiny(swa_from=0).validate()
    with pytest.raises(ConfigError, match="swa_from: expected None with ema_decay set"):
        tiny(swa_from=2, ema_decay=0.9).validate()


def test_pretraining_needs_no_labels_and_leaves_the_keys_alone(scenes, tmp_path):
    from vbes.selector.simdata import SimScenes

    def unlabelled(source):
        return SimScenes([{k: v for k, v in it.items() if k not in ("labels", "label_mask")} for it in source.items])

    data = DataSplits(unlabelled(scenes.train), unlabelled(scenes.val), scenes.behaviors, scenes.library)
    with pytest.raises(ConfigError, match="needs interaction labels"):
        train_selector(tiny(steps=2), data, tmp_path / "joint", progress=False)
    summary = train_selector(tiny(steps=3, mode="pretrain", val_every=3), data, tmp_path / "pre", progress=False)
    assert summary["best"]["score"] == [-summary["last"]["loss/total"]] and "auc" not in summary["last"]
    torch.manual_seed(0)
    fresh = SelectorNet(tiny().model, scenes.behaviors)
    trained, _, _ = load_net(tmp_path / "pre" / "checkpoint.pt")
    torch.testing.assert_close(trained.keys.keys, fresh.keys.keys, rtol=0, atol=0)
    assert not torch.equal(trained.grnn.encoder.out.weight, fresh.grnn.encoder.out.weight)


def test_a_checkpoint_of_another_library_is_refused(scenes, tmp_path):
    config = tiny()
    net = SelectorNet(config.model, scenes.behaviors)
    save_checkpoint(tmp_path / "ck.pt", config, net, scenes.library)
    for library in (["a", "b"], scenes.behaviors[::-1], "push-scripted"):
        with pytest.raises(ConfigError) as err:
            Selector.load(tmp_path / "ck.pt", library=library)
        assert "\n" not in str(err.value) and "ck.pt" in str(err.value) and "library" in str(err.value)
    assert Selector.load(tmp_path / "ck.pt", library="grasp-30").behaviors == scenes.behaviors
    other = DataSplits(scenes.train, scenes.val, [f"other-{i}" for i in range(len(scenes.behaviors))], "others")
    save_checkpoint(tmp_path / "run" / "checkpoint.pt", config, net, scenes.library, step=0)
    with pytest.raises(ConfigError, match="checkpoint of library 'grasp-30'"):
        train_selector(config, other, tmp_path / "run", progress=False)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ConfigError, match=r"junk\.pt: not a readable checkpoint"):
        Selector.load(tmp_path / "junk.pt")
    net.behavior_prior = [0.5, 0.5]
    save_checkpoint(tmp_path / "short.pt", config, net, scenes.library)
    with pytest.raises(ConfigError, match=rf"short\.pt: behavior_prior: expected {len(scenes.behaviors)} rates"):
        Selector.load(tmp_path / "short.pt")


VIEW_KEYS = ("rgb", "depth", "intrinsics", "world_T_cam")


def views_of(item, count=3):
    return [View(f"v{i}", *(item[k][i] for k in VIEW_KEYS)) for i in range(count)]


def test_bad_views_are_refused_with_one_line(scenes):
    selector = Selector(SelectorNet(tiny().model, scenes.behaviors), tiny(), scenes.library)
    item = scenes.val[0]
    views = views_of(item)
    small = View("s", views[1].rgb[::2, ::2], views[1].depth[::2, ::2], views[1].K, views[1].world_T_cam)
    nan = replace(views[0], depth=np.where(np.arange(128)[:, None] < 3, np.nan, views[0].depth))
    scaled = views[2].world_T_cam.copy()
    scaled[:3, :3] *= 1.05
    cases = {
        "views[1]: expected a 128 x 128 view": [views[0], small, views[2]],
        "views[0].depth: expected finite depth, got 384 NaN/inf pixels": [nan, views[1], views[2]],
        "views[2].world_T_cam: expected a rigid transform": [*views[:2], replace(views[2], world_T_cam=scaled)],
    }
    for message, given in cases.items():
        with pytest.raises(ConfigError) as err:
            selector.predict(given)
        assert message in str(err.value) and "\n" not in str(err.value)


def test_predict_ranks_every_behavior_from_any_box_source(scenes):
    config = tiny()
    torch.manual_seed(0)
    selector = Selector(SelectorNet(config.model, scenes.behaviors), config, scenes.library)
    item = scenes.val[0]
    given = selector.predict(views_of(item), box=(item["box_center"], item["box_half_extents"]))
    probs = [p for _, p in given.ranking]
    assert given.box_source == "given" and sorted(n for n, _ in given.ranking) == sorted(scenes.behaviors)
    assert probs == sorted(probs, reverse=True) and all(0 < p < 1 for p in probs)
    assert given.best == given.ranking[0][0] and given.latency_ms > 0
    detected = selector.predict(views_of(item), box_source="detector")
    assert detected.box_source == "detector" and detected.detections is not None
    depth = selector.predict({k: item[k][:3] for k in VIEW_KEYS}, box_source="depth")
    assert depth.box_source == "depth"
    iou = box_iou(
        torch.as_tensor(depth.box_center[None]),
        torch.as_tensor(depth.box_half_extents[None]),
        torch.as_tensor(item["box_center"][None]),
        torch.as_tensor(item["box_half_extents"][None]),
    )
    assert float(iou) > 0.5
    # the untrained detector's boxes, fitted to the depth cluster each lands on
    refined = selector.predict(views_of(item))  # the default
    assert refined.box_source == "detector+depth" and len(refined.detections.center) == len(detected.detections.center)
    views = view_batch(*(torch.as_tensor(np.asarray(item[k][:3])[None]) for k in VIEW_KEYS))
    table_z = float(config.model.table_top_center[2])
    direct = refine_with_depth(
        detected.detections, views.depth[0], views.K[0], views.world_T_cam[0], selector.net.memory, table_z
    )
    for a, b in ((refined.detections.center, direct.center), (refined.box_half_extents, direct.half_extents[0])):
        np.testing.assert_allclose(a, b, atol=1e-6)
    np.testing.assert_array_equal(refined.detections.score, detected.detections.score)


def test_roc_auc_and_selection_against_brute_force():
    rng = np.random.default_rng(0)
    scores, labels = rng.normal(size=60).round(1), rng.random(60) < 0.4
    pairs = [(1.0 if p > n else 0.5 if p == n else 0.0) for p in scores[labels] for n in scores[~labels]]
    assert roc_auc(scores, labels) == pytest.approx(np.mean(pairs))
    assert roc_auc(scores, np.ones(60)) is None
    probs = np.array([[0.9, 0.1, 0.2], [0.2, 0.8, 0.1], [0.5, 0.4, 0.3], [0.1, 0.2, 0.9]])
    labels = np.array([[1, 0, 0], [0, 0, 1], [1, 1, 0], [1, 1, 1]])
    mask = np.array([[1, 1, 1], [1, 1, 1], [1, 1, 1], [1, 0, 1]])  # the last scene is not complete
    sel = selection(probs, labels, mask, ["a", "b", "c"])
    assert sel["scenes"] == 3 and sel["selection"] == pytest.approx(2 / 3) and sel["oracle"] == 1.0
    assert sel["best_single"] == pytest.approx(2 / 3) and sel["best_single_name"] == "a"
    assert sel["random"] == pytest.approx(4 / 9)
    from vbes.selector.validate import _by_group

    by = _by_group(probs, labels, mask, np.array(["x", "y", "x", "y"]), ["a", "b", "c"])
    # AUC over every tried pair of the group's scenes (the incomplete one too): y ranks 2 of 6 pairs
    assert by == {
        "x": {"scenes": 2, "selection": 1.0, "oracle": 1.0, "best_single": 1.0, "auc": 1.0},
        "y": {"scenes": 1, "selection": 0.0, "oracle": 1.0, "best_single": 1.0, "auc": pytest.approx(1 / 3)},
    }
    # AP: hits ranked 1st and 3rd of 3 detections over 2 objects -> 1/2 * 1 + 1/2 * 2/3
    assert average_precision(np.array([0.9, 0.8, 0.7]), np.array([1, 0, 1]), 2) == pytest.approx(0.5 + 1 / 3)


def test_choose_prefers_the_training_favourite_among_near_ties_only():
    probs = np.array([[0.90, 0.895, 0.50], [0.90, 0.80, 0.95], [0.60, 0.60, 0.10], [0.50, 0.48, 0.499]])
    prior = np.array([0.2, 0.6, 0.9])
    for plain in (choose(probs), choose(probs, prior, 0.0), choose(probs, None, 0.1)):
        np.testing.assert_array_equal(plain, [0, 2, 0, 0])  # the argmax, first of ties
    np.testing.assert_array_equal(choose(probs, prior, 0.01), [1, 2, 1, 2])
    np.testing.assert_array_equal(choose(probs, prior, 0.2), [1, 2, 1, 2])  # 0.50 is 0.4 below 0.90
    np.testing.assert_array_equal(choose(probs, prior, 0.45), [2, 2, 1, 2])
    # equal priors: the first in the library, whichever is more probable (a fixed order)
    tied = np.array([[0.70, 0.71, 0.705], [0.71, 0.70, 0.705]])
    np.testing.assert_array_equal(choose(tied, np.array([0.5, 0.5, 0.1]), 0.05), [0, 0])
    rng = np.random.default_rng(3)
    p, pr = rng.random((200, 6)).round(1), rng.random(6).round(1)
    for margin in (0.05, 0.15, 0.3):
        expect = []
        for row in p:
            near = [i for i in range(6) if row[i] >= row.max() - margin]
            expect.append(max(near, key=lambda i: (pr[i], -i)))
        np.testing.assert_array_equal(choose(p, pr, margin), expect)
    with pytest.raises(ValueError, match="prior: expected 3 values"):
        choose(probs, np.ones(4), 0.1)


def test_best_elsewhere_chooses_by_the_other_scenes_of_each_group():
    won = np.array([[1, 0, 0], [0, 1, 0], [0, 1, 0], [1, 1, 1], [0, 0, 1]])
    groups = np.array(["a", "a", "a", "b", "c"])
    # a: scene 0's others favour b1 (lost there); scenes 1 and 2 see b0 and b1 once each and
    # take the first of the tie, b0 (lost); b and c have no other scene, so are not scored
    assert best_elsewhere(won, groups) == (0, 3)
    # one group: only scene 3 wins (its others favour b1); scenes 1 and 2 tie all three -> b0
    assert best_elsewhere(won, np.zeros(5)) == (1, 5)
    rng = np.random.default_rng(0)
    w, g = rng.random((60, 4)) < 0.4, rng.integers(0, 7, 60)
    expect = sum(
        int(w[i, max(range(4), key=lambda b: (sum(w[j, b] for j in range(60) if g[j] == g[i] and j != i), -b))])
        for i in range(60)
        if (g == g[i]).sum() > 1
    )
    assert best_elsewhere(w, g) == (expect, int(sum((g == g[i]).sum() > 1 for i in range(60))))
    with pytest.raises(ValueError, match="groups: expected one per scene"):
        best_elsewhere(won, groups[:3])


def test_a_wide_margin_makes_the_training_favourite_every_choice(scenes):
    """Validation and inference choose by the rule; the argmax figures are reported beside."""
    config = tiny()
    torch.manual_seed(0)
    net = SelectorNet(config.model, scenes.behaviors)
    plain = validate(net, scenes.val, config)
    assert plain["selection"] == plain["selection_argmax"]
    assert plain["view_invariance"] == plain["view_invariance_argmax"]
    favourite = 2
    net.behavior_prior = [0.9 if i == favourite else 0.1 for i in range(len(scenes.behaviors))]
    assert validate(net, scenes.val, config)["selection"] == plain["selection"]  # margin 0: the argmax
    wide = validate(net, scenes.val, replace(config, choice_margin=0.999))
    labels = np.stack([scenes.val[i]["labels"] for i in range(len(scenes.val))])
    assert wide["view_invariance"] == 1.0 and wide["view_invariance_argmax"] == plain["view_invariance"]
    assert wide["selection"] == pytest.approx(float((labels[:, favourite] > 0.5).mean()))
    assert wide["selection_argmax"] == plain["selection"]
    item = scenes.val[0]
    box = (item["box_center"], item["box_half_extents"])
    pred = Selector(net, replace(config, choice_margin=0.999), scenes.library).predict(views_of(item), box=box)
    assert pred.best == scenes.behaviors[favourite] and pred.ranking[0][1] < 0.999
    assert Selector(net, config, scenes.library).predict(views_of(item), box=box).best == pred.ranking[0][0]
    with pytest.raises(ConfigError, match=r"^choice_margin: expected a probability margin in \[0, 1\), got 1.0$"):
        replace(config, choice_margin=1.0).validate()


def test_split_by_object_holds_out_whole_objects():
    objects = ["a", "b", "a", "c", "d", "b", "e", "e"]
    train, val = split_by_object(objects, 0.4, seed=1)
    assert sorted(train + val) == list(range(8)) and val
    assert {objects[i] for i in train}.isdisjoint({objects[i] for i in val})
    with pytest.raises(ConfigError, match="one object"):
        split_by_object(["a", "a"], 0.5, 0)


class _Named:
    def __init__(self, objects):
        self.objects = objects

    def __len__(self):
        return len(self.objects)


def test_object_sampling_weighs_every_object_alike_through_subsets_and_concats():
    data = Subset(Concat([_Named(["a", "a", "a", "b"]), _Named(["c", "a"])]), [0, 1, 2, 3, 4, 5])
    w = object_weights(data)
    np.testing.assert_allclose(w, [1 / 12, 1 / 12, 1 / 12, 1 / 3, 1 / 3, 1 / 12])
    per_object = {o: w[[i for i, n in enumerate(data.objects) if n == o]].sum() for o in "abc"}
    assert all(math.isclose(v, 1 / 3) for v in per_object.values())
    assert Subset(data, [3, 0]).objects == ["b", "a"]
    with pytest.raises(ConfigError, match=r"^sample: objects needs training data that names each scene's object"):
        object_weights(Subset([{}, {}], [0, 1]))
    with pytest.raises(ConfigError, match=r"^sample: expected scenes or objects, got 'object'$"):
        tiny(sample="object").validate()


def test_object_sampling_draws_the_rare_objects_scenes_more_often(scenes, tmp_path):
    n = len(scenes.train)
    data = replace(scenes, train=Concat([scenes.train, Subset(scenes.train, range(1, n))]))
    rare = data.train.objects[0]
    assert data.train.objects.count(rare) == 1 and len(data.train) == 2 * n - 1
    drawn = {}
    for sample in ("scenes", "objects"):
        config = tiny(steps=1, sample=sample)
        run = _Run(config, data, tmp_path / sample, None)
        rng = np.random.default_rng(0)
        picks = rng.choice(len(data.train), 6000, p=run.weights)
        drawn[sample] = np.mean([data.train.objects[i] == rare for i in picks])
    assert abs(drawn["scenes"] - 1 / (2 * n - 1)) < 0.015
    assert abs(drawn["objects"] - 1 / n) < 0.015


def run_cli(argv):
    parser = argparse.ArgumentParser(prog="vbes")
    sub = parser.add_subparsers(dest="command", required=True)
    add_commands(sub)
    bench = sub.add_parser("bench")
    add_bench(bench.add_subparsers(dest="bench", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


def test_commands_train_predict_picture_and_bench(scenes, tmp_path, capsys):
    out = tmp_path / "run"
    train = ["train", "selector", "--data", "sim:grasp-tiny:4", "--preset", "tiny", "--steps", "4", "--out", str(out)]
    assert run_cli([*train, "--no-progress"]) == 0
    assert "selector tiny: 4 steps" in capsys.readouterr().out
    ckpt = str(out / "best.pt")
    keys = (*VIEW_KEYS, "box_center", "box_half_extents", "labels", "label_mask")
    np.savez(tmp_path / "scene.npz", **{k: scenes.val[0][k] for k in keys})
    scene = ["--views", str(tmp_path / "scene.npz")]
    assert run_cli(["selector", "predict", ckpt, *scene, "--box", "depth", "--top", "3", "--library", "grasp-30"]) == 0
    printed = capsys.readouterr().out
    assert "box (depth)" in printed and "latency" in printed and "stored: " in printed
    assert len(printed.splitlines()) == 6 and "choice: " in printed
    with pytest.raises(ConfigError, match="not of 'push-scripted'"):
        run_cli(["selector", "predict", ckpt, *scene, "--library", "push-scripted"])
    assert run_cli(["selector", "pictures", ckpt, *scene, "--out", str(tmp_path / "pics")]) == 0
    (png,) = (tmp_path / "pics").iterdir()
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # validate: the figures training recorded for best.pt, from the same held-out scenes
    figures = tmp_path / "val.json"
    assert run_cli(["selector", "validate", ckpt, "--data", "sim:grasp-tiny:4", "--json", str(figures)]) == 0
    printed = capsys.readouterr().out
    assert "selection (stored outcome of the chosen behavior)" in printed and "view invariance" in printed
    recorded, again = load_checkpoint(out / "best.pt")["metrics"], json.loads(figures.read_text())["metrics"]
    for key in ("auc", "selection", "oracle", "view_invariance", "detector_iou", "occupancy_iou", "view_l2"):
        assert again[key] == pytest.approx(recorded[key], abs=1e-6), key
    with pytest.raises(ConfigError, match=r"--data .*none: no such scene store"):
        run_cli(["selector", "validate", ckpt, "--data", str(tmp_path / "none")])
    # every scene of the store: its training and held-out scenes together
    scored = {}
    for split in ("train", "val", "all"):
        assert run_cli(["selector", "validate", ckpt, "--data", "sim:grasp-tiny:4", "--split", split]) == 0
        scored[split] = int(capsys.readouterr().out.split(") on ")[1].split()[0])
    assert scored == {"train": 4, "val": 1, "all": 5}
    one = ["selector", "validate", ckpt, "--data", "sim:grasp-tiny:4", "--json", str(figures), "--input-views"]
    assert run_cli([*one, "1"]) == 0 and json.loads(figures.read_text())["config"]["input_views"] == 1
    with pytest.raises(ConfigError, match=r"^input_views: expected an integer >= 1, got 0$"):
        run_cli([*one, "0"])
    # a margin over every probability: the training favourite always, from any views
    wide = ["selector", "validate", ckpt, "--data", "sim:grasp-tiny:4", "--choice-margin", "0.999"]
    assert run_cli([*wide, "--json", str(figures)]) == 0
    assert "within 0.999 of the top" in capsys.readouterr().out
    assert json.loads(figures.read_text())["metrics"]["view_invariance"] == 1.0
    with pytest.raises(ConfigError, match=r"^choice_margin: expected a probability margin"):
        run_cli([*wide[:-1], "1.5"])
    assert run_cli(["bench", "selector", "--preset", "tiny", "--steps", "1", "--rounds", "1"]) == 0
    printed = capsys.readouterr().out
    assert "baseline" in printed and "samples/s" in printed and "of the matmul rate" in printed
    with pytest.raises(ConfigError, match="sim:CATALOGUE"):
        run_cli(["train", "selector", "--data", str(tmp_path / "none"), "--preset", "tiny", "--out", str(out)])


def test_presets_have_the_documented_shapes():
    paper = preset("paper")
    assert paper.model.grid.shape == (64, 64, 64) and paper.model.grid.extent == (1.0, 1.0, 1.0)
    assert paper.input_views == 5 and paper.model.key_length == 16**3 * 64 and paper.model.crop_size == 0.32
    assert paper.model.view.planes == 32 and paper.model.view.size == (64, 64) and paper.steps == 40_000
    assert paper.device == "cuda" and paper.choice_margin == 0.0  # the paper's argmax
    assert preset("small").choice_margin == 0.01 and preset("tiny").choice_margin == 0.0
    assert preset("small").best_metric == "auc" and paper.best_metric == "selection"
    assert preset("small").swa_from == 2500 and paper.swa_from is None and preset("tiny").swa_from is None
    parser = argparse.ArgumentParser(prog="vbes")
    add_commands(parser.add_subparsers(dest="command", required=True))
    train = ["train", "selector", "--data", "sim:grasp-tiny", "--out", "x"]
    assert _train_config(parser.parse_args(train)).swa_from == 2500
    assert _train_config(parser.parse_args([*train, "--swa-from", "0"])).swa_from is None
    assert _train_config(parser.parse_args([*train, "--swa-from", "4000"])).swa_from == 4000
    assert _train_config(parser.parse_args(train)).sample == "scenes"
    assert _train_config(parser.parse_args([*train, "--sample", "objects"])).sample == "objects"
    for name in ("tiny", "small", "paper"):
        p = replace(preset(name), device="cpu")
        p.validate()
        assert math.prod(p.model.grid.shape) > 0
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="not available on this machine"):
            paper.validate()
    with pytest.raises(ConfigError, match="device: expected cpu or cuda"):
        replace(paper, device="tpu:x").validate()
    with pytest.raises(ConfigError, match="preset"):
        preset("huge")


def test_lifted_simulator_views_agree_with_the_simulator(scenes):
    """Conventions end to end against MuJoCo's renderer: the occupancy lifted from the rendered
    views lies in the simulator's object box, and the occupied grid projected into another rig
    camera covers the object's pixels there (found with vbes.geometry from that camera's depth)."""
    from vbes import geometry
    from vbes.perception import geometry as tg

    model = tiny().model
    grid = replace(model.grid, shape=(16, 32, 32)).voxel_grid(model.table_top_center)
    table_z = model.table_top_center[2]
    centres = grid.centers()
    above = centres[..., 2] > table_z + 0.015
    cell = np.array(grid.voxel_size)
    ious = []
    for item in scenes.train.items:
        d, k, pose = (torch.as_tensor(item[key][None, 1:]) for key in ("depth", "intrinsics", "world_T_cam"))
        occupied, _ = tg.occupancy_target(d, k, pose, grid)
        lo, hi = item["box_center"] - item["box_half_extents"], item["box_center"] + item["box_half_extents"]
        in_box = torch.as_tensor(np.all((centres.numpy() > lo - cell) & (centres.numpy() < hi + cell), axis=-1))
        obj = occupied[0, 0].bool() & above
        assert obj.sum() > 5 and (obj & in_box).sum() / obj.sum() > 0.95
        # the silhouette of those cells seen from held-out view 0, against the object's pixels there
        k0, pose0 = (torch.as_tensor(item[key][None, 0]) for key in ("intrinsics", "world_T_cam"))
        image = tg.project_grid(obj.float()[None, None], grid, k0, pose0, (128, 128), (32, 32), 64)
        silhouette = image[0, 0].amax(0) > 0.25
        pts = geometry.unproject_depth(item["depth"][0], item["intrinsics"][0], item["world_T_cam"][0])
        is_obj = (pts[:, 2] > table_z + 0.015) & np.all((pts > np.array(grid.lo)) & (pts < np.array(grid.hi)), axis=1)
        truth = torch.as_tensor(is_obj.reshape(1, 1, 128, 128).astype(np.float32))
        truth = torch.nn.functional.interpolate(truth, size=(32, 32), mode="area")[0, 0] > 0.25
        ious.append(float((silhouette & truth).sum() / (silhouette | truth).sum()))
    assert min(ious) > 0.4 and np.mean(ious) > 0.55


def tiny_2d(**changes):
    config = tiny(**changes)
    return replace(config, model=replace(config.model, features="crops2d"))


def test_image_crops_centre_on_the_projected_point_and_span_the_metric_size():
    """Against vbes.geometry (numpy) as the independent reference: a crop of an image whose
    pixels hold their own (u, v) is centred on the projection and spans fx * size / z pixels."""
    from vbes import geometry
    from vbes.perception.geometry import image_crops

    K = geometry.intrinsics_from_fovy(45.0, 128, 128)
    world_T_cam = geometry.look_at(np.array([0.5, -0.3, 0.8]), np.array([0.0, 0.0, 0.4]))
    center = np.array([0.03, -0.02, 0.45])
    u, v, z = geometry.project(K, world_T_cam, center[None])[0]
    us, vs = np.meshgrid(np.arange(128) + 0.5, np.arange(128) + 0.5)
    image = torch.as_tensor(np.stack([us, vs]), dtype=torch.float32)[None, None]  # B=1, S=1, C=2
    as_t = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)[None, None]  # noqa: E731
    crops, depth = image_crops(image, as_t(K), as_t(world_T_cam), as_t(center)[0], 0.1, 9)
    assert crops.shape == (1, 1, 2, 9, 9) and abs(float(depth[0, 0]) - z) < 1e-5
    cu, cv = crops[0, 0, :, 4, 4].tolist()
    assert abs(cu - u) < 1e-3 and abs(cv - v) < 1e-3
    width = K[0, 0] * 0.1 / z  # pixels the 10 cm span covers at that depth
    step = float(crops[0, 0, 0, 4, 5] - crops[0, 0, 0, 4, 4])
    assert abs(step - width / 9) < 1e-3 and float(crops[0, 0, 1, 5, 4] - crops[0, 0, 1, 4, 4]) == pytest.approx(
        step, abs=1e-3
    )


def test_the_2d_ablation_trains_on_labels_alone_and_pools_views_in_any_order(scenes, tmp_path):
    config = tiny_2d(steps=30, val_every=15, checkpoint_every=15, lr=3e-3)
    torch.manual_seed(0)
    net = SelectorNet(config.model, scenes.behaviors)
    assert not net.has_3d and not hasattr(net, "grnn") and net.keys.keys.shape == (len(scenes.behaviors), 64)
    batch = batch_of(scenes, config)
    out = net.forward_batch(batch)
    assert out.occupancy is None and out.view is None and out.detector is None
    assert set(losses(net, out, batch, config.loss)) == {"afford", "total"}
    flipped = batch.inputs.select(torch.tensor([[1, 0], [1, 0]]))  # the same views, the other order
    assert torch.allclose(net.score(flipped, batch.box_center), out.logits, atol=1e-5)
    fixed = batch_of(scenes, config, seed=99, index=(2, 3))
    with torch.no_grad():
        before = float(losses(net, net.forward_batch(fixed), fixed, config.loss)["total"])
    summary = train_selector(config, scenes, tmp_path / "run", progress=False)
    trained, loaded, _ = load_net(tmp_path / "run" / "checkpoint.pt")
    assert loaded.model.features == "crops2d"
    with torch.no_grad():
        after = float(losses(trained, trained.forward_batch(fixed), fixed, config.loss)["total"])
    assert after < before and summary["parameters"] == sum(p.numel() for p in trained.parameters())
    last = json.loads((tmp_path / "run" / "history.json").read_text())[-1]
    assert {"auc", "selection", "selection_depth_box"} <= set(last) and "detector_iou" not in last
    pred = Selector(trained, loaded, scenes.library).predict(views_of(scenes.val[0]))
    assert pred.box_source == "depth" and pred.detections is None and len(pred.ranking) == len(scenes.behaviors)


def test_the_2d_ablation_refuses_modes_that_need_a_3d_network():
    for mode in ("pretrain", "keys"):
        with pytest.raises(ConfigError, match=r"mode: expected joint for 2D features"):
            tiny_2d(mode=mode).validate()
    with pytest.raises(ConfigError, match=r"model\.features: expected grid3d or crops2d"):
        replace(tiny(), model=replace(tiny().model, features="voxels")).validate()


def test_the_reproduce_ablations_train_2d_and_frozen_pretrained_3d_features(scenes, tmp_path):
    """The baselines stage's runs: a 2D-feature selector, and keys learned on a 3D network that
    was pretrained without labels and stays exactly as pretrained."""
    from vbes.pipeline.reproduce import ablation_runs

    runs = ablation_runs(tiny(steps=4, val_every=2, checkpoint_every=2), tmp_path)
    assert [(r.config.mode, r.config.model.features, r.policy) for r in runs] == [
        ("joint", "crops2d", "vbes-2d"),
        ("pretrain", "grid3d", None),
        ("keys", "grid3d", "vbes-no-finetune"),
    ]
    summaries = [train_selector(r.config, scenes, r.out, init=r.init, progress=False) for r in runs]
    assert summaries[2]["trainable"] == len(scenes.behaviors) * tiny().model.key_length
    assert summaries[0]["parameters"] == summaries[0]["trainable"] > 0  # 2D: everything learns
    pretrained, _, _ = load_net(runs[1].out / "best.pt")
    frozen, _, _ = load_net(runs[2].out / "best.pt")
    pre, post = pretrained.state_dict(), frozen.state_dict()
    assert all(torch.equal(pre[k], post[k]) for k in pre if not k.startswith("keys."))
