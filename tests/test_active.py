"""Active interaction labels on a pool: the acquisitions pick what they promise, the loop pays
exactly its budget, and the heads learn a separable pool; the bench command end to end."""

import json

import numpy as np
import pytest

from vbes import cli
from vbes.config import ConfigError
from vbes.selector.active import ActiveConfig, Heads, Pool, _random_k, acquire, run_active, score_heads, whiten


def synthetic_pool(scenes: int, behaviors: int = 6, seed: int = 0) -> Pool:
    """Objects of 4 kinds; behavior b succeeds on kind k when (b + k) % 3 == 0, read off the
    features' first dimensions (plus noise dimensions)."""
    rng = np.random.default_rng(seed)
    kind = rng.integers(0, 4, scenes)
    features = np.c_[np.eye(4)[kind] * 3.0, rng.normal(size=(scenes, 12))].astype(np.float32)
    labels = np.array([[(b + k) % 3 == 0 for b in range(behaviors)] for k in kind])
    objects = [f"obj{k}-{i % 3}" for i, k in enumerate(kind)]
    return Pool(features, labels, np.ones_like(labels), objects, [f"b{j}" for j in range(behaviors)])


def test_the_command_line_names_the_acquisitions_there_are():
    from vbes.commands.selector import ACTIVE_ACQUISITIONS
    from vbes.selector.active import ACQUISITIONS

    assert ACTIVE_ACQUISITIONS == ACQUISITIONS


def test_random_k_spreads_the_budget_evenly_over_scenes():
    free = np.ones((10, 6), bool)
    pick = _random_k(free, np.zeros_like(free), 25, np.random.default_rng(0))
    assert pick.sum() == 25 and set(pick.sum(1)) == {2, 3}
    again = _random_k(free & ~pick, pick, 15, np.random.default_rng(1))
    assert not (again & pick).any() and set((pick | again).sum(1)) == {4}


def test_acquisitions_pick_what_they_promise():
    rng = np.random.default_rng(0)
    probs = np.array([[[0.9, 0.52, 0.1], [0.6, 0.55, 0.2]], [[0.9, 0.48, 0.1], [0.2, 0.55, 0.8]]])  # E=2, N=2, K=3
    queried, available = np.zeros((2, 3), bool), np.ones((2, 3), bool)
    unc = acquire("uncertainty", probs, queried, available, 2, rng)
    assert unc[0, 1] and unc[1, 2]  # both means 0.50
    dis = acquire("disagreement", probs, queried, available, 2, rng)
    assert dis[1, 0] and dis[1, 2]  # scene 1 behaviors 0 and 2 split the ensemble
    dec = acquire("decision", probs, queried, available, 1, rng)
    assert dec.sum() == 1 and dec[1].any()  # scene 0's choice (0.9 vs <= 0.52) is settled
    queried[1] = True
    assert not (acquire("decision", probs, queried, available, 3, rng) & queried).any()
    assert acquire("uncertainty", probs, np.ones((2, 3), bool), available, 5, rng).sum() == 0
    with pytest.raises(ConfigError, match="acquisition: expected one of random-k"):
        acquire("greedy", probs, queried, available, 1, rng)


def test_active_loop_pays_exactly_its_budget_and_learns_a_separable_pool():
    pool, val = synthetic_pool(120), synthetic_pool(40, seed=1)
    x, (xv,) = whiten(pool, [val], 8)
    config = ActiveConfig(acquisition="decision", fractions=(0.1, 0.3, 1.0), start_fraction=0.05, ensemble=3, steps=150)
    rounds = run_active(pool, x, val, xv, config)
    total = pool.tried.sum()
    assert [r.labels for r in rounds] == [round(f * total) for f in (0.1, 0.3, 1.0)]
    assert rounds[-1].selection == 1.0 and rounds[-1].auc > 0.95  # the oracle is reachable: every kind has a winner
    assert sum(rounds[-1].wins_by_object.values()) == 40
    heads = Heads(2, 6, x.shape[1], 0)
    sel, _, _ = score_heads(heads, xv, val)  # untrained: about chance
    assert sel < 0.9
    with pytest.raises(ConfigError, match="fractions: expected increasing shares"):
        run_active(pool, x, val, xv, ActiveConfig(fractions=(0.5, 0.2)))


@pytest.fixture(scope="module")
def encoder(tmp_path_factory):
    """A tiny label-free encoder (2 pretrain steps)."""
    enc = tmp_path_factory.mktemp("enc")
    train = ["train", "selector", "--data", "sim:grasp-tiny:8", "--preset", "tiny", "--mode", "pretrain"]
    assert cli.main([*train, "--steps", "2", "--out", str(enc), "--overwrite", "--no-progress"]) == 0
    return enc / "best.pt"


def test_bench_active_end_to_end(encoder, tmp_path, capsys):
    out = tmp_path / "active"
    bench = ["bench", "active", str(encoder), "--data", "sim:grasp-tiny:8", "--seeds", "2", "--steps", "20"]
    assert cli.main([*bench, "--fractions", "0.3333,1.0", "--dims", "4", "--ensemble", "2", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert (
        "| random-k |" in printed and "| decision |" in printed and "at 1/3 of the labels vs random-k at all" in printed
    )
    body = json.loads((out / "curves.json").read_text())
    assert len(body["runs"]["uncertainty"]) == 2 and body["runs"]["random-k"][0][-1]["fraction"] == 1.0
    assert (out / "curves.png").read_bytes()[:4] == b"\x89PNG"
    assert cli.main([*bench, "--acquisitions", "greedy", "--out", str(out)]) == 2
    assert "--acquisitions: expected names from random-k" in capsys.readouterr().err


LIVE = ["--catalogue", "grasp-tiny", "--library", "grasp-30", "--budget", "16", "--rounds", "2"]
LIVE += ["--trials-per-scene", "4", "--workers", "1", "--no-progress"]


def _committed(store) -> int:
    from vbes.data.store import SceneStore

    try:
        return len(SceneStore.open(store).committed)
    except ConfigError:
        return 0


def test_live_active_collection_resumes_a_killed_round_without_losing_or_repeating_a_query(encoder, tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "live"
    argv = [sys.executable, "-m", "vbes", "collect", "--active", "decision", "--encoder", str(encoder), *LIVE]
    argv += ["--out", str(out)]
    env = {**os.environ, "MUJOCO_GL": "egl"}
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    store = out / "round-01" / "store"
    deadline = time.time() + 600
    while time.time() < deadline and proc.poll() is None and _committed(store) < 1:
        time.sleep(0.2)
    assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
    os.killpg(proc.pid, signal.SIGKILL)  # mid-round: round 1's plan is on disk, part of its store
    proc.wait()
    plan = json.loads((out / "round-01" / "plan.json").read_text())
    state = json.loads((out / "state.json").read_text())
    assert state["rounds_done"] == 1 and len(state["queried"]) == 8  # round 0 only
    done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "2 rounds, 16 trials" in done.stdout
    assert json.loads((out / "round-01" / "plan.json").read_text()) == plan  # the round's queries were kept
    state = json.loads((out / "state.json").read_text())
    pairs = [tuple(p) for p in state["queried"]]
    assert len(pairs) == len(set(pairs)) == 16  # nothing lost, nothing repeated
    assert {(p["candidate"], b) for p in plan for b in p["behaviors"]} <= set(pairs)
    assert _committed(out / "round-00" / "store") == _committed(store) == 2  # 2 scenes x 4 trials a round


def test_live_active_collection_refuses_bad_settings(encoder, tmp_path, capsys):
    base = ["collect", "--encoder", str(encoder), "--out", str(tmp_path / "x"), *LIVE]
    assert cli.main([*base, "--active", "decision", "--budget", "6"]) == 2  # 3 a round, below 4 per scene
    assert "--budget: 6 trials over 2 rounds is 3 a round, below one scene's 4 trials" in capsys.readouterr().err
    assert cli.main([*base, "--active", "greedy"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--active: expected one of random-k, uncertainty, disagreement, decision" in err
    assert cli.main(["collect", "--active", "decision", "--out", str(tmp_path / "y"), *LIVE]) == 2
    assert "--encoder: --active needs a label-free selector" in capsys.readouterr().err
    other = ["--catalogue", "push-tiny", "--library", "push-scripted", "--budget", "16", "--rounds", "2"]
    args = ["collect", "--active", "decision", "--encoder", str(encoder), "--out", str(tmp_path / "z"), *other]
    assert cli.main([*args, "--trials-per-scene", "2", "--workers", "1", "--no-progress"]) == 2
    assert "a selector of library 'grasp-30'" in capsys.readouterr().err
    (tmp_path / "w").mkdir()
    (tmp_path / "w" / "state.json").write_text(json.dumps({"library": "grasp-30", "rounds_done": 1}))
    args[args.index(str(tmp_path / "z"))] = str(tmp_path / "w")
    assert cli.main([*args, "--trials-per-scene", "2", "--workers", "1", "--no-progress"]) == 2
    assert "state.json: an active collection of library 'grasp-30', not 'push-scripted'" in capsys.readouterr().err
