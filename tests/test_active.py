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


def test_bench_active_end_to_end(tmp_path, capsys):
    enc = tmp_path / "enc"
    train = ["train", "selector", "--data", "sim:grasp-tiny:8", "--preset", "tiny", "--mode", "pretrain"]
    assert cli.main([*train, "--steps", "2", "--out", str(enc), "--no-progress"]) == 0
    out = tmp_path / "active"
    bench = ["bench", "active", str(enc / "best.pt"), "--data", "sim:grasp-tiny:8", "--seeds", "2", "--steps", "20"]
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
