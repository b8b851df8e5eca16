"""``vbes bench selector``: training samples/s and 3-view inference time of a selector preset,
beside the FLOPs of each (counted by ``torch.utils.flop_counter``) and, as the baseline measured
in the same run, the rate of a dense float32 matmul on this CPU: the achieved GFLOP/s of each
say how close the selector runs to what the machine does."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from vbes.bench.timing import compare
from vbes.perception.grnn import standard_convolutions
from vbes.selector.batches import collate, to_batch
from vbes.selector.config import preset as get_preset
from vbes.selector.inference import Selector
from vbes.selector.model import SelectorNet, losses

MATMUL_N = 1024


@dataclass
class Row:
    name: str
    seconds: float  # per call
    flops: float  # per call
    note: str = ""

    @property
    def gflops_per_s(self) -> float:
        return self.flops / self.seconds / 1e9


def count_flops(fn) -> float:
    """FLOPs of one call of ``fn`` (convolutions, matmuls and the like; elementwise ops uncounted)."""
    from torch.utils.flop_counter import FlopCounterMode

    with standard_convolutions(), FlopCounterMode(display=False) as counter:
        fn()
    return float(counter.get_total_flops())


def bench_selector(preset: str = "small", steps: int = 10, rounds: int = 3, scenes: int = 2) -> dict:
    """Measure one preset on simulator scenes (rendered once, 8 views each)."""
    from vbes.selector.simdata import SimSceneConfig, sim_splits

    config = get_preset(preset)
    data = sim_splits(SimSceneConfig(train_scenes=scenes, val_scenes=1, camera_ids=tuple(range(0, 30, 4))))
    torch.manual_seed(0)
    net = SelectorNet(config.model, data.behaviors)
    optimizer = torch.optim.Adam(net.parameters(), lr=config.lr)
    rng = np.random.default_rng(0)
    items = [data.train[i % len(data.train)] for i in range(config.batch_size)]
    batch = to_batch(collate(items), config.input_views, config.target_views, rng, others=config.view_consistency)

    def train_step() -> None:
        terms = losses(net, net.forward_batch(batch, config.mode), batch, config.loss)
        optimizer.zero_grad(set_to_none=True)
        terms["total"].backward()
        optimizer.step()

    selector = Selector(net, config, data.library)
    views = {k: data.train[0][k][:3] for k in ("rgb", "depth", "intrinsics", "world_T_cam")}

    def infer() -> None:
        selector.predict(views)

    def infer_raw() -> None:
        selector.predict(views, box_source="detector")

    a = torch.randn(MATMUL_N, MATMUL_N)

    def matmul() -> None:
        a @ a

    train_flops = count_flops(train_step)
    with torch.no_grad():
        infer_flops = count_flops(infer)
        raw_flops = count_flops(infer_raw)
    calls = max(1, steps)
    train_cmp = compare("train", matmul, train_step, calls, rounds)
    infer_cmp = compare("infer", matmul, infer, calls, rounds)
    raw_cmp = compare("infer-raw", matmul, infer_raw, calls, rounds)
    base = min(train_cmp.baseline, infer_cmp.baseline, raw_cmp.baseline)
    rows = [
        Row(f"baseline: {MATMUL_N}^3 float32 matmul", base, 2.0 * MATMUL_N**3),
        Row(
            f"training step (batch {config.batch_size}, {config.input_views} views)",
            train_cmp.candidate,
            train_flops,
            f"{config.batch_size / train_cmp.candidate:.2f} samples/s",
        ),
        Row("inference, 3 views (+ detector)", raw_cmp.candidate, raw_flops, f"{1000 * raw_cmp.candidate:.1f} ms"),
        Row(
            "inference, 3 views (+ detector, depth refinement)",
            infer_cmp.candidate,
            infer_flops,
            f"{1000 * infer_cmp.candidate:.1f} ms, {infer_cmp.candidate / raw_cmp.candidate:.2f}x the raw box",
        ),
    ]
    return {
        "preset": preset,
        "threads": torch.get_num_threads(),
        "parameters": sum(p.numel() for p in net.parameters()),
        "key_length": config.model.key_length,
        "memory_grid": config.model.grid.shape,
        "feature_grid": net.grnn.feature_grid.shape,
        "rows": rows,
    }


def format_results(result: dict) -> str:
    lines = [
        f"selector preset {result['preset']}: memory {result['memory_grid']}, features {result['feature_grid']}, "
        f"key length {result['key_length']}, {result['parameters']:,} parameters, {result['threads']} threads",
    ]
    w = max(len(r.name) for r in result["rows"])
    lines.append(f"{'what':<{w}} {'ms/call':>9} {'GFLOP/call':>11} {'GFLOP/s':>8}  note")
    for r in result["rows"]:
        lines.append(f"{r.name:<{w}} {1000 * r.seconds:>9.1f} {r.flops / 1e9:>11.3f} {r.gflops_per_s:>8.1f}  {r.note}")
    base = result["rows"][0].gflops_per_s
    for r in result["rows"][1:]:
        lines.append(f"{r.name}: {r.gflops_per_s / base:.0%} of the matmul rate")
    return "\n".join(lines)
