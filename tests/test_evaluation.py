"""Closed-loop evaluation: rendering other rigs, rollouts (resumed, refused, replayed live),
the policies, the report and its targets, the reproduce stages and the command's errors.

Small on purpose: push-tiny with 3 scripted pushers, a 3-camera 64 x 64 rig, 2 configurations
x 2 episodes (12 behavior runs).
"""

from __future__ import annotations

import csv
import hashlib
import json
import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from vbes.behaviors.base import LibrarySpec
from vbes.behaviors.library import library_spec
from vbes.cli import main
from vbes.config import ConfigError
from vbes.evaluation.online import Episode, EvalConfig, Replayer, load_rollouts, run_rollouts, table_center
from vbes.evaluation.policies import (
    PolicyContext,
    Scores,
    SelectorPolicy,
    make_policy,
    register_policy,
    score,
)
from vbes.evaluation.report import cell, policy_colors, targets, tick_label, write_report
from vbes.evaluation.run import evaluate
from vbes.pipeline.reproduce import Pipeline
from vbes.sim import ENV_IDS
from vbes.stats import wilson_interval

torch.set_num_threads(1)

SMALL_RIG = {"cameras": {"azimuths_deg": [0, 120, 240], "elevations_deg": [40], "width": 64, "height": 64}}
UNSEEN = {"azimuths_deg": [60, 180, 300], "distance": 0.6}


@pytest.fixture(scope="module")
def library(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("eval-config") / "push-3.json"
    LibrarySpec("push-3", "push", library_spec("push-scripted").behaviors[:3]).save(path)
    return path


@pytest.fixture(scope="module")
def config(library) -> EvalConfig:
    return EvalConfig(
        catalogue="push-tiny",
        library=str(library),
        episodes_per_configuration=2,
        max_configurations=2,
        views=2,
        rigs={"training": {}, "unseen": UNSEEN},
        env=SMALL_RIG,
    )


@pytest.fixture(scope="module")
def run(tmp_path_factory, config) -> Path:
    out = tmp_path_factory.mktemp("eval") / "run"
    run_rollouts(config, out, workers=1, progress=False)
    return out


def test_render_cameras_draws_any_camera_like_the_rig_does():
    env = gym.make(ENV_IDS["push"], config=SMALL_RIG, disable_env_checker=True)
    raw = env.unwrapped
    env.reset(seed=3)
    before = raw.render_views(camera_ids=[0, 1])
    moved = raw.render_cameras([raw.rig.cameras[2], raw.rig.cameras[1]])
    assert np.array_equal(moved[0].rgb, raw.render_views(camera_ids=[2])[0].rgb)
    assert np.array_equal(moved[1].rgb, before[1].rgb)
    np.testing.assert_allclose(moved[1].depth, before[1].depth, atol=1e-5)
    after = raw.render_views(camera_ids=[0, 1])  # the borrowed slots were put back
    assert all(np.array_equal(a.rgb, b.rgb) for a, b in zip(before, after, strict=True))
    with pytest.raises(ConfigError, match="at most 3"):
        raw.render_cameras([raw.rig.cameras[0]] * 4)
    from vbes.sim.cameras import ViewSpec, resolve_view

    big = resolve_view(ViewSpec(width=128, height=128), "big", raw.config.scene.table_top_center)
    with pytest.raises(ConfigError, match="exceeds the rig's 64 x 64"):
        raw.render_cameras([big])
    env.close()


def test_rollouts_record_every_behavior_and_each_rigs_views(run, config):
    r = load_rollouts(run)
    assert len(r.episodes) == 4 and r.rigs == ["training", "unseen"] and r.task == "push"
    assert r.behaviors == [b.name for b in library_spec(config.library).behaviors]
    table = table_center(r.header["env"])
    for ep in r.episodes:
        assert ep.success.shape == (3,) and set(np.unique(ep.success)) <= {0, 1}
        assert len(set(ep.trial_seeds)) == 1  # every behavior meets the same goal
        for rig, distance in (("training", 0.5), ("unseen", 0.6)):
            v = ep.views[rig]
            assert v["rgb"].shape == (2, 64, 64, 3) and v["depth"].shape == (2, 64, 64)
            assert len(set(v["camera_ids"].tolist())) == 2
            eyes = v["world_T_cam"][:, :3, 3]
            np.testing.assert_allclose(np.linalg.norm(eyes - table, axis=1), distance, atol=1e-5)
        assert not np.array_equal(ep.views["training"]["rgb"], ep.views["unseen"]["rgb"])


def test_rollouts_resume_and_refuse_another_config(run, config, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(run, copy)
    gone = copy / "rollouts" / "episode-00002.npz"
    gone.unlink()
    with pytest.raises(ConfigError, match="1 of 4 episodes missing"):
        load_rollouts(copy)
    again = run_rollouts(config, copy, workers=1, progress=False)
    ref = load_rollouts(run)
    assert gone.is_file()
    for a, b in zip(again.episodes, ref.episodes, strict=True):
        assert np.array_equal(a.success, b.success)
        assert np.array_equal(a.views["unseen"]["rgb"], b.views["unseen"]["rgb"])
    other = EvalConfig(**{**config.__dict__, "seed": 2})
    with pytest.raises(ConfigError, match=r"another evaluation \(rollouts.config.seed: 1 recorded, asked 2\)"):
        run_rollouts(other, copy, workers=1, progress=False)


def test_ray_backend_gives_the_same_rollouts(run, config, tmp_path):
    pytest.importorskip("ray")
    on_ray = run_rollouts(config, tmp_path / "ray", workers=1, backend="ray", progress=False)
    for a, b in zip(on_ray.episodes, load_rollouts(run).episodes, strict=True):
        assert np.array_equal(a.success, b.success)
        assert all(np.array_equal(a.views[r]["depth"], b.views[r]["depth"]) for r in on_ray.rigs)


def test_recorded_outcomes_are_what_a_live_run_gives(run):
    r = load_rollouts(run)
    replayer = Replayer(r)
    for ep in r.episodes[:2]:
        for b in range(len(r.behaviors)):
            success, frames = replayer.replay(ep, b)
            assert success == bool(ep.success[b]) and frames[0].ndim == 3
    replayer.close()


def _episode(index: int, success: list[int], category: str = "can") -> Episode:
    z = np.zeros(3, np.float32)
    return Episode(index, index, f"obj-{index}", category, "upright", 1.0, 0.0, index, (0.0, 0.0), (1,) * 3,
                   np.asarray(success), z, z, z, {})  # fmt: skip


def test_reference_policies_choose_as_defined():
    ctx = PolicyContext(["a", "b", "c"], "push", "lib", seed=0, training_success={"a": 0.2, "b": 0.5, "c": 0.4})
    oracle = make_policy("oracle", ctx)
    best = make_policy("best-single", ctx)
    rand = make_policy("random", ctx)
    eps = [_episode(0, [1, 0, 1]), _episode(1, [0, 0, 0]), _episode(2, [1, 1, 0])]
    assert [oracle.choose(e, "r") for e in eps] == [2, 1, 1]  # among successes, the best on training data
    assert best.name == "Best single behavior (b)" and {best.choose(e, "r") for e in eps} == {1}
    picks = [rand.choose(_episode(i, [0, 0, 0]), "r") for i in range(300)]
    assert picks == [rand.choose(_episode(i, [0, 0, 0]), "r") for i in range(300)]  # same seed, same picks
    assert abs(np.mean(np.asarray(picks) == 0) - 1 / 3) < 0.08
    with pytest.raises(ConfigError, match="unknown policy 'nope'"):
        make_policy("nope", ctx)
    with pytest.raises(ConfigError, match="best-single: needs the training data"):
        make_policy("best-single", PolicyContext(["a"], "push", "lib"))
    with pytest.raises(ConfigError, match="needs a checkpoint"):
        make_policy("vbes", ctx)


class _Last:
    name = "Always the last behavior"

    def choose(self, episode: Episode, rig: str) -> int:
        return 2


register_policy("test-last")(lambda context: _Last())


def test_report_cells_targets_and_same_seed_same_table(run, config, tmp_path):
    r = load_rollouts(run)
    policies = {k: make_policy(k, PolicyContext(r.behaviors, "push", "push-3")) for k in ("random", "oracle")}
    policies["test-last"] = make_policy("test-last", PolicyContext(r.behaviors, "push", "push-3"))
    scores = score(r, policies, progress=False)
    wins = sum(int(ep.success[2]) for ep in r.episodes)
    assert scores.success["test-last", "unseen"].tolist() == [int(ep.success[2]) for ep in r.episodes]
    assert scores.success["oracle", "training"].tolist() == [int(ep.success.any()) for ep in r.episodes]
    summary = write_report(tmp_path / "rep", r, scores, np.zeros(3), samples=1, selector_key="test-last")
    lo, hi = wilson_interval(wins, 4)
    row = summary["table"]["test-last"]["training"]
    assert (row["successes"], row["n"]) == (wins, 4) and (row["ci95_low"], row["ci95_high"]) == (lo, hi)
    md = (tmp_path / "rep" / "table.md").read_text()
    assert f"| Always the last behavior | {cell(row)} |" in md and "(n=4)" in md
    oracle = summary["table"]["oracle"]["training"]["rate"]
    assert summary["targets"]["vbes_over_oracle"]["value"] == pytest.approx(row["rate"] / oracle)
    assert summary["replay_agrees"] == 1 and len(list((tmp_path / "rep" / "samples").glob("*.gif"))) == 1
    csv_rows = (tmp_path / "rep" / "episodes.csv").read_text().splitlines()
    assert len(csv_rows) == 5 and "test-last@unseen:success" in csv_rows[0]
    for name in ("bars.png", "categories.png", "confusion.png"):
        assert (tmp_path / "rep" / name).read_bytes()[:4] == b"\x89PNG"
    html = (tmp_path / "rep" / "index.html").read_text()
    assert "Always the last behavior" in html and "samples/episode-" in html

    a = evaluate(config, tmp_path / "a", policies=["random", "oracle"], workers=1, samples=0, progress=False)
    shutil.copytree(run / "rollouts", tmp_path / "b" / "rollouts")
    b = evaluate(config, tmp_path / "b", policies=["random", "oracle"], workers=1, samples=0, progress=False)
    assert (tmp_path / "a" / "table.md").read_text() == (tmp_path / "b" / "table.md").read_text()
    assert (tmp_path / "a" / "episodes.csv").read_bytes() == (tmp_path / "b" / "episodes.csv").read_bytes()
    assert a["table"] == b["table"]


def test_chart_labels_wrap_and_policies_get_distinct_colours():
    label = "Abstract 3D (TD3 + HER + demonstrations)"
    lines = tick_label(label).split("\n")
    assert lines == ["Abstract 3D (TD3", "+ HER +", "demonstrations)"]
    assert " ".join(lines) == label and all(len(line) <= 16 for line in lines)
    assert tick_label("Best single behavior (top-y030-d23)").split("\n")[-1] == "(top-y030-d23)"  # names kept whole
    for n in (3, 10, 11, 20):
        assert len(set(policy_colors(n))) == n


def test_targets_follow_the_issue():
    def row(v: float) -> dict:
        return {"training": {"rate": v}, "unseen": {"rate": v - 0.04}}

    table = {"vbes": row(0.72), "oracle": row(0.8), "best-single": row(0.45)}
    t = targets("grasp", table, ["training", "unseen"], "vbes")
    assert t["vbes_over_oracle"]["value"] == pytest.approx(0.9) and t["vbes_over_oracle"]["met"]
    assert t["vbes_minus_best_single"]["value"] == pytest.approx(0.27) and t["vbes_minus_best_single"]["met"]
    assert t["unseen_minus_training"]["met"]
    table["vbes"]["unseen"]["rate"] = 0.60
    assert not targets("grasp", table, ["training", "unseen"], "vbes")["unseen_minus_training"]["met"]
    closer = targets("grasp", {**table, "best-single": row(0.55)}, ["training"], "vbes")
    assert not closer["vbes_minus_best_single"]["met"] and "unseen_minus_training" not in closer
    assert closer["vbes_success"] == {"value": 0.72, "target": 0.85, "met": False}
    # the margin counts only with its paired interval above 0 (issue 40); every selector row's rigs
    above = {"vbes - best-single": {"training": {"value": 0.27, "ci95_low": 0.01, "ci95_high": 0.5}}}
    assert targets("grasp", table, ["training"], "vbes", above)["vbes_minus_best_single"]["met"]
    across = {"vbes - best-single": {"training": {"value": 0.27, "ci95_low": -0.02, "ci95_high": 0.5}}}
    t = targets("grasp", table, ["training"], "vbes", across)["vbes_minus_best_single"]
    assert t["interval"] == [-0.02, 0.5] and not t["met"]
    table["vbes-gt-box"] = {"training": {"rate": 0.8}, "unseen": {"rate": 0.7}}
    t = targets("push", table, ["training", "unseen"], "vbes", {}, ["vbes", "vbes-gt-box"])
    assert t["vbes-gt-box_unseen_minus_training"]["value"] == pytest.approx(-0.1)
    assert not t["vbes-gt-box_unseen_minus_training"]["met"] and t["vbes_minus_best_single"]["target"] == 0.05


def test_report_intervals_over_objects_hindsight_row_and_paired_differences(run, tmp_path):
    """Each cell's objects interval and the differences' paired intervals are the stats module's
    bootstrap of per-object counts (computed here from the episodes); the hindsight row runs the
    behavior best on these episodes."""
    from vbes.evaluation.report import HINDSIGHT, with_hindsight
    from vbes.stats import object_bootstrap, paired_object_bootstrap

    r = load_rollouts(run)
    ctx = PolicyContext(r.behaviors, "push", "push-3", training_success=dict.fromkeys(r.behaviors, 0.1))
    policies = {k: make_policy(k, ctx) for k in ("random", "best-single", "oracle")}
    policies["test-last"] = make_policy("test-last", ctx)
    scores = with_hindsight(r, score(r, policies, progress=False))
    success = np.stack([ep.success for ep in r.episodes])
    best = int(np.argmax(success.mean(0)))
    assert scores.policies == ["random", "best-single", HINDSIGHT, "oracle", "test-last"]
    assert scores.success[HINDSIGHT, "unseen"].tolist() == success[:, best].tolist()
    assert r.behaviors[best] in scores.labels[HINDSIGHT]
    summary = write_report(tmp_path / "rep", r, scores, np.zeros(3), samples=0, selector_key="test-last")
    names = sorted({e.object for e in r.episodes})
    counts = [sum(e.object == o for e in r.episodes) for o in names]
    wins = [sum(int(e.success[2]) for e in r.episodes if e.object == o) for o in names]
    cell = summary["table"]["test-last"]["training"]
    assert cell["objects"] == len(names)
    assert (cell["objects_ci95_low"], cell["objects_ci95_high"]) == object_bootstrap(wins, counts)
    oracle = [sum(int(e.success.any()) for e in r.episodes if e.object == o) for o in names]
    d = summary["differences"]["test-last - oracle"]["training"]
    assert (d["value"], d["ci95_low"], d["ci95_high"]) == paired_object_bootstrap(wins, oracle, counts)
    assert d["value"] <= 0 and "test-last@unseen - test-last@training" in summary["differences"]
    md = (tmp_path / "rep" / "table.md").read_text()
    assert "Always the last behavior minus Oracle" in md and "bootstrap interval over objects" in md
    assert "Best single behavior in hindsight" in md


def test_selector_policy_scores_views_and_reports_box_quality(run, tmp_path):
    from vbes.selector.checkpoint import save_checkpoint
    from vbes.selector.config import preset
    from vbes.selector.model import SelectorNet

    r = load_rollouts(run)
    config = preset("tiny")
    torch.manual_seed(0)
    save_checkpoint(tmp_path / "ck.pt", config, SelectorNet(config.model, r.behaviors), "push-3")
    policy = SelectorPolicy(tmp_path / "ck.pt", r.behaviors, "gt", "V-BEs, ground-truth box")
    picks = {policy.choose(ep, "unseen") for ep in r.episodes}
    assert picks <= {0, 1, 2} and len(policy.latency_ms) == 4
    detected = SelectorPolicy(tmp_path / "ck.pt", r.behaviors, "depth", "V-BEs, box from depth")
    scores = score(r, {"vbes-depth-box": detected}, progress=False)
    assert isinstance(scores, Scores)
    extras = scores.extras["vbes-depth-box"]
    assert 0.0 <= extras["box_iou_mean"] <= 1.0 and extras["latency_ms_median"] > 0
    with pytest.raises(ConfigError, match="checkpoint of library"):
        SelectorPolicy(tmp_path / "ck.pt", ["x", "y", "z"], "gt", "wrong")


def test_the_2d_ablation_runs_as_a_policy_from_its_own_checkpoint(run, tmp_path):
    from dataclasses import replace

    from vbes.evaluation.policies import PolicyContext, make_policy
    from vbes.selector.checkpoint import save_checkpoint
    from vbes.selector.config import preset
    from vbes.selector.model import SelectorNet

    r = load_rollouts(run)
    config = preset("tiny")
    config = replace(config, model=replace(config.model, features="crops2d"))
    torch.manual_seed(0)
    save_checkpoint(tmp_path / "2d.pt", config, SelectorNet(config.model, r.behaviors), "push-3")
    context = PolicyContext(r.behaviors, r.task, "push-3", checkpoints={"vbes-2d": tmp_path / "2d.pt"})
    policy = make_policy("vbes-2d", context)
    assert policy.name == "V-BEs w/ 2D features, box from depth"
    assert {policy.choose(ep, "training") for ep in r.episodes} <= {0, 1, 2}
    assert {p.box_source for p in [policy.selector.predict(r.episodes[0].views["training"])]} == {"depth"}
    with pytest.raises(ConfigError, match=r"vbes-no-finetune needs its checkpoint \(--checkpoint vbes-no-finetune="):
        make_policy("vbes-no-finetune", context)


def test_pipeline_skips_a_stage_only_when_its_record_matches(tmp_path, capsys):
    calls = []
    pipe = Pipeline(tmp_path)
    marker = tmp_path / "made"

    def work():
        calls.append(1)
        marker.write_text("x")
        return {"n": len(calls)}

    assert pipe.stage("s", {"a": 1}, [marker], work) == {"n": 1}
    assert Pipeline(tmp_path).stage("s", {"a": 1}, [marker], work) == {"n": 1} and len(calls) == 1
    assert "up to date, skipped" in capsys.readouterr().out
    assert Pipeline(tmp_path).stage("s", {"a": 2}, [marker], work) == {"n": 2}  # config changed
    marker.unlink()
    assert Pipeline(tmp_path).stage("s", {"a": 2}, [marker], work) == {"n": 3}  # output gone
    record = json.loads((tmp_path / "stages" / "s.json").read_text())
    assert record["inputs"] == {"a": 2} and record["seconds"] >= 0


def test_reproduce_names_its_run_folder_absolutely(tmp_path, monkeypatch):
    """Stage records hold paths under the run folder: `--out runs/x` and its absolute name
    must give the same records, so the pipeline sees the folder by its absolute path."""
    import vbes.pipeline.reproduce as reproduce_module

    seen: dict[str, Path] = {}

    class StopError(Exception):
        pass

    def pipeline(out: Path):
        seen["out"] = out
        raise StopError

    monkeypatch.setattr(reproduce_module, "Pipeline", pipeline)
    monkeypatch.chdir(tmp_path)
    for name in (Path("runs/x"), tmp_path / "runs" / "x"):
        with pytest.raises(StopError):
            reproduce_module.reproduce("grasp", "tiny", out=name)
        assert seen["out"] == tmp_path.resolve() / "runs" / "x"


def test_evaluate_command_rejects_bad_input_on_one_line(tmp_path, capsys, library):
    base = ["evaluate", "--catalogue", "push-tiny", "--library", str(library), "--out", str(tmp_path / "o")]
    assert main([*base, "--rig", "unseen={bad json"]) == 2
    assert main([*base, "--rig", "noequals"]) == 2
    assert main([*base, "--selector", str(tmp_path / "missing.pt")]) == 2
    assert main([*base, "--rig", 'far={"distance": -1}', "--max-configurations", "1"]) == 2
    assert main([*base, "--checkpoint", "vbes-2d"]) == 2
    assert main([*base, "--checkpoint", f"vbes-2d={tmp_path / 'none.pt'}"]) == 2
    assert main([*base, "--baseline", f"abstract-3d={tmp_path / 'none.zip'}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 7 and all(line.startswith("vbes: error: ") for line in err)
    assert "--baseline abstract-3d: no such file" in err[6]
    assert "--rig unseen" in err[0] and "NAME=JSON" in err[1] and "missing.pt" in err[2]
    assert "evaluate.rigs.far" in err[3] and "distance" in err[3]
    assert "--checkpoint 'vbes-2d': expected NAME=PATH" in err[4] and "checkpoint vbes-2d: no checkpoint" in err[5]
    assert not (tmp_path / "o").exists()


def test_a_policy_from_outside_the_package_joins_the_table(tmp_path, capsys, library, monkeypatch):
    (tmp_path / "my_policies.py").write_text(
        "from vbes.evaluation.policies import register_policy\n\n"
        "class First:\n"
        "    name = 'Always the first behavior'\n"
        "    def __init__(self, context):\n"
        "        self.n = len(context.behaviors)\n"
        "    def choose(self, episode, rig):\n"
        "        return 0\n\n"
        "register_policy('always-first')(First)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "o"
    argv = ["evaluate", "--catalogue", "push-tiny", "--library", str(library), "--max-configurations", "1"]
    argv += ["--episodes", "1", "--workers", "1", "--samples", "0", "--no-progress", "--out", str(out)]
    assert main([*argv, "--plugin", "my_policies", "--policies", "always-first", "oracle"]) == 0
    printed = capsys.readouterr().out
    assert "| Always the first behavior | " in printed and str((out / "index.html").resolve()) in printed
    assert main([*argv, "--plugin", "no_such_module_here"]) == 2
    assert "--plugin no_such_module_here: cannot import it" in capsys.readouterr().err


def test_rollouts_know_the_weights_of_learned_behaviors(tmp_path):
    from types import SimpleNamespace

    from vbes.behaviors.base import BehaviorSpec
    from vbes.evaluation.online import checkpoint_digests

    policy = tmp_path / "policy.zip"
    policy.write_bytes(b"weights v1")
    spec = LibrarySpec("l", "push", [BehaviorSpec("gen", "sb3-policy", {"checkpoint": str(policy)})])
    resolved = SimpleNamespace(library=spec)
    first = checkpoint_digests(resolved)  # type: ignore[arg-type]
    policy.write_bytes(b"weights v2")
    assert first["gen"] != checkpoint_digests(resolved)["gen"]  # type: ignore[arg-type]
    policy.unlink()
    assert checkpoint_digests(resolved) == {"gen": "missing"}  # type: ignore[arg-type]


def test_baseline_behaviors_run_in_every_episode_outside_the_library(config, library, tmp_path):
    """A baseline (here the 4th engineered pusher) meets each episode's start and goal exactly as
    a library member would, is chosen only by its own row, and no oracle or random pick sees it."""
    from vbes.evaluation.policies import PolicyContext, make_policy

    fourth = library_spec("push-scripted").behaviors[3]
    with_baseline = EvalConfig(
        **{**config.__dict__, "baselines": {"abstract-3d": {"kind": fourth.kind, "params": dict(fourth.params)}}}
    )
    r = run_rollouts(with_baseline, tmp_path / "b", workers=1, progress=False)
    assert r.behaviors == [b.name for b in library_spec(str(library)).behaviors] and r.baselines == ["abstract-3d"]
    replayer = Replayer(r)  # choice 3 = the baseline, run live from the episode's start and goal
    recorded = [int(e.baseline_success["training"][0]) for e in r.episodes]
    assert [int(replayer.replay(e, 3)[0]) for e in r.episodes] == recorded
    replayer.close()
    assert set(recorded) == {0, 1}  # the check can fail either way
    # a baseline that does not look at views runs once: the same outcome for every rig
    assert all(np.array_equal(e.baseline_success["unseen"], e.baseline_success["training"]) for e in r.episodes)
    context = PolicyContext(r.behaviors, r.task, "push-3", baselines=r.baselines)
    policies = {k: make_policy(k, context) for k in ("abstract-3d", "oracle", "random")}
    scores = score(r, policies, progress=False)
    assert list(scores.choice["abstract-3d", "training"]) == [3] * len(r.episodes)
    assert list(scores.success["abstract-3d", "unseen"]) == recorded
    assert all(c < 3 for key in ("oracle", "random") for c in scores.choice[key, "training"])
    write_report(tmp_path / "report", r, scores, np.zeros(3), samples=0)
    rows = list(csv.DictReader((tmp_path / "report" / "episodes.csv").open()))
    assert rows[0]["abstract-3d@training"] == "abstract-3d" and "behavior:abstract-3d@unseen" in rows[0]
    bad = EvalConfig(**{**config.__dict__, "baselines": {"x": {"params": {}}}})
    with pytest.raises(ConfigError, match=r"evaluate\.baselines\.x: expected a mapping with kind"):
        run_rollouts(bad, tmp_path / "bad", workers=1, progress=False)


def test_the_training_table_lists_each_learned_row_with_its_cost(tmp_path):
    from vbes.pipeline.reproduce import training_table

    def write(path, value):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(value))

    run = {"parameters": 1000, "trainable": 1000, "steps": 50, "stopped_by": "steps", "elapsed_s": 12.4}
    write(tmp_path / "selector" / "summary.json", {**run, "best": {"metrics": {"auc": 0.75}}})
    keys = {**run, "trainable": 400, "stopped_by": "time limit", "best": {"metrics": {"auc": 0.6}}}
    write(tmp_path / "baselines" / "selector-keys" / "summary.json", keys)
    imitation = {
        "label": "Abstract 3D + Image (BC + DAgger)",
        "parameters": 777,
        "curve": [{}, {}, {}],
        "experts": 9,
        "elapsed_s": 30.0,
        "final_success": {"rate": 0.5, "ci95_low": 0.2, "ci95_high": 0.8, "n": 8},
        "kept_fit": 1,
    }
    write(tmp_path / "baselines" / "abstract-3d-image" / "summary.json", imitation)
    lines = training_table(tmp_path, "push").splitlines()
    rows = {line.split(" | ")[0].lstrip("| "): line for line in lines if line.startswith("| ") and "---" not in line}
    want = "| V-BEs (ours) | 1,000 (all trainable) | 50 steps (steps) | 12 s | validation AUC 0.750 |"
    assert rows["V-BEs (ours)"] == want
    assert "400 trainable" in rows["V-BEs w/o fine-tuning: keys on the frozen encoder"]
    assert "V-BEs w/ 2D features" not in rows  # not trained here: no row
    a3d = rows["Abstract 3D (the push generalist, zoo)"]  # the shipped generalist, loaded to count
    assert "200,000 env steps" in a3d and "actor (" in a3d
    row = rows["Abstract 3D + Image (BC + DAgger)"]
    assert "| 777 | BC + 2 DAgger iterations, 9 expert scenes | 30 s |" in row
    assert "training success 0.500 [0.200, 0.800] (n=8), the fit after iteration 1 |" in row


def test_baseline_digests_change_with_the_weights(tmp_path):
    """A rerun of `vbes reproduce` after a baseline retrained must not reuse the old rollouts."""
    from vbes.evaluation.online import baseline_digests

    policy = tmp_path / "policy.pt"
    policy.write_bytes(b"weights v1")
    config = EvalConfig(
        catalogue="push-tiny",
        library="push-scripted",
        baselines={"abstract-3d-image": {"kind": "imitation-policy", "params": {"checkpoint": str(policy)}}},
    )
    first = baseline_digests(config, "push")
    assert first == {"abstract-3d-image": hashlib.sha256(b"weights v1").hexdigest()}
    policy.write_bytes(b"weights v2")
    assert baseline_digests(config, "push") != first
    policy.unlink()
    assert baseline_digests(config, "push") == {"abstract-3d-image": "missing"}


def test_reports_record_which_data_did_what(config, tmp_path):
    from vbes.evaluation.run import data_use

    run = tmp_path / "selector"
    run.mkdir()
    use = {
        "train": [{"store": "s", "catalogue": "push-tiny"}],
        "validation_is": "a held-out 0.1 of the training objects",
    }
    (run / "summary.json").write_text(json.dumps({"data_use": use}))
    out = data_use(config, run / "best.pt", "train-store")
    assert out["selector"] == use and out["best_single_chosen_on"] == "train-store"
    assert out["scored"].startswith(f"catalogue {config.catalogue}, split {config.split}: scored once")
    assert data_use(config, None, None) == {**out, "best_single_chosen_on": None, "selector": None}


def test_the_paper_objects_scale_is_small_on_the_paper_catalogues():
    """Both tasks: the paper's catalogues (their train / test object counts and 200 test
    configurations, one episode each, read off the split without building meshes), every
    behavior on every training scene, and otherwise the small scale's selector and budgets."""
    from vbes.objects.catalogue import catalogue_config, choose_split, object_specs
    from vbes.pipeline.scales import SCALE_NAMES, scale_of

    assert "paper-objects" in SCALE_NAMES
    for task, catalogue, train, test in (("grasp", "grasp-paper", 207, 67), ("push", "push-paper", 75, 25)):
        s, small = scale_of(task, "paper-objects"), scale_of(task, "small")
        config = catalogue_config(catalogue)
        split = list(choose_split(config, object_specs(config)).values())
        assert (s.catalogue, split.count("train"), split.count("test")) == (catalogue, train, test)
        assert config.test_configurations == 200 and s.episodes_per_configuration == 1
        assert s.behaviors_per_scene is None and s.max_test_configurations is None
        assert s.selector.preset == "small" and s.selector.steps == small.selector.steps
        assert s.ablations.steps == small.ablations.steps and s.imitation == small.imitation
    with pytest.raises(ConfigError, match="no preset for task 'grasp' at scale 'huge'"):
        scale_of("grasp", "huge")


def test_real_mesh_rows_import_their_set_once_and_report_beside_the_table(tmp_path, monkeypatch):
    """grasp at paper-objects scores the pybullet and robosuite sets as extra test rows into
    report/real-SET/, importing a set only where its catalogue does not find it; other scales none."""
    from types import SimpleNamespace

    import vbes.objects.real_sets as real_sets
    import vbes.pipeline.real_meshes as stage
    from vbes.pipeline.scales import scale_of

    assert scale_of("grasp", "small").real_rows == () and scale_of("push", "paper-objects").real_rows == ()
    scale = scale_of("grasp", "paper-objects")
    assert scale.real_rows == ("pybullet", "robosuite")
    monkeypatch.setattr(stage, "eval_config", lambda ctx, catalogue, episodes, top: (catalogue, episodes, top))
    monkeypatch.setattr(stage, "eval_inputs", lambda ctx, config: {"evaluate": config})
    evaluated = []

    def run_evaluation(ctx, config, folder):
        evaluated.append((config, folder))
        return {"targets": {"vbes_success": {"met": False}}}

    monkeypatch.setattr(stage, "run_evaluation", run_evaluation)
    monkeypatch.setattr(real_sets, "real_set_path", lambda name: tmp_path / "sets" / name)
    (tmp_path / "sets" / "pybullet").mkdir(parents=True)
    (tmp_path / "sets" / "pybullet" / "manifest.json").write_text("{}")
    imported = []
    monkeypatch.setattr(
        real_sets, "import_real_set", lambda name, v: imported.append(name) or (SimpleNamespace(accepted=[1]), [])
    )
    ctx = SimpleNamespace(scale=scale, report_dir=tmp_path / "report")
    real = stage.RealMeshes(ctx)
    assert real.inputs == {
        "pybullet": {"evaluate": ("real-pybullet", 2, None)},
        "robosuite": {"evaluate": ("real-robosuite", 2, None)},
    }
    assert real.outputs == [
        tmp_path / "report" / "real-pybullet" / "summary.json",
        tmp_path / "report" / "real-robosuite" / "summary.json",
    ]
    result = real()
    assert imported == ["robosuite"] and [f.name for _, f in evaluated] == ["real-pybullet", "real-robosuite"]
    assert result["robosuite"]["table"] == str(tmp_path / "report" / "real-robosuite" / "table.md")


def test_reproduce_stops_after_the_named_stage(tmp_path, monkeypatch):
    """--stop-after cuts the run after a stage (the rest untouched, no summary); a name that
    is no stage is a one-line error before anything runs."""
    import vbes.pipeline.reproduce as reproduce_module
    from vbes.pipeline.stage import Stage

    ran = []

    def stage(label: str) -> type:
        class Made(Stage):
            name = label
            recorded = False

            def __call__(self):
                ran.append(self.name)
                return {"done": self.name}

        return Made

    monkeypatch.setattr(reproduce_module, "STAGES", tuple(stage(n) for n in ("objects", "collection", "report")))
    summary, _ = reproduce_module.reproduce(
        "grasp", "tiny", out=tmp_path / "run", progress=False, stop_after="collection"
    )
    assert summary is None and ran == ["objects", "collection"]
    summary, _ = reproduce_module.reproduce("grasp", "tiny", out=tmp_path / "run", progress=False)
    assert summary == {"done": "report"} and ran[2:] == ["objects", "collection", "report"]
    with pytest.raises(
        ConfigError, match=r"^--stop-after: expected one of objects, collection, report, got 'selecter'$"
    ):
        reproduce_module.reproduce("grasp", "tiny", out=tmp_path / "other", stop_after="selecter")
    assert not (tmp_path / "other").exists()


def test_reproduce_help_names_every_stage_stop_after_takes(capsys):
    """--stop-after's help lists the stages by hand (the parser does not import them): it must
    name each of STAGES, in order."""
    from vbes.pipeline.reproduce import STAGES

    with pytest.raises(SystemExit):
        main(["reproduce", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"({', '.join(s.name for s in STAGES)})" in text
