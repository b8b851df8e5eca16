"""Object zoo: families, collision models and their cache, catalogues and splits, settle check."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import trimesh

from helpers import inside_pieces
from vbes.config import ConfigError, to_dict
from vbes.objects import collision
from vbes.objects.catalogue import (
    GRASP_MASS,
    PRESETS,
    CatalogueConfig,
    build_catalogue,
    catalogue_config,
    object_specs,
    procedural_object,
)
from vbes.objects.families import FAMILIES
from vbes.objects.model import ObjectModel, primitive_object
from vbes.sim.settle import SettleCheck


@pytest.fixture(scope="module")
def instances() -> dict[str, list[ObjectModel]]:
    return {c: [procedural_object(c, i) for i in range(2)] for c in FAMILIES}


def test_every_family_makes_watertight_varied_objects_in_the_object_frame(instances):
    for cat, (a, b) in instances.items():
        for obj in (a, b):
            mesh = trimesh.Trimesh(obj.vertices, obj.faces)
            assert mesh.is_watertight and mesh.volume > 0, cat
            assert obj.vertices[:, 2].min() == pytest.approx(0.0, abs=1e-9), cat
            lo, hi = obj.vertices.min(0), obj.vertices.max(0)
            assert np.allclose((lo + hi)[:2] / 2, 0.0, atol=1e-9), cat
            assert 0.05 < obj.extents.max() < 0.27, (cat, obj.extents)
            assert obj.mass == 0.2 and obj.friction == (1.0, 0.005, 0.0001)
        assert a.content_hash() != b.content_hash(), f"{cat}: instances 0 and 1 are identical"
        assert not np.allclose(a.extents, b.extents), cat
    # deterministic: the same instance twice is the same mesh
    assert procedural_object("mug", 1).content_hash() == instances["mug"][1].content_hash()
    assert procedural_object("mug", 1, seed=5).content_hash() != instances["mug"][1].content_hash()


@pytest.mark.parametrize(
    ("category", "cavity"),
    [("bowl", 0.5), ("mug", 0.6), ("basket", 0.5), ("cap", 0.3), ("cup", 0.6)],
)
def test_hollow_categories_are_hollow_in_the_collision_model(instances, category, cavity):
    """A point in the cavity is inside the convex hull but outside the mesh and every piece."""
    for obj in instances[category]:
        h = obj.extents[2]
        point = np.array([[0.0, 0.0, h * cavity]])
        if category == "mug":  # the cup's axis is off the x-y box centre because of the handle
            point[0, 0] = obj.vertices[:, 0].min() + (obj.vertices[:, 1].max() - obj.vertices[:, 1].min()) / 2
        mesh = trimesh.Trimesh(obj.vertices, obj.faces)
        assert mesh.convex_hull.contains(point)[0], obj.name
        assert not mesh.contains(point)[0], obj.name
        assert not inside_pieces(obj, point)[0], f"{obj.name}: collision fills the cavity"
        assert len(obj.collision) > 1


def test_collision_pieces_cover_the_solid_and_leave_the_cavities(instances):
    rng = np.random.default_rng(0)
    for cat in ("bowl", "car", "knife", "earphone"):
        obj = instances[cat][0]
        mesh = trimesh.Trimesh(obj.vertices, obj.faces)
        lo, hi = mesh.bounds
        pts = rng.uniform(lo, hi, size=(4000, 3))
        solid = mesh.contains(pts)
        in_hull = mesh.convex_hull.contains(pts)
        covered = inside_pieces(obj, pts)
        assert covered[solid].mean() > 0.9, f"{cat}: pieces miss the solid"
        empty = in_hull & ~solid
        assert covered[empty].mean() < 0.35, f"{cat}: pieces fill {covered[empty].mean():.0%} of the hull's empty space"


def test_shapes_that_matter_for_manipulation(instances):
    for plate in instances["plate"]:
        assert plate.extents[2] < 0.3 * plate.extents[:2].min()  # 2-4 cm tall (foot ring + rim), 14-24 cm wide
    for knife in instances["knife"]:
        e = np.sort(knife.extents)
        assert e[2] / e[0] > 8 and knife.extents[2] == e[0]  # long, thin, lying flat
    for bottle in instances["bottle"]:
        v = bottle.vertices
        radius = np.linalg.norm(v[:, :2], axis=1)
        top = v[:, 2] > 0.92 * v[:, 2].max()
        assert radius[top].max() < 0.55 * radius.max()  # narrow neck
    for can in instances["can"]:
        assert len(can.collision) == 1  # convex: its hull


def test_decomposition_is_cached_by_content(tmp_path, monkeypatch, instances):
    monkeypatch.setenv("VBES_CACHE_DIR", str(tmp_path))
    obj = instances["knife"][0]
    calls = []
    import coacd

    real = coacd.run_coacd
    monkeypatch.setattr(coacd, "run_coacd", lambda *a, **k: calls.append(1) or real(*a, **k))
    first = collision.decompose(obj.vertices, obj.faces)
    assert len(calls) == 1 and len(list((tmp_path / "collision").glob("*.npz"))) == 1
    second = collision.decompose(obj.vertices, obj.faces)
    assert len(calls) == 1, "second decomposition of the same mesh did not come from the cache"
    assert all(np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) for a, b in zip(first, second, strict=True))
    # other settings are another cache entry; a corrupt entry is recomputed, not trusted
    coarse = collision.DecompositionConfig(threshold=0.1)
    collision.decompose(obj.vertices, obj.faces, coarse)
    assert len(calls) == 2
    entry = tmp_path / "collision" / f"{collision._mesh_key(obj.vertices, obj.faces, coarse)}.npz"
    entry.write_bytes(b"garbage")
    pieces = collision.decompose(obj.vertices, obj.faces, coarse)
    assert len(calls) == 3 and len(pieces) > 1
    assert not list(tmp_path.rglob("*.tmp")), "temporary files left behind"


def test_catalogue_splits_by_instance_and_is_deterministic():
    config = PRESETS["push-small"]()
    a = build_catalogue(config, workers=1)
    b = build_catalogue(PRESETS["push-small"](), workers=1)
    assert a.split == b.split and a.configurations == b.configurations
    train = {a.objects[n].content_hash() for n in a.objects if a.split[n] == "train"}
    test = {a.objects[n].content_hash() for n in a.objects if a.split[n] == "test"}
    assert len(test) == 12 and len(train) == 24 and not train & test
    assert {a.objects[n].category for n in a.objects if a.split[n] == "test"} == set(config.categories)
    for split, count in (("train", 60), ("test", 20)):
        confs = a.configurations[split]
        assert len(confs) == count
        assert all(a.split[c.object] == split for c in confs)
        assert all(0.8 <= c.scale <= 1.5 and 0 <= c.yaw < 2 * math.pi for c in confs)
        assert all(c.pose == "upright" or a.objects[c.object].category in ("bus", "bottle") for c in confs)
    assert any(c.pose == "side" for c in a.configurations["train"])
    obj, tilt = a.instantiate(a.configurations["test"][0])
    assert obj.extents.max() == pytest.approx(
        a.objects[a.configurations["test"][0].object].extents.max() * a.configurations["test"][0].scale
    )
    assert np.allclose(tilt @ tilt.T, np.eye(3))
    # instance i of a category is the same mesh in every catalogue with the same seed
    g = build_catalogue(PRESETS["grasp-small"](), workers=1)
    gb, pb = g.objects["bowl-s0-001"], a.objects["bowl-s0-001"]
    assert np.array_equal(gb.vertices, pb.vertices) and np.array_equal(gb.faces, pb.faces)
    # ... at its set's mass, equal within a set: grasp sets weigh GRASP_MASS, push sets 0.2 kg
    assert {o.mass for o in g.objects.values()} == {GRASP_MASS} and {o.mass for o in a.objects.values()} == {0.2}
    assert gb.content_hash() != pb.content_hash()


def test_paper_presets_have_the_papers_counts():
    grasp, push = PRESETS["grasp-paper"](), PRESETS["push-paper"]()
    assert (len(grasp.categories), grasp.objects, grasp.objects - grasp.test_objects, grasp.test_objects) == (
        6,
        274,
        207,
        67,
    )
    assert (grasp.train_configurations, grasp.test_configurations) == (600, 200)
    assert (len(push.categories), push.objects, push.train_configurations, push.test_configurations) == (
        12,
        100,
        615,
        200,
    )
    from vbes.objects.catalogue import choose_split, object_specs

    split = choose_split(grasp, object_specs(grasp))
    assert sum(v == "test" for v in split.values()) == 67


def test_catalogue_config_errors_name_the_field(tmp_path):
    with pytest.raises(ConfigError, match=r"catalogue.categories: expected names of families"):
        CatalogueConfig(categories=("bowl", "teapot")).validate()
    with pytest.raises(ConfigError, match=r"catalogue.test_objects"):
        CatalogueConfig(objects=4, test_objects=5).validate()
    with pytest.raises(ConfigError, match=r"scale_range"):
        CatalogueConfig(scale_range=(1.5, 0.8)).validate()
    with pytest.raises(ConfigError, match="not a preset"):
        catalogue_config("no-such-preset")
    bad = tmp_path / "cat.json"
    bad.write_text(json.dumps({"name": "mine", "objectz": 3}))
    with pytest.raises(ConfigError, match="objectz"):
        catalogue_config(str(bad))
    bad.write_text("{")
    with pytest.raises(ConfigError, match="invalid JSON"):
        catalogue_config(str(bad))
    good = tmp_path / "good.json"
    good.write_text(json.dumps({"name": "mine", "categories": ["knife"], "objects": 3, "test_objects": 1}))
    assert catalogue_config(str(good)).categories == ("knife",)
    bad.write_text(json.dumps({"preset": "grasp-huge", "seed": 1}))
    with pytest.raises(ConfigError, match=r"cat.json.preset: expected one of grasp-tiny"):
        catalogue_config(str(bad))
    bad.write_text(json.dumps(["grasp-small"]))
    with pytest.raises(ConfigError, match="expected a JSON object"):
        catalogue_config(str(bad))


def test_catalogue_json_starts_from_a_preset(tmp_path):
    """A JSON catalogue naming a preset keeps every preset field it does not set (the grasp
    sets' 1 kg mass included) and takes the file's stem as its name."""
    path = tmp_path / "grasp-small-s1.json"
    path.write_text(json.dumps({"preset": "grasp-small", "seed": 1}))
    config, preset = catalogue_config(str(path)), catalogue_config("grasp-small")
    assert (config.name, config.seed, config.mass) == ("grasp-small-s1", 1, GRASP_MASS)
    assert to_dict(config) == {**to_dict(preset), "name": "grasp-small-s1", "seed": 1}
    assert config == catalogue_config("grasp-small-s1")
    specs = object_specs(config)
    assert len(specs) == 24 and not {s.name for s in specs} & {s.name for s in object_specs(preset)}
    # other instances, not renamed ones: the seed draws other shapes
    a, b = procedural_object("plate", 0, seed=0), procedural_object("plate", 0, seed=config.seed)
    assert not np.allclose(np.ptp(a.vertices, axis=0), np.ptp(b.vertices, axis=0), atol=1e-3)


def test_extra_training_objects_keep_the_test_objects_and_configurations():
    """``extra_train_objects`` adds training instances only: the held-out choice and the test
    configurations are those of the set without them, so earlier test stores stay valid."""
    base = CatalogueConfig("base", ("bowl", "can", "mug"), 6, 3, train_configurations=6, test_configurations=4)
    plus = dataclasses.replace(base, name="plus", extra_train_objects=5, train_configurations=12)
    a, b = build_catalogue(base, workers=1), build_catalogue(plus, workers=1)
    test = sorted(n for n in a.objects if a.split[n] == "test")
    assert test == sorted(n for n in b.objects if b.split[n] == "test") and len(test) == 3
    assert a.configurations["test"] == b.configurations["test"]
    extra = set(b.objects) - set(a.objects)
    # 5 over 3 categories: 2 / 2 / 1 more instances, the next indices of each family
    assert extra == {"bowl-s0-002", "bowl-s0-003", "can-s0-002", "can-s0-003", "mug-s0-002"}
    assert {b.split[n] for n in extra} == {"train"} and len(b.split_objects("train")) == 8
    assert len(b.configurations["train"]) == 12 and {c.object for c in b.configurations["train"]} >= extra
    plus_preset = PRESETS["grasp-small-plus"]()
    specs = object_specs(plus_preset)
    assert len(specs) == 96 and {s.name for s in specs} >= {s.name for s in object_specs(PRESETS["grasp-small"]())}
    with pytest.raises(ConfigError, match=r"catalogue.extra_train_objects: expected >= 0"):
        dataclasses.replace(base, extra_train_objects=-1).validate()


class _RejectCategory:
    key = "reject-knife"

    def __init__(self) -> None:
        self.calls: list[str] = []

    def __call__(self, obj, pose):
        self.calls.append(obj.name)
        return "wobbles forever" if obj.category == "knife" else None


def test_failing_objects_are_repaired_then_rejected_with_the_reason(tmp_path, monkeypatch):
    monkeypatch.setenv("VBES_CACHE_DIR", str(tmp_path))
    validator = _RejectCategory()
    config = CatalogueConfig("reject", ("can", "knife"), objects=4, test_objects=2, train_configurations=6)
    cat = build_catalogue(config, validator=validator, workers=1)
    knives = [n for n in cat.category_of if cat.category_of[n] == "knife"]
    assert set(cat.rejected) == set(knives) and len(knives) == 2
    assert all("wobbles forever" in r and "after repair" in r for r in cat.rejected.values())
    assert all(validator.calls.count(n) >= 1 for n in knives)
    assert not any(c.object in knives for cs in cat.configurations.values() for c in cs)
    stats = {r["category"]: r for r in cat.stats()}
    assert stats["knife"]["rejected"] == 2 and stats["can"]["rejected"] == 0
    assert len(cat.configurations["train"]) == 6
    # validation results are cached: a second build asks the validator nothing
    validator.calls.clear()
    build_catalogue(config, validator=validator, workers=1)
    assert validator.calls == []


@pytest.mark.parametrize("preset", ["grasp-small", "grasp-small-s1", "push-small"])
def test_every_object_of_the_small_presets_settles(preset):
    """The acceptance check of the issue: nothing rejected, nothing needed repair."""
    cat = build_catalogue(PRESETS[preset](), validator=SettleCheck(), workers=2)
    assert cat.rejected == {} and cat.repaired == ()
    assert len(cat.objects) == PRESETS[preset]().objects


def test_settle_check_reports_what_went_wrong(instances):
    check = SettleCheck()
    ok = check.run(instances["bowl"][0])
    assert ok.reason is None and ok.settled_step is not None and ok.settled_step < 20
    assert ok.max_penetration < 0.004
    table = check.scene.table_top_center
    assert np.allclose(ok.final_position[:2], table[:2], atol=0.01)
    side = check.run(instances["bottle"][0], "side")
    assert side.reason is None
    # a collision body far from the visual mesh drops beside the table
    box = primitive_object("box", (0.05, 0.05, 0.05))
    v, f = box.collision[0]
    off = ObjectModel("offset", "box", box.vertices, box.faces, ((v + [0.0, 0.6, 0.0], f),))
    assert "left the table" in (check(off) or "")
    assert "still moving" in (SettleCheck(max_steps=2)(instances["can"][0]) or "")


def test_env_places_side_configurations_lying_down(instances):
    import gymnasium as gym

    from vbes.objects.catalogue import Configuration
    from vbes.sim import ENV_IDS

    env = gym.make(ENV_IDS["grasp"])
    bottle = instances["bottle"][0]
    conf = Configuration(bottle.name, 1.2, 0.3, "side")
    env.reset(seed=1, options={"object": bottle.scaled(conf.scale), "object_tilt": conf.tilt})
    inner = env.unwrapped
    R = inner.data.xmat[inner.scene.object_body].reshape(3, 3)
    assert abs(R[2, 2]) < 0.1  # the bottle's axis is horizontal
    with pytest.raises(ConfigError, match="object_tilt"):
        env.reset(options={"object": bottle, "object_tilt": np.ones((3, 3))})
    env.close()


def test_objects_cli_list_and_gallery(tmp_path, capsys):
    import imageio.v3 as iio

    from vbes.cli import main

    assert main(["objects", "list", "grasp-tiny"]) == 0
    out = capsys.readouterr().out
    assert "bowl" in out and "total: 12 objects (6 train / 6 test)" in out
    assert main(["objects", "list", "--families"]) == 0
    families = capsys.readouterr().out.strip().splitlines()
    assert len(families) == len(FAMILIES) and all(line.endswith(".") for line in families)
    png = tmp_path / "g.png"
    assert main(["objects", "gallery", "grasp-tiny", "--out", str(png), "--columns", "2", "--size", "64"]) == 0
    assert "gallery:" in capsys.readouterr().out
    image = iio.imread(png)
    assert image.ndim == 3 and image.shape[0] > image.shape[1]  # six rows of two
    assert main(["objects", "settle", "grasp-tiny"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("catalogue grasp-tiny") and lines[1].startswith("category/pose")
    rows = {line.split()[0]: line.split() for line in lines[2:]}
    assert set(rows) == {f"{c}/upright" for c in PRESETS["grasp-tiny"]().categories} | {"bus/side", "bottle/side"}
    assert all(r[1] == "2" and r[2] == "0" for r in rows.values())  # two drops each, none failed
    assert main(["objects", "list", "nonsense"]) == 2
    assert "not a preset" in capsys.readouterr().err
