"""The transport task's pieces: the Panda and its IK, particle-tight containers and their fill,
the plate's counting, the env's API, and one scripted pour against one set-down cup."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import trimesh
from gymnasium.utils.env_checker import check_env

import vbes.sim  # noqa: F401  (registers the envs)
from vbes import geometry
from vbes.behaviors.base import BehaviorSpec, build_library, make_behavior
from vbes.behaviors.library import library_spec
from vbes.behaviors.runner import run_episode
from vbes.config import ConfigError, from_dict, to_dict
from vbes.data.collect import collect
from vbes.data.plan import CollectConfig, resolve
from vbes.data.store import SceneStore
from vbes.evaluation.online import EvalConfig, resolve_rigs, table_center
from vbes.evaluation.report import category_groups
from vbes.objects.containers import (
    ContainerShape,
    Contents,
    TransportItem,
    capacity,
    container_model,
    fill_positions,
    lattice,
)
from vbes.objects.model import primitive_object
from vbes.objects.transport_items import (
    TransportCatalogueConfig,
    build_transport_catalogue,
    transport_catalogue_config,
)
from vbes.pipeline.evaluation import TABLE_POLICIES, table_policies
from vbes.pipeline.scales import scale_of
from vbes.selector.config import TrainConfig, preset
from vbes.selector.items import DataSplits, scene_center
from vbes.selector.train import place_grid
from vbes.sim.cameras import CameraRig, CameraRigConfig
from vbes.sim.panda import FINGER_RANGE, HOME_QPOS, PandaConfig, PandaIK
from vbes.sim.transport import (
    RIG_VIEWS,
    TransportEnv,
    TransportSceneConfig,
    inside_container,
    points_on_plate,
    transport_action,
)
from vbes.workflows.transport_fidelity import FidelityResult, fine_item

BASE = np.array([0.0, 0.0, 0.4])


@pytest.fixture(scope="module")
def ik() -> PandaIK:
    return PandaIK(PandaConfig(), BASE)


def test_grip_site_lies_between_the_fingertip_pads(ik: PandaIK) -> None:
    """The grip point is the midpoint of the two fingers' main pads (an independent reference:
    the compiled pad geoms' world centres), on the hand's approach axis."""
    m, d = ik.model, ik.data
    d.qpos[ik.qadr] = HOME_QPOS
    mujoco.mj_forward(m, d)
    pads = []
    for finger in ("left_finger", "right_finger"):
        body = m.body("panda/" + finger).id
        geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == body and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]
        pads.append(d.geom_xpos[max(geoms, key=lambda g: float(m.geom_size[g].prod()))])
    midpoint = (pads[0] + pads[1]) / 2
    assert np.linalg.norm(d.site_xpos[ik.site] - midpoint) < 0.003


@pytest.mark.parametrize(
    ("pos", "angles"),
    [
        ((0.45, 0.0, 0.70), (0.0, math.pi / 2, 0.0)),  # top-down over the region
        ((0.55, -0.15, 0.50), (math.pi / 2, 0.0, 0.0)),  # horizontal, toward +y
        ((0.50, 0.15, 0.58), (math.pi / 2, 0.0, 1.2)),  # rolled as in a pour
    ],
)
def test_ik_reaches_poses_in_the_workspace(ik: PandaIK, pos: tuple, angles: tuple) -> None:
    target, rot = np.asarray(pos), geometry.gripper_rotation(*angles)
    q = HOME_QPOS.copy()
    for _ in range(20):  # a few control steps' worth of iterations from home
        q = ik.solve(q, target, rot)
    reached, turned = ik.forward(q)
    assert np.linalg.norm(reached - target) < 0.003
    twin = rot @ geometry.rot_x(math.pi)  # the fingers are symmetric: either grasps alike
    err = min(geometry.angle_between_rotations(turned, r) for r in (rot, twin))
    assert math.degrees(err) < 2.0
    assert np.all(q >= ik.lo) and np.all(q <= ik.hi)


def test_ik_stays_inside_joint_limits_for_an_unreachable_pose(ik: PandaIK) -> None:
    q = ik.solve(HOME_QPOS, np.array([1.5, 0.0, 0.4]), geometry.gripper_rotation(0.0, math.pi / 2))
    assert np.all(q >= ik.lo) and np.all(q <= ik.hi) and np.all(np.isfinite(q))


def test_rotation_vector_matches_its_definition() -> None:
    axis = np.array([0.3, -0.5, 0.81])
    axis /= np.linalg.norm(axis)
    for angle in (0.0, 0.4, 2.5, math.pi - 1e-3):
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        rot = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k  # Rodrigues
        assert np.allclose(geometry.rotation_vector(rot), axis * angle, atol=1e-6)


def test_fill_lies_in_the_cavity_without_overlaps() -> None:
    shape = ContainerShape()
    contents = Contents("granular", 90, radius=0.004)
    points = fill_positions(shape, contents)
    assert points.shape == (90, 3)
    assert np.all(inside_container(points, shape))
    # every particle clears the wall and base by its radius
    assert np.all(np.hypot(points[:, 0], points[:, 1]) + contents.radius <= shape.top_radius - shape.wall)
    assert np.all(points[:, 2] - contents.radius >= shape.wall)
    gaps = np.linalg.norm(points[:, None] - points[None], axis=2) + np.eye(90)
    assert gaps.min() >= 2 * contents.radius


def test_container_pieces_close_the_wall() -> None:
    """Every point of the wall's mid-surface is inside some collision piece (no slot a particle
    could pass), and the visual shell's radius at the rim is the shape's."""
    shape = ContainerShape()
    model = container_model(shape)
    assert len(model.collision) == shape.segments + 1
    pieces = [trimesh.Trimesh(v, f) for v, f in model.collision[1:]]
    angles = np.linspace(0, 2 * math.pi, 181)
    for z in (0.01, shape.height / 2, shape.height - 0.005):
        r = shape.inner_radius(z) + shape.wall / 2
        pts = np.stack([r * np.cos(angles), r * np.sin(angles), np.full_like(angles, z)], axis=1)
        covered = np.any([p.contains(pts) for p in pieces], axis=0)
        assert covered.all()
    assert np.isclose(np.hypot(*model.vertices[:, :2].T).max(), shape.top_radius, atol=1e-3)


def test_points_on_plate_counts_the_disc_and_height() -> None:
    top = np.array([0.5, 0.15, 0.416])
    pts = np.array(
        [
            [0.5, 0.15, 0.42],  # on it
            [0.59, 0.15, 0.42],  # inside the 0.1 m disc
            [0.61, 0.15, 0.42],  # outside
            [0.5, 0.15, 0.47],  # 5.4 cm above: too high
            [0.5, 0.15, 0.40],  # under the top (on the table)
        ]
    )
    assert points_on_plate(pts, top, 0.10).tolist() == [True, True, False, False, False]


def test_bad_items_and_scenes_fail_with_one_line_errors() -> None:
    block = primitive_object("box", (0.05, 0.05, 0.05))
    with pytest.raises(ConfigError, match=r"items\[sand\]: a granular item needs a container"):
        TransportItem("sand", "granular", block).validate()
    with pytest.raises(ConfigError, match=r"contents.count: expected an integer >= 1"):
        TransportItem("sand", "granular", block, ContainerShape(), Contents("granular", 0)).validate()
    with pytest.raises(ConfigError, match=r"do not fit in the cup \(room for"):
        TransportItem("sand", "granular", block, ContainerShape(), Contents("granular", 5000)).validate()
    with pytest.raises(ConfigError, match=r"scene.plate_offset_y: the plate's far edge is .* expected within"):
        TransportSceneConfig(plate_offset_y=0.9).validate()
    with pytest.raises(ConfigError, match=r"a rigid item holds no particles"):
        TransportItem("cup", "rigid", block, ContainerShape(), Contents()).validate()


def test_env_api_and_check_env() -> None:
    env = gym.make("vbes/Transport-v0", max_episode_steps=5)
    u = env.unwrapped
    assert isinstance(u, TransportEnv)
    check_env(u, skip_render_check=True)
    obs, info = env.reset(seed=3, options={"item": 0})
    assert obs["observation"].shape == (u.observation_space["observation"].shape[0],)
    assert info["kind"] == "rigid"
    lo = u.config.scene.region_center[:2] - np.asarray(u.config.scene.region_size) / 2
    assert np.all(np.asarray(info["pose"][:2]) >= lo)
    obs, reward, _, _, info = env.step(np.zeros(7, dtype=np.float32))
    assert reward == float(u.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
    batch = u.compute_reward(np.array([[0.2], [0.7]]), np.array([[0.5], [0.5]]), None)
    assert batch.tolist() == [-1.0, 0.0]
    with pytest.raises(ConfigError, match="reset options: unknown key 'goal'"):
        env.reset(options={"goal": 1})


def _pour_or_set_down(env: TransportEnv, pour: bool) -> dict:
    """A side grasp 8 mm past the cup's axis, a carry over the plate, then a 120-degree roll
    (pour) or a set-down and release; returns the last step's info."""
    env.reset(seed=0, options={"item": 1, "pose": (0.5, -0.1, 0.0)})
    st = env.abstract_state()
    c, h = st.box_center, st.box_half_extents
    rot = geometry.gripper_rotation(math.pi / 2, 0.0, 0.0)
    grasp = np.array([c[0], c[1] + 0.008, c[2] - h[2] + 0.055])
    plate = env.config.scene.plate_center
    over = np.array([plate[0], plate[1], plate[2] + (0.18 if pour else 0.07)])
    plan = [(grasp - [0, 0.12, 0], 1.0, None, 60), (grasp, 1.0, 0.006, 40), (None, 0.0, None, 15)]
    plan += [(grasp + [0, 0, 0.15], 0.0, 0.006, 40), (over, 0.0, 0.006, 70)]
    info: dict = {}

    def go(target, turn, fingers, step, steps) -> None:
        nonlocal info
        for _ in range(steps):
            st = env.abstract_state()
            aim = st.grip_pos if target is None else target
            info = env.step(transport_action(st, aim, turn, fingers, env.config.control.max_dpos, step))[4]

    for target, fingers, step, steps in plan:
        go(target, rot, fingers, step, steps)
    if pour:
        for k in range(60):
            go(over, geometry.gripper_rotation(math.pi / 2, 0.0, math.radians(2 * (k + 1))), 0.0, None, 1)
        go(over, geometry.gripper_rotation(math.pi / 2, 0.0, math.radians(120)), 0.0, None, 40)
    else:
        go(None, rot, 1.0, None, 25)
        go(over + [0, -0.08, 0.05], rot, 1.0, None, 25)
    return info


def test_a_pour_succeeds_and_a_set_down_cup_does_not() -> None:
    """The success rule's point: grains poured onto the plate count, grains still in a cup that
    stands on the plate do not."""
    cup = ContainerShape()
    item = TransportItem("cup-grains", "granular", container_model(cup), cup, Contents("granular", 60))
    env = TransportEnv(items=[item, item], max_episode_steps=400)
    poured = _pour_or_set_down(env, pour=True)
    assert not poured["blowup"]
    assert poured["on_plate"] >= 0.5 and poured["is_success"] == 1.0
    set_down = _pour_or_set_down(env, pour=False)
    assert not set_down["blowup"]
    assert set_down["on_plate"] < 0.1 and set_down["is_success"] == 0.0
    assert float(np.mean(env.data.qpos[env.scene.finger_qpos])) > 0.5 * FINGER_RANGE


def test_transport_library_is_13_angles_times_place_and_pour() -> None:
    spec = library_spec("transport-26")
    assert spec.task == "transport" and len(spec.behaviors) == 26
    behaviors = build_library(spec)
    angles = {(b.params.approach, b.params.yaw_deg, b.params.elevation_deg) for b in behaviors}
    assert len(angles) == 13
    for mode in ("place", "pour"):
        assert sum(b.params.mode == mode for b in behaviors) == 13
    with pytest.raises(ConfigError, match=r"elevation_deg: expected 90 for top, 0..75 for side grasps"):
        make_behavior(BehaviorSpec("x", "transport", {"approach": "top", "elevation_deg": 45.0}))


def test_library_place_moves_a_block_and_pour_empties_a_cup_but_place_does_not() -> None:
    """The task's point on two items: a block is placed (a rigid item rests on the plate), a cup
    of grains is poured (success) or set down on the plate full (failure)."""
    cup = ContainerShape()
    block = TransportItem("block", "rigid", primitive_object("box", (0.05, 0.05, 0.05)))
    grains = TransportItem("cup-grains", "granular", container_model(cup), cup, Contents("granular", 60))
    env = TransportEnv(items=[block, grains], max_episode_steps=420)
    lib = {b.name: b for b in build_library(library_spec("transport-26"))}
    pose = {"pose": (0.5, -0.1, 0.0)}
    placed = run_episode(env, lib["place-top-y000"], seed=0, options={"item": 0, **pose})
    assert placed.success and not placed.blowup
    poured = run_episode(env, lib["pour-right-e00"], seed=0, options={"item": 1, **pose})
    assert poured.success and env.on_plate() >= 0.5
    set_down = run_episode(env, lib["place-right-e00"], seed=0, options={"item": 1, **pose})
    assert not set_down.success and env.on_plate() < 0.1


def test_transport_catalogue_has_the_paper_counts_split_by_item() -> None:
    cat = build_transport_catalogue(transport_catalogue_config("transport-small"))
    kinds = [item.kind for item in cat.items.values()]
    assert (kinds.count("rigid"), kinds.count("granular"), kinds.count("liquid")) == (20, 20, 12)
    test = [cat.items[n].kind for n, s in cat.split.items() if s == "test"]
    assert (test.count("rigid"), test.count("granular"), test.count("liquid")) == (5, 5, 4)
    assert len(cat.split_items("train")) == 38 and not cat.rejected
    # the test items are of as many families / container kinds as there are test items
    assert len({cat.items[n].model.category for n, s in cat.split.items() if s == "test" and "rigid" in n}) <= 5
    for split in ("train", "test"):
        assert {cat.split[c.object] for c in cat.configurations[split]} == {split}
    assert len(cat.configurations["train"]) == 76 and len(cat.configurations["test"]) == 28
    for item in cat.items.values():
        item.validate()  # every fill fits its container
        if item.kind == "rigid":
            assert min(item.model.extents[:2]) <= 0.07 + 1e-9  # the narrow side fits the grip
    again = build_transport_catalogue(transport_catalogue_config("transport-small"))
    assert [c.object for c in again.configurations["test"]] == [c.object for c in cat.configurations["test"]]
    with pytest.raises(ConfigError, match=r"catalogue 'transport-huge': not a transport preset"):
        transport_catalogue_config("transport-huge")
    with pytest.raises(ConfigError, match=r"catalogue.test_liquid: expected a count in 0..11"):
        TransportCatalogueConfig(test_liquid=12).validate()


def test_capacity_is_the_lattice_below_the_rim() -> None:
    """Counted by hand: a straight 3 cm jar, 5 mm walls, 5 mm particles on a 10.5 mm lattice: each
    layer holds the 3 x 3 grid (the corners are 14.8 mm out, inside the 19.75 mm clear radius),
    and layers at z = 10.25, 20.75, 31.25 and 41.75 mm fit under the 50 mm rim."""
    shape = ContainerShape(bottom_radius=0.03, top_radius=0.03, height=0.05, wall=0.005)
    assert capacity(shape, 0.005) == 36
    points = lattice(shape, 0.005)
    assert np.allclose(sorted(set(np.round(points[:, 2], 5))), [0.01025, 0.02075, 0.03125, 0.04175])


def test_collection_on_transport_records_what_the_behaviors_do(tmp_path) -> None:
    """A transport store (its first configuration: a rigid item; two behaviors) holds the four
    rig views and, per trial, the outcome the same behavior has run alone from the same start."""
    config = CollectConfig(
        catalogue="transport-tiny", library="transport-26", split="train", behaviors_per_scene=2, max_configurations=1
    )
    out = tmp_path / "store"
    report = collect(config, out, workers=1, progress=False)
    assert (report.new_scenes, report.new_trials) == (1, 2)
    store = SceneStore.open(out)
    assert store.header["collect"]["task"] == "transport" and store.header["catalogue"]["kind"] == "transport"
    assert store.read("scenes/rgb", [0]).shape == (1, 4, 128, 128, 3)
    resolved = resolve(config)
    scene = resolved.plan[0]
    env = TransportEnv()
    lib = build_library(library_spec("transport-26"))
    conf = resolved.catalogue.configurations["train"][0]
    options = resolved.catalogue.reset_options(conf, np.asarray(scene.xy))
    trials = zip(scene.behaviors, scene.trial_seeds, strict=True)
    alone = [run_episode(env, lib[b], seed, options).success for b, seed in trials]
    assert store.read("trials/success", [0])[0].tolist() == [int(s) for s in alone]
    assert np.allclose(store.read("scenes/box_center", [0])[0][:2], scene.xy, atol=0.02)


def test_a_start_overlapping_the_plate_is_moved_off_it() -> None:
    env = TransportEnv()
    item = env.items[1]
    sc = env.config.scene
    plate = sc.plate_center
    radius = float(np.max(np.linalg.norm(item.model.hull_vertices[:, :2], axis=1)))
    x, y = env.off_plate(item, (float(plate[0]) + 0.03, float(plate[1]) - 0.08))
    assert x == pytest.approx(float(plate[0]) + 0.03)
    assert math.hypot(x - plate[0], y - plate[1]) == pytest.approx(sc.plate_radius + radius + 0.01)
    assert env.off_plate(item, (0.5, -0.2)) == (0.5, -0.2)  # far from the plate: unchanged


def test_fine_fill_keeps_volume_and_mass_and_the_summary_counts() -> None:
    cup = ContainerShape()
    item = TransportItem("c", "liquid", container_model(cup), cup, Contents("liquid", 50, radius=0.0045, mass=0.0006))
    fine = fine_item(item, 1000)
    c, f = item.contents, fine.contents
    assert f.count == 1000 and f.kind == "liquid"
    assert f.count * f.radius**3 == pytest.approx(c.count * c.radius**3)
    assert f.count * f.mass == pytest.approx(c.count * c.mass)
    fine.validate()  # the fine fill fits the same cup
    with pytest.raises(ConfigError, match="a rigid item has no particles"):
        fine_item(TransportItem("b", "rigid", primitive_object("box", (0.05, 0.05, 0.05))), 1000)
    rows = [{"coarse": a, "fine": b} for a, b in ((1, 1), (0, 0), (0, 0), (1, 0))]
    summary = FidelityResult(rows, 2.0, 10.0).summary()
    assert summary["agreement"]["successes"] == 3 and summary["agreement"]["n"] == 4
    assert summary["agreement_where_either_succeeded"]["successes"] == 1
    assert summary["agreement_where_either_succeeded"]["n"] == 2
    assert summary["time_ratio"] == 5.0


def test_the_selector_grid_moves_to_the_transport_region_unless_set_elsewhere() -> None:
    header = {"env": {"scene": {"region_center_xy": [0.5, -0.1], "table_height": 0.4}}}
    center = scene_center(header)
    assert center == (0.5, -0.1, 0.4)
    assert scene_center({"env": {"scene": {"table_center_xy": [1.3, 0.75], "table_height": 0.4}}}) == (1.3, 0.75, 0.4)
    data = DataSplits([], [], ["a"], "lib", scene_center=center)
    placed = place_grid(preset("tiny"), data)
    assert tuple(placed.model.table_top_center) == center
    fetch = DataSplits([], [], ["a"], "lib", scene_center=(1.3, 0.75, 0.4))
    assert place_grid(preset("tiny"), fetch).model.table_top_center == preset("tiny").model.table_top_center
    elsewhere = preset("tiny")
    elsewhere.model.table_top_center = (0.0, 0.0, 0.4)
    with pytest.raises(ConfigError, match=r"model.table_top_center: \[0.0, 0.0, 0.4\] is not where the data's scenes"):
        place_grid(elsewhere, data)
    assert isinstance(placed, TrainConfig)


def test_evaluation_rigs_on_transport_include_an_unseen_one_that_renders() -> None:
    env = TransportEnv()
    env_dict = to_dict(env.config)
    rigs = resolve_rigs(EvalConfig(library="transport-26", catalogue="transport-tiny"), env_dict)
    assert set(rigs) == {"training", "unseen"}
    unseen = rigs["unseen"]["views"]
    assert [v["distance"] for v in unseen] == [1.2] * 4
    assert [v["azimuth_deg"] - az for v, (az, _) in zip(unseen, RIG_VIEWS, strict=True)] == [25.0] * 4
    assert np.allclose(table_center(env_dict), env.config.scene.workspace_center)
    env.reset(seed=0, options={"item": 0})
    rig = CameraRig(from_dict(CameraRigConfig, rigs["unseen"]), env.config.scene.workspace_center)
    views = env.render_cameras(rig.cameras[:3])
    assert [v.rgb.shape for v in views] == [(128, 128, 3)] * 3
    assert np.allclose(views[0].world_T_cam, rig.cameras[0].world_T_cam)
    trained = env.render_views(camera_ids=[0])[0]
    assert not np.array_equal(trained.rgb, views[0].rgb)  # another camera sees another image
    assert np.allclose(env.render_views(camera_ids=[0])[0].rgb, trained.rgb)  # the slots were restored


def test_report_groups_transport_categories_by_item_type() -> None:
    groups = category_groups({"rigid/can", "rigid/fruit", "liquid/cup", "granular/cup"})
    assert list(groups) == ["granular", "granular/cup", "liquid", "liquid/cup", "rigid", "rigid/can", "rigid/fruit"]
    assert groups["rigid"] == {"rigid/can", "rigid/fruit"} and groups["liquid/cup"] == {"liquid/cup"}
    assert category_groups({"bowl", "can"}) == {"bowl": {"bowl"}, "can": {"can"}}  # other tasks: unchanged


def test_reproduce_has_transport_scales_on_the_transport_catalogues() -> None:
    tiny, small = scale_of("transport", "tiny"), scale_of("transport", "small")
    assert (tiny.catalogue, small.catalogue) == ("transport-tiny", "transport-small")
    assert tiny.library == small.library == "transport-26" and tiny.behaviors_per_scene is None
    assert tiny.abstract_3d is None and tiny.real_rows == ()
    with pytest.raises(ConfigError, match="no preset for task 'transport' at scale 'paper'"):
        scale_of("transport", "paper")


def test_the_transport_table_has_no_abstract_3d_row() -> None:
    assert "abstract-3d" not in table_policies("transport")
    assert table_policies("grasp") == list(TABLE_POLICIES)
    assert {"vbes", "abstract-3d-image", "random", "best-single"} <= set(table_policies("transport"))


def test_transport_imitation_is_behavior_cloning_alone_and_its_teachers_refuse_feedback():
    from vbes.pipeline.scales import scale_of

    assert scale_of("transport", "small").imitation.dagger_iterations == 0
    assert scale_of("grasp", "small").imitation.dagger_iterations == 1
    env = gym.make("vbes/Transport-v0", config={"cameras": {"views_per_episode": 1}}, disable_env_checker=True)
    env.reset(seed=0)
    behavior = build_library(library_spec("transport-26"))[0]
    state = env.unwrapped.abstract_state()
    behavior.reset(state, env.unwrapped.config.control)
    with pytest.raises(ConfigError, match=r"transport behaviors give no feedback on states they did not drive"):
        behavior.feedback(state)
    env.close()
