"""Behaviors: registry and specs, grasp controller geometry and physics, pushers, evaluation."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pytest

from vbes import geometry
from vbes.behaviors import (
    Behavior,
    BehaviorSpec,
    LibrarySpec,
    build_library,
    grasp_library_spec,
    kinds,
    make_behavior,
    register,
    run_episode,
    scripted_push_library_spec,
)
from vbes.cli import main
from vbes.config import ConfigError
from vbes.evaluation import Rate, wilson_interval
from vbes.sim import ENV_IDS
from vbes.sim.scripted import pose_action
from vbes.workflows.library_eval import EvalResult, heatmap_png


@dataclass
class HoverParams:
    height: float = 0.1


@register("test-hover")
class Hover(Behavior):
    """A user behavior defined outside vbes: hold the gripper above the object."""

    Params = HoverParams

    def reset(self, state, control):
        self.control = control
        self.target = state.box_center + [0.0, 0.0, self.params.height]

    def act(self, state):
        return pose_action(self.control, state, self.target)


def test_grasp_library_has_the_papers_30_controllers(tmp_path):
    spec = grasp_library_spec()
    library = build_library(spec)
    assert len(library) == 30 and len({b.name for b in library}) == 30
    params = [b.params for b in library]
    tops = [p for p in params if p.approach == "top"]
    assert sorted({p.yaw_deg for p in tops}) == [0, 30, 60, 90, 120, 150]
    assert {p.depth for p in params} == {0.010, 0.023}
    sides = [p for p in params if p.approach != "top"]
    assert {p.approach for p in sides} == {"right", "left", "far"}
    assert all(45 <= p.elevation_deg <= 81 for p in sides)
    path = tmp_path / "lib.json"
    spec.save(path)
    again = LibrarySpec.load(path)
    assert again == spec
    assert [b.params for b in build_library(again)] == params
    assert library[0].spec().params["depth"] == 0.01 and "pregrasp" in library[0].spec().params


def test_user_kinds_register_from_outside_and_bad_specs_fail_with_one_line(tmp_path):
    assert "test-hover" in kinds() and "grasp" in kinds()
    hover = make_behavior(BehaviorSpec("hover", "test-hover", {"height": 0.2}))
    assert hover.params.height == 0.2
    cases = [
        (BehaviorSpec("x", "teleport"), r"behavior\.kind: unknown behavior kind 'teleport'"),
        (BehaviorSpec("x", "grasp", {"yaw": 3}), r"behavior\.params\.yaw: unknown option"),
        (BehaviorSpec("x", "grasp", {"depth": "deep"}), r"behavior\.params\.depth: expected a number"),
        (BehaviorSpec("x", "grasp", {"approach": "below"}), r"behavior\.params\.approach: expected one of"),
        (
            BehaviorSpec("x", "grasp", {"approach": "right", "elevation_deg": 0.0}),
            r"behavior\.params\.elevation_deg: expected an angle",
        ),
    ]
    for spec, message in cases:
        with pytest.raises(ConfigError, match=message):
            make_behavior(spec)
    with pytest.raises(ConfigError, match="appears twice"):
        build_library(LibrarySpec("l", "grasp", [BehaviorSpec("a", "grasp"), BehaviorSpec("a", "grasp")]))
    with pytest.raises(TypeError, match="Behavior subclass"):
        register("nope")(object)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"name": "l", "task": "grasp", "version": 99, "behaviors": []}))
    with pytest.raises(ConfigError, match="version: expected 1"):
        LibrarySpec.load(bad)
    bad.write_text(json.dumps({"name": "l", "task": "grasp", "version": 1, "behaviors": [{"name": "a", "kind": "zz"}]}))
    with pytest.raises(ConfigError, match=r"bad\.json\.behaviors\[0\]\.kind: unknown behavior kind"):
        LibrarySpec.load(bad)
    with pytest.raises(ConfigError, match="no such library spec"):
        LibrarySpec.load(tmp_path / "missing.json")


def _state(center, half, goal):
    from vbes.sim.env import AbstractState

    return AbstractState(
        grip_pos=np.array([1.3, 0.75, 0.7]),
        grip_rot=geometry.gripper_rotation(0.0, math.pi / 2),
        finger_pos=np.array([0.05, 0.05]),
        object_centroid=np.asarray(center, float),
        object_quat=np.array([1.0, 0, 0, 0]),
        box_center=np.asarray(center, float),
        box_half_extents=np.asarray(half, float),
        goal=np.asarray(goal, float),
    )


def test_grasp_points_pregrasp_and_carry_follow_the_box():
    from vbes.sim.env import ControlConfig

    lib = {b.name: b for b in build_library(grasp_library_spec())}
    s = _state([1.3, 0.8, 0.45], [0.04, 0.03, 0.05], [1.2, 0.7, 0.65])
    top = lib["top-y090-d23"]
    top.reset(s, ControlConfig(orientation="absolute"))
    assert np.allclose(top.grasp, [1.3, 0.8, 0.5 - 0.023])
    assert np.allclose(top.pre, top.grasp + [0, 0, 0.08])
    assert np.allclose(top.rotation[:, 1], [-1, 0, 0], atol=1e-9)  # yaw 90: fingers close along x
    assert np.allclose(top.carry, top.grasp + (s.goal - s.box_center))
    right = lib["right-e45-d10"]
    right.reset(s, ControlConfig(orientation="absolute"))
    approach = right.rotation[:, 0]
    assert np.allclose(approach, [0, math.cos(math.pi / 4), -math.sin(math.pi / 4)], atol=1e-9)
    edge = np.array([1.3, 0.8 - 0.03, 0.5])
    assert np.allclose(right.grasp, edge + 0.01 * approach)
    assert np.allclose(right.pre, right.grasp - 0.08 * approach)
    closing = right.rotation[:, 1]
    assert abs(closing[0]) < 1e-9 and abs(closing[1]) > 0.5  # across the -y wall, not along it
    far = lib["far-e81-d23"]
    far.reset(s, ControlConfig(orientation="absolute"))
    assert far.rotation[0, 0] < 0  # from +x toward the centre
    # an action is the env's layout: 7-D in absolute mode, angles in [-1, 1]
    a = far.act(s)
    assert a.shape == (7,) and np.all(np.abs(a) <= 1.0)


def test_top_grasp_lifts_a_can_and_a_side_grasp_lifts_a_bowl_by_its_rim():
    from vbes.objects.catalogue import procedural_object
    from vbes.objects.model import default_objects

    env = gym.make(ENV_IDS["grasp"])
    lib = {b.name: b for b in build_library(grasp_library_spec())}
    can = default_objects()[1]
    top = lib["top-y000-d10"]
    result = run_episode(env, top, seed=3, options={"object": can})
    assert result.success and result.final_distance < 0.05 and result.steps == 100
    assert top.done  # carried to the goal and holding
    bowl = procedural_object("bowl", 2)
    result = run_episode(env, lib["right-e45-d10"], seed=3, options={"object": bowl})
    assert result.success, result
    # and the same bowl defeats a top-centre grasp: fingers cannot span it
    assert not run_episode(env, lib["top-y000-d10"], seed=3, options={"object": bowl.scaled(1.5)}).success
    env.close()


def test_the_feedback_form_of_a_grasp_reads_its_phase_off_the_state():
    """DAgger's teacher: the same targets, the phase from where the gripper, fingers and object
    are, so a state the phase machine never reached gets the action that state calls for."""
    from vbes.sim.env import ControlConfig

    top = {b.name: b for b in build_library(grasp_library_spec())}["top-y090-d23"]
    s = _state([1.3, 0.8, 0.45], [0.04, 0.03, 0.05], [1.2, 0.7, 0.65])
    control = ControlConfig(orientation="absolute")
    top.reset(s, control)
    # the start: same as the phase machine (to the pre-grasp, fingers open)
    assert np.allclose(top.feedback(s), top.act(s))
    # fingers closed on nothing, far above the object: reopen and go to the pre-grasp
    top.reset(s, control)
    for _ in range(80):  # the phase machine times out of its phases meanwhile
        top.act(s)
    assert top.phase in ("close", "carry", "hold")
    closed_far = dataclasses.replace(s, finger_pos=np.array([0.01, 0.01]))
    a = top.feedback(closed_far)
    assert top.phase == "pregrasp" and a[-1] == 1.0
    assert np.dot(a[:3], top.pre - s.grip_pos) > 0
    # at the grasp point, fingers open: close and hold still
    at = dataclasses.replace(s, grip_pos=top.grasp.copy(), grip_rot=top.rotation.copy())
    a = top.feedback(at)
    assert top.phase == "close" and a[-1] == -1.0 and np.allclose(a[:3], 0.0, atol=1e-6)
    # ... fingers closed on the object and still: carry towards the goal
    a = top.feedback(dataclasses.replace(at, finger_pos=np.array([0.03, 0.03])))
    assert top.phase == "carry" and a[-1] == -1.0 and np.dot(a[:3], top.carry - top.grasp) > 0
    # the object lifted in closed fingers, anywhere: keep carrying
    lifted = dataclasses.replace(
        s,
        grip_pos=s.grip_pos + [0.0, 0.0, 0.1],
        finger_pos=np.array([0.03, 0.03]),
        object_centroid=s.object_centroid + [0.0, 0.0, 0.05],
    )
    assert top.feedback(lifted)[-1] == -1.0 and top.phase == "carry"


def test_the_feedback_form_grasps_as_the_phase_machine_does():
    from vbes.objects.model import default_objects

    env = gym.make(ENV_IDS["grasp"])
    raw = env.unwrapped
    top = {b.name: b for b in build_library(grasp_library_spec())}["top-y000-d10"]
    env.reset(seed=3, options={"object": default_objects()[1]})
    state = raw.abstract_state(True)
    top.reset(state, raw.config.control)
    phases = []
    while True:
        _, _, terminated, truncated, info = env.step(top.feedback(state))
        state = raw.abstract_state(True)
        phases.append(top.phase)
        if terminated or truncated:
            break
    assert info["is_success"] and info["distance"] < 0.05
    first = {p: phases.index(p) for p in ("pregrasp", "approach", "close", "carry")}
    assert first["pregrasp"] < first["approach"] < first["close"] < first["carry"]
    env.close()


def test_scripted_pusher_moves_the_block_to_the_goal():
    env = gym.make(ENV_IDS["push"], task={"max_episode_steps": 200})
    pusher = build_library(scripted_push_library_spec())[2]
    raw = env.unwrapped
    result = run_episode(env, pusher, seed=0, options={"object": 0})
    assert result.success and not result.blowup
    assert np.linalg.norm(raw.abstract_state().object_centroid[:2] - raw.abstract_state().goal[:2]) < 0.05
    env.close()


def test_wilson_interval_matches_reference_values():
    # references: statsmodels proportion_confint(method="wilson")
    assert wilson_interval(5, 10) == pytest.approx((0.236593, 0.763407), abs=1e-6)
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.277533), abs=1e-6)
    assert wilson_interval(10, 10) == pytest.approx((0.722467, 1.0), abs=1e-6)
    assert str(Rate(3, 4)).startswith("0.750 [")
    for n in (3, 12, 60):  # the ends are exact, never float noise beyond the rate
        assert wilson_interval(0, n)[0] == 0.0 and wilson_interval(n, n)[1] == 1.0


def test_summary_oracle_best_single_and_heatmap():
    rows = [
        {"category": "a", "x": 1, "y": 0},
        {"category": "a", "x": 1, "y": 0},
        {"category": "b", "x": 0, "y": 1},
        {"category": "b", "x": 0, "y": 0},
    ]
    s = EvalResult(["x", "y"], rows, 1.0).summary()
    assert s["oracle"]["rate"] == 0.75 and s["best_single"]["name"] == "x" and s["best_single"]["rate"] == 0.5
    assert s["per_category"]["b"]["best"] == "y" and s["distinct_best_per_category"] == 2
    png = heatmap_png(EvalResult(["x", "y"], rows, 1.0), "t")
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_user_behavior_runs_in_library_evaluate(tmp_path, capsys):
    spec = LibrarySpec(
        "mixed",
        "grasp",
        [BehaviorSpec("hover", "test-hover", {"height": 0.15}), BehaviorSpec("top", "grasp", {"depth": 0.01})],
    )
    path = tmp_path / "mixed.json"
    spec.save(path)
    args = ["library", "evaluate", str(path), "--catalogue", "grasp-tiny", "--max-configurations", "3"]
    assert main([*args, "--workers", "1", "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "2 behaviors x 3 episodes" in out
    folder = tmp_path / "out" / "mixed-grasp-tiny-train"
    with open(folder / "success.csv") as f:
        table = list(csv.DictReader(f))
    assert len(table) == 3 and {"hover", "top"} <= set(table[0])
    assert all(r["hover"] == "0" for r in table)  # hovering never lifts anything
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["per_behavior"]["hover"]["rate"] == 0.0 and summary["oracle"]["n"] == 3
    assert (folder / "heatmap.png").stat().st_size > 1000
    assert main(["library", "evaluate", "no-such-library"]) == 2
    assert "not a built-in library" in capsys.readouterr().err


def test_entry_point_kinds_are_loaded(monkeypatch):
    import vbes.behaviors.base as base

    loaded = []

    class FakeEntryPoint:
        def load(self):
            loaded.append(True)

            @register("from-entry-point")
            class FromEntryPoint(Hover):
                pass

    monkeypatch.setattr(base, "_ENTRY_POINTS_LOADED", False)
    monkeypatch.setattr(base, "entry_points", lambda group: [FakeEntryPoint()] if group == "vbes.behaviors" else [])
    assert "from-entry-point" in kinds() and loaded == [True]
    kinds()
    assert loaded == [True]  # entry points are loaded once


def test_grasp_mirror_images_pair_sides_and_yaws_and_other_kinds_have_none():
    from vbes.behaviors.base import mirror_permutation
    from vbes.behaviors.library import library_spec

    spec = grasp_library_spec()
    names = [b.name for b in spec.behaviors]
    perm = mirror_permutation(spec)
    assert [perm[perm[i]] for i in range(len(perm))] == list(range(len(perm)))  # an involution
    pairs = {names[i]: names[j] for i, j in enumerate(perm)}
    expected = {"top-y000-d10": "top-y000-d10", "top-y090-d23": "top-y090-d23", "top-y060-d23": "top-y120-d23"}
    expected |= {"left-e81-d10": "right-e81-d10", "far-e45-d23": "far-e45-d23", "top-y150-d10": "top-y030-d10"}
    assert {k: pairs[k] for k in expected} == expected
    assert sum(i != j for i, j in enumerate(perm)) == 20  # per depth: 4 top yaws and 3 + 3 sides move
    with pytest.raises(ConfigError, match=r"behavior .top-y030-d10. has no mirror image \(it is not in the library\)"):
        mirror_permutation(LibrarySpec("half", "grasp", spec.behaviors[:2]))
    with pytest.raises(ConfigError, match="kind 'push-scripted' has none"):
        mirror_permutation(library_spec("push-scripted"))


def test_grasp_turned_images_move_yaws_and_sides_and_none_come_from_the_robots_side():
    from vbes.behaviors.base import turn_sources
    from vbes.behaviors.library import library_spec

    spec = grasp_library_spec()
    names = [b.name for b in spec.behaviors]

    def pairs(k):
        return {names[j]: (names[i] if i >= 0 else None) for j, i in enumerate(turn_sources(spec, k))}

    # turned a quarter counter-clockwise, the face now on the left was the far one and the face
    # now on the right was the near one (no grasp); a top grasp at yaw y acts as one at y - 90 did
    one = pairs(1)
    assert one["left-e63-d10"] == "far-e63-d10" and one["far-e45-d23"] == "right-e45-d23"
    assert one["right-e81-d10"] is None and one["top-y000-d10"] == "top-y090-d10"
    assert one["top-y120-d23"] == "top-y030-d23"
    two, three = pairs(2), pairs(3)
    assert two["left-e45-d10"] == "right-e45-d10" and two["far-e45-d10"] is None
    assert all(two[n] == n for n in names if n.startswith("top"))
    assert three["right-e45-d10"] == "far-e45-d10" and three["left-e45-d10"] is None
    assert turn_sources(spec, 4) == turn_sources(spec, 0) == list(range(len(names)))
    # a half turn is two quarter turns wherever both are defined
    src1, src2 = turn_sources(spec, 1), turn_sources(spec, 2)
    assert all(src2[j] == src1[src1[j]] for j in range(len(names)) if src1[j] >= 0 and src1[src1[j]] >= 0)
    assert sum(i < 0 for i in src1) == sum(i < 0 for i in src2) == 6  # the 3 x 2 grasps of one side
    assert set(turn_sources(library_spec("push-scripted"), 1)) == {-1}


TURN_PAIR = ("top-y000-d10", "top-y090-d10")


def test_a_mirrored_object_settles_as_the_mirror_image_and_the_check_counts_agreement(tmp_path, capsys):
    import trimesh

    from vbes.objects.catalogue import procedural_object
    from vbes.workflows.mirror_check import mirrored_rotation

    mug = procedural_object("mug", 1)  # a handle on one side: not its own mirror image
    image = mug.mirrored()
    com, inertia = mug.mass_properties()
    com_m, inertia_m = image.mass_properties()
    flip = np.diag([1.0, -1.0, 1.0])
    np.testing.assert_allclose(com_m, com * [1, -1, 1], atol=1e-9)
    np.testing.assert_allclose(inertia_m, flip @ inertia @ flip, atol=1e-12)
    volume = trimesh.Trimesh(image.vertices, image.faces, process=False).volume
    assert volume == pytest.approx(trimesh.Trimesh(mug.vertices, mug.faces, process=False).volume) and volume > 0
    tilt = geometry.rot_z(0.7) @ geometry.rot_x(math.pi / 2)
    np.testing.assert_allclose(mirrored_rotation(tilt), geometry.rot_z(-0.7) @ geometry.rot_x(-math.pi / 2), atol=1e-12)
    # settled in the simulator: the mirrored object rests at the mirror image of the original's box
    env = gym.make(ENV_IDS["grasp"])
    raw = env.unwrapped
    y0 = float(raw.config.scene.table_top_center[1])
    boxes = []
    for obj, yaw, y in ((mug, 0.9, y0 + 0.04), (image, -0.9, y0 - 0.04)):
        env.reset(seed=5, options={"object": obj, "object_yaw": yaw, "object_xy": [0.02, y]})
        s = raw.abstract_state()
        boxes.append((s.box_center, s.box_half_extents))
    env.close()
    (c, h), (c_m, h_m) = boxes
    np.testing.assert_allclose(c_m, [c[0], 2 * y0 - c[1], c[2]], atol=2e-3)
    np.testing.assert_allclose(h_m, h, atol=2e-3)
    # the check on a pair of mirror-image behaviors: 3 runs x 2 behaviors x 2 configurations
    spec = LibrarySpec(
        "pair", "grasp", [b for b in grasp_library_spec().behaviors if b.name.startswith("top-y030-d10")]
    )
    spec.behaviors.append(next(b for b in grasp_library_spec().behaviors if b.name == "top-y150-d10"))
    path = tmp_path / "pair.json"
    spec.save(path)
    argv = ["library", "mirror-check", str(path), "--catalogue", "grasp-tiny", "--configurations", "2"]
    assert main([*argv, "--workers", "1", "--json", str(tmp_path / "m.json")]) == 0
    summary = json.loads((tmp_path / "m.json").read_text())
    assert summary["episodes"] == 12 and summary["agreement"]["mirror_image_moved"]["n"] == 4
    assert "agreement with the original, rerun" in capsys.readouterr().out
    assert main([*argv[:-2], "--configurations", "0"]) == 2
    # the quarter-turn check: top-y000 and top-y090 are each other's turned images
    turns = LibrarySpec("turns", "grasp", [b for b in grasp_library_spec().behaviors if b.name in TURN_PAIR])
    turns.save(tmp_path / "turns.json")
    argv = ["library", "mirror-check", str(tmp_path / "turns.json"), "--catalogue", "grasp-tiny"]
    assert (
        main([*argv, "--configurations", "2", "--workers", "1", "--turn", "1", "--json", str(tmp_path / "t.json")]) == 0
    )
    summary = json.loads((tmp_path / "t.json").read_text())
    assert summary["transform"] == "turn 1 x 90 deg" and summary["agreement"]["turned_image_moved"]["n"] == 4
    assert summary["episodes"] == 12 and "turned" in summary["success"]
    with pytest.raises(SystemExit):  # argparse: not a quarter-turn count
        main([*argv, "--turn", "4"])
