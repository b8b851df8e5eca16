"""Broader objects: household families, shape building blocks, in-family variety, test-only
imported sets, the pybullet real-mesh set, appearance randomisation, and the figures that
score a selector per object (deployed best single, object bootstrap)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from vbes.config import ConfigError, to_dict
from vbes.objects import shapes
from vbes.objects.catalogue import (
    BROAD_TRAIN_FAMILIES,
    BROAD_VAL_FAMILIES,
    GRASP_CATEGORIES,
    PRESETS,
    CatalogueConfig,
    build_catalogue,
    object_specs,
    procedural_object,
)
from vbes.objects.families import FAMILIES, HOUSEHOLD_FAMILIES, PAPER_FAMILIES
from vbes.objects.model import primitive_object
from vbes.objects.real_sets import REAL_SETS, arrange, package_folder
from vbes.objects.variety import VarietyConfig, vary
from vbes.selector.metrics import selection
from vbes.sim.appearance import PATTERNS, AppearanceConfig, pattern_image
from vbes.sim.env import TabletopEnv, grasp_task
from vbes.stats import object_bootstrap, paired_object_bootstrap, wilson_interval

HOUSEHOLD = [f.name for f in HOUSEHOLD_FAMILIES]


# ------------------------------------------------------------------------- shapes
def test_superellipsoid_spans_ellipsoid_to_box_volumes():
    a, b, c = 0.05, 0.03, 0.02
    ellipsoid = shapes.superellipsoid((a, b, c), 1.0, 1.0, samples=48)
    assert ellipsoid.is_volume
    assert ellipsoid.volume == pytest.approx(4 / 3 * math.pi * a * b * c, rel=0.01)
    boxy = shapes.superellipsoid((a, b, c), 0.05, 0.05, samples=48)
    assert boxy.is_volume and boxy.volume == pytest.approx(8 * a * b * c, rel=0.05)
    assert np.allclose(boxy.extents, [2 * a, 2 * b, 2 * c], rtol=1e-6)


def test_rounded_box_matches_the_analytic_volume_and_extents():
    e, r = np.array([0.12, 0.08, 0.05]), 0.01
    mesh = shapes.rounded_box(tuple(e), r, (0, 0, 0.025))
    core = e - 2 * r
    exact = (
        np.prod(core)
        + 2 * r * (core[0] * core[1] + core[0] * core[2] + core[1] * core[2])
        + math.pi * r**2 * core.sum()
        + 4 / 3 * math.pi * r**3
    )
    assert mesh.is_volume and np.allclose(mesh.extents, e, atol=1e-9)
    assert mesh.volume == pytest.approx(exact, rel=0.02)  # the corner balls are icospheres
    assert np.allclose(mesh.bounds.mean(0), [0, 0, 0.025])


# ---------------------------------------------------------------------- families
@pytest.fixture(scope="module")
def household() -> dict[str, list]:
    return {c: [FAMILIES[c].generate(np.random.default_rng([0, i]))[0] for i in range(6)] for c in HOUSEHOLD}


def test_household_families_are_registered_beside_the_paper_ones():
    assert len(PAPER_FAMILIES) == 13 and len(HOUSEHOLD_FAMILIES) == 12
    assert set(FAMILIES) == {f.name for f in PAPER_FAMILIES} | set(HOUSEHOLD)
    assert not set(BROAD_VAL_FAMILIES) & set(BROAD_TRAIN_FAMILIES)
    assert not set(GRASP_CATEGORIES) & set(BROAD_TRAIN_FAMILIES)


def test_household_meshes_are_closed_sized_and_varied(household):
    for cat, meshes in household.items():
        sizes = []
        for mesh in meshes:
            assert mesh.is_watertight and mesh.is_volume, cat
            sizes.append(float(mesh.extents.max()))
        assert min(sizes) > 0.05 and max(sizes) < 0.27, (cat, sizes)
        assert len({round(s, 6) for s in sizes}) == len(sizes), f"{cat}: instances repeat"


def test_household_shapes_that_matter_for_manipulation(household):
    for mesh in household["cup"]:  # open at the top: the axis point at 70% height is outside
        h = mesh.extents[2]
        lo = mesh.bounds[0]
        point = np.array([[0.0, 0.0, lo[2] + 0.7 * h]])
        assert not mesh.contains(point)[0] and mesh.convex_hull.contains(point)[0]
    for mesh in household["tube"]:  # lying flat and long
        e = mesh.extents
        assert e[0] > 2.5 * e[2] and e[1] > e[2]
    for mesh in household["jug"]:  # a handle: a hole through the x-z side, so the hull is much bigger
        assert mesh.convex_hull.volume > 1.1 * mesh.volume
    for mesh in household["fruit"]:
        assert max(mesh.extents) < 2.2 * min(mesh.extents)


# ----------------------------------------------------------------------- variety
def test_variety_off_is_the_identity_and_on_keeps_a_closed_mesh():
    mesh = FAMILIES["cup"].generate(np.random.default_rng(0))[0]
    assert vary(mesh, np.random.default_rng(1), VarietyConfig()) is mesh
    config = VarietyConfig(scale=0.3, taper=0.3, warp=0.05)
    a = vary(mesh, np.random.default_rng(1), config)
    b = vary(mesh, np.random.default_rng(1), config)
    assert np.array_equal(a.vertices, b.vertices), "not deterministic in the generator"
    assert a.is_watertight and a.is_volume
    assert not np.allclose(np.sort(a.extents), np.sort(mesh.extents), rtol=0.02)
    # a warp of slope < 1 cannot fold the cup's wall: the volume stays within the scale's bounds
    bound = math.exp(3 * 0.3) * 1.3**2 * 1.9**3
    assert 1 / bound < a.volume / mesh.volume < bound


def test_variety_scale_alone_scales_each_axis_within_its_range():
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    for seed in range(20):
        out = vary(box, np.random.default_rng(seed), VarietyConfig(scale=0.2))
        ratio = out.extents / box.extents
        assert np.all(ratio >= math.exp(-0.2) - 1e-9) and np.all(ratio <= math.exp(0.2) + 1e-9)
        assert out.is_volume


def test_variety_config_errors_name_the_field():
    with pytest.raises(ConfigError, match=r"variety\.warp"):
        VarietyConfig(warp=0.2).validate()
    with pytest.raises(ConfigError, match=r"catalogue\.variety\.scale"):
        CatalogueConfig(variety=VarietyConfig(scale=-1)).validate()


def test_procedural_variety_keeps_colour_and_parameters_of_the_undeformed_instance():
    plain = procedural_object("jar", 2)
    varied = procedural_object("jar", 2, variety=VarietyConfig(scale=0.2, warp=0.02))
    assert plain.rgba == varied.rgba and plain.name == varied.name
    assert plain.content_hash() != varied.content_hash()
    assert procedural_object("jar", 2, variety=VarietyConfig()).content_hash() == plain.content_hash()


# -------------------------------------------------------------------- catalogues
def test_broad_catalogue_keeps_its_base_test_objects_and_adds_training_families():
    base, broad = PRESETS["grasp-small"](), PRESETS["grasp-broad"]()
    specs = {s.name: s for s in object_specs(broad)}
    assert {s.category for s in specs.values()} == set(GRASP_CATEGORIES) | set(BROAD_TRAIN_FAMILIES)
    assert sum(s.category in BROAD_TRAIN_FAMILIES for s in specs.values()) == 45
    small = build_catalogue(
        CatalogueConfig(
            "a",
            ("can", "bowl"),
            4,
            2,
            train_configurations=6,
            test_configurations=4,
            extra_categories=("fruit", "cup"),
            extra_category_objects=4,
        ),
        workers=1,
    )
    assert {small.category_of[n] for n, s in small.split.items() if s == "test"} <= {"can", "bowl"}
    assert all(small.split[n] == "train" for n in small.objects if small.category_of[n] in ("fruit", "cup"))
    # same test objects and test configurations as without the extra families
    plain = build_catalogue(
        CatalogueConfig("a", ("can", "bowl"), 4, 2, train_configurations=6, test_configurations=4), workers=1
    )
    assert small.configurations["test"] == plain.configurations["test"]
    assert [n for n, s in small.split.items() if s == "test"] == [n for n, s in plain.split.items() if s == "test"]
    assert base.test_objects == broad.test_objects and broad.variety.active and not broad.vary_test


def test_variety_leaves_held_out_objects_alone_unless_asked():
    kw = {"categories": ("jar",), "objects": 2, "test_objects": 1, "train_configurations": 2, "test_configurations": 2}
    varied = VarietyConfig(scale=0.2)
    plain = build_catalogue(CatalogueConfig("p", **kw), workers=1)
    train_only = build_catalogue(CatalogueConfig("p", variety=varied, **kw), workers=1)
    both = build_catalogue(CatalogueConfig("p", variety=varied, vary_test=True, **kw), workers=1)
    test = next(n for n, s in plain.split.items() if s == "test")
    train = next(n for n, s in plain.split.items() if s == "train")
    assert train_only.objects[test].content_hash() == plain.objects[test].content_hash()
    assert train_only.objects[train].content_hash() != plain.objects[train].content_hash()
    assert both.objects[test].content_hash() != plain.objects[test].content_hash()


def test_catalogue_errors_for_extra_families():
    with pytest.raises(ConfigError, match=r"catalogue\.extra_categories"):
        CatalogueConfig(extra_categories=("spaceship",)).validate()
    with pytest.raises(ConfigError, match=r"catalogue\.extra_categories.*not already in categories"):
        CatalogueConfig(extra_categories=("can",)).validate()
    with pytest.raises(ConfigError, match=r"catalogue\.extra_categories"):
        CatalogueConfig(extra_category_objects=3).validate()


def _imported_set(tmp_path, names=("a", "b", "c")):
    """A small imported set written by the importer (no settle check: fast)."""
    from vbes.objects.importer import import_meshes

    src = tmp_path / "meshes" / "toy"
    src.mkdir(parents=True)
    for i, name in enumerate(names):
        trimesh.creation.box(extents=(0.05 + 0.01 * i, 0.04, 0.03)).export(src / f"{name}.stl")
    out = tmp_path / "set"
    report = import_meshes(tmp_path / "meshes", out)
    assert len(report.accepted) == len(names)
    return out


def test_imported_test_sets_are_test_only(tmp_path):
    folder = _imported_set(tmp_path)
    config = CatalogueConfig(
        "real", (), 0, 0, train_configurations=0, test_configurations=6, imported_test=(str(folder),)
    )
    cat = build_catalogue(config, workers=1)
    assert set(cat.split.values()) == {"test"} and len(cat.objects) == 3
    assert len(cat.configurations["test"]) == 6 and not cat.configurations["train"]
    assert {c.object for c in cat.configurations["test"]} == set(cat.objects)
    # beside procedural objects, they never become training objects and never change the held-out draw
    mixed = build_catalogue(
        CatalogueConfig(
            "m", ("can",), 2, 1, train_configurations=2, test_configurations=2, imported_test=(str(folder),)
        ),
        workers=1,
    )
    plain = build_catalogue(
        CatalogueConfig("m", ("can",), 2, 1, train_configurations=2, test_configurations=2), workers=1
    )
    assert all(mixed.split[n] == "test" for n in cat.objects)
    assert {n: s for n, s in mixed.split.items() if n in plain.split} == plain.split


def test_real_pybullet_preset_without_its_set_says_how_to_make_it(tmp_path, monkeypatch):
    monkeypatch.setenv("VBES_CACHE_DIR", str(tmp_path))
    with pytest.raises(ConfigError, match=r"manifest\.json.*vbes objects import"):
        object_specs(PRESETS["real-pybullet"]())


def test_arrange_pybullet_links_by_category_and_lists_what_is_missing(tmp_path):
    data = tmp_path / "pybullet_data"
    (data / "toys").mkdir(parents=True)
    trimesh.creation.box(extents=(0.05, 0.05, 0.05)).export(data / "cube.obj")
    trimesh.creation.box(extents=(0.05, 0.05, 0.05)).export(data / "toys" / "prism.obj")
    missing = arrange("pybullet", tmp_path / "out", data)
    assert (tmp_path / "out" / "block" / "cube.obj").resolve() == (data / "cube.obj").resolve()
    assert (tmp_path / "out" / "toy_shape" / "toys_prism.obj").is_symlink()
    assert len(missing) == sum(len(v) for v in REAL_SETS["pybullet"].meshes.values()) - 2 and "bunny.obj" in missing
    assert sorted(REAL_SETS["robosuite"].meshes) == ["bottle", "bread", "can", "cereal", "lemon", "milk"]


def test_a_missing_package_or_set_is_a_one_line_error(monkeypatch):
    import importlib.util

    real_find = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda n, *a: None if n == "robosuite" else real_find(n, *a))
    with pytest.raises(ConfigError, match=r"real set robosuite: robosuite is not installed: pip install --no-deps"):
        package_folder("robosuite")
    with pytest.raises(ConfigError, match="real set 'ycb': expected one of pybullet, robosuite"):
        package_folder("ycb")


def test_import_real_command_writes_a_test_only_set(tmp_path, capsys):
    from vbes.cli import main

    data = tmp_path / "pybullet_data"
    (data / "toys").mkdir(parents=True)
    trimesh.creation.box(extents=(0.06, 0.05, 0.04)).export(data / "cube.obj")
    trimesh.creation.cylinder(radius=0.03, height=0.08).export(data / "toys" / "cylinder.obj")
    trimesh.creation.box(extents=(0.2, 0.2, 0.0)).export(data / "plane.obj")
    out = tmp_path / "set"
    assert main(["objects", "import-real", "pybullet", "--data-dir", str(data), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "2 imported, 1 rejected" in text and "flat mesh" in text
    cat = build_catalogue(
        CatalogueConfig("r", (), 0, 0, train_configurations=0, test_configurations=4, imported_test=(str(out),)),
        workers=1,
    )
    assert sorted(cat.category_of.values()) == ["block", "toy_shape"] and set(cat.split.values()) == {"test"}


# -------------------------------------------------------------------- appearance
def _env(appearance: dict | None = None) -> TabletopEnv:
    cfg = {"task": to_dict(grasp_task()), "include_views": True}
    if appearance is not None:
        cfg["appearance"] = appearance
    objects = [primitive_object("box", (0.05, 0.04, 0.06), name="box"), primitive_object("cylinder", (0.03, 0.08))]
    return TabletopEnv(cfg, objects=objects)


JITTER = {
    "object_colour": "random",
    "pattern_probability": 1.0,
    "light_jitter": 0.3,
    "light_direction_jitter": 30,
    "table_jitter": 0.05,
}


def test_appearance_changes_pixels_only_and_off_draws_nothing():
    plain, off, on = _env(), _env({}), _env(JITTER)
    a, ia = plain.reset(seed=3)
    b, ib = off.reset(seed=3)
    c, ic = on.reset(seed=3)
    assert np.array_equal(a["views"]["rgb"], b["views"]["rgb"]) and "appearance" not in ib
    assert ic["appearance"]["pattern"] in PATTERNS and 0.7 <= ic["appearance"]["light_gain"] <= 1.3
    # the same scene, goal, views and depth: only colours differ
    assert np.array_equal(a["observation"], c["observation"]) and np.array_equal(a["desired_goal"], c["desired_goal"])
    assert np.array_equal(a["views"]["depth"], c["views"]["depth"]) and ia["views"] == ic["views"]
    assert np.abs(a["views"]["rgb"].astype(int) - c["views"]["rgb"].astype(int)).mean() > 5
    act = np.array([0.3, -0.2, -0.5, 1.0], dtype=np.float32)
    for _ in range(5):
        sa, sc = plain.step(act)[0], on.step(act)[0]
    assert np.array_equal(sa["observation"], sc["observation"]), "appearance changed the physics"
    # episodes differ from each other, and are reproducible from the seed
    _c2, ic2 = on.reset(seed=4)
    assert ic2["appearance"] != ic["appearance"]
    again = _env(JITTER)
    assert again.reset(seed=3)[1]["appearance"] == ic["appearance"]


def test_appearance_is_written_from_the_base_look_not_cumulatively():
    env = _env({"light_jitter": 0.5})
    env.reset(seed=0)
    base = env.scene.look.sun_diffuse
    gains = []
    for seed in range(1, 30):
        gains.append(env.reset(seed=seed)[1]["appearance"]["light_gain"])
        assert np.allclose(
            env.scene.model.light_diffuse[env.scene.look_targets.sun], np.multiply(base, gains[-1]), atol=1e-4
        )
    assert min(gains) >= 0.5 and max(gains) <= 1.5 and np.std(gains) > 0.1


def test_appearance_config_errors_name_the_field():
    for bad, field in (
        ({"object_colour": "rainbow"}, "object_colour"),
        ({"pattern_probability": 2}, "pattern_probability"),
        ({"light_jitter": 1.5}, "light_jitter"),
        ({"light_direction_jitter": 90}, "light_direction_jitter"),
    ):
        with pytest.raises(ConfigError, match=rf"appearance\.{field}"):
            _env(bad)
    with pytest.raises(ValueError, match="pattern"):
        pattern_image("plaid")


def test_patterns_are_grey_two_level_images():
    for name in PATTERNS:
        img = pattern_image(name)
        assert img.shape == (64, 64, 3) and img.dtype == np.uint8
        assert np.array_equal(img[..., 0], img[..., 2]) and set(np.unique(img)) == {90, 255}, name
    assert AppearanceConfig().active is False and AppearanceConfig(table_jitter=0.1).active


# ------------------------------------------------------------- per-object figures
def test_deployed_best_single_is_the_training_favourite_scored_here():
    y = np.array([[1, 0, 0], [1, 0, 1], [0, 1, 1], [0, 1, 1]], dtype=float)
    p = y * 0.9 + 0.05
    prior = np.array([0.2, 0.7, 0.1])  # behavior 1 was best on the training data
    out = selection(p, y, np.ones_like(y), ["a", "b", "c"], prior=prior)
    assert out["trained_single_name"] == "b" and out["trained_single"] == 0.5
    assert out["best_single_name"] == "c" and out["best_single"] == 0.75 and out["selection"] == 1.0
    assert "trained_single" not in selection(p, y, np.ones_like(y), ["a", "b", "c"])


def test_object_bootstrap_is_wider_than_wilson_when_objects_differ():
    # 6 objects x 10 episodes: three always succeed, three never: episodes are not independent
    lo, hi = object_bootstrap([10, 10, 10, 0, 0, 0], [10] * 6)
    wlo, whi = wilson_interval(30, 60)
    assert lo < wlo and hi > whi and lo <= 0.5 <= hi
    # identical objects: no spread between them
    assert object_bootstrap([7, 7, 7], [10, 10, 10]) == pytest.approx((0.7, 0.7))
    with pytest.raises(ValueError, match="object_bootstrap"):
        object_bootstrap([3, 11], [10, 10])
    with pytest.raises(ValueError, match="object_bootstrap"):
        object_bootstrap([], [])


def test_paired_bootstrap_cancels_what_objects_share():
    # row a beats row b by one scene on every object; objects differ a lot in how easy they are
    b = [0, 2, 5, 8, 1, 9]
    a = [x + 1 for x in b]
    d, lo, hi = paired_object_bootstrap(a, b, [10] * 6)
    assert d == pytest.approx(0.1) and lo == pytest.approx(0.1) and hi == pytest.approx(0.1)
    # unpaired, the same rows' intervals overlap widely
    ia, ib = object_bootstrap(a, [10] * 6), object_bootstrap(b, [10] * 6)
    assert ia[0] < ib[1]
    # a difference that is there on one object only: the interval reaches 0
    d, lo, hi = paired_object_bootstrap([6, 3, 3, 3], [0, 3, 3, 3], [6, 6, 6, 6])
    assert d == pytest.approx(0.25) and lo == 0.0 and hi > 0.25
    with pytest.raises(ValueError, match="paired_object_bootstrap"):
        paired_object_bootstrap([1, 2], [1], [3, 3])
