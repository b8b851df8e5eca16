"""``vbes bench selector``: training samples/s and 3-view inference time of a selector preset,
beside the FLOPs of each (counted by ``torch.utils.flop_counter``) and, as the baseline measured
in the same run, the rate of a dense float32 matmul on this CPU: the achieved GFLOP/s of each
say how close the selector runs to what the machine does."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import torch
from torch.profiler import ProfilerActivity, profile, record_function

from vbes.bench.timing import compare, interleave
from vbes.perception import kernels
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


@dataclass
class Setup:
    """A preset's net and optimizer, one synthetic batch, and the callables the bench runs."""

    config: Any
    net: SelectorNet
    new_batch: Callable[[], Any]
    train_step: Callable[[Any], None]
    infer: Callable[[], None]
    infer_raw: Callable[[], None]


def setup(preset: str, scenes: int = 2) -> Setup:
    """Build one preset on simulator scenes (rendered once, 8 views each)."""
    from vbes.selector.simdata import SimSceneConfig, sim_splits

    config = get_preset(preset)
    data = sim_splits(SimSceneConfig(train_scenes=scenes, val_scenes=1, camera_ids=tuple(range(0, 30, 4))))
    torch.manual_seed(0)
    net = SelectorNet(config.model, data.behaviors)
    optimizers = {fused: torch.optim.Adam(net.parameters(), lr=config.lr, fused=fused) for fused in (False, True)}
    rng = np.random.default_rng(0)
    items = [data.train[i % len(data.train)] for i in range(config.batch_size)]

    def new_batch():
        with record_function("vbes/data"):
            return to_batch(
                collate(items), config.input_views, config.target_views, rng, others=config.view_consistency
            )

    def train_step(batch) -> None:
        terms = losses(net, net.forward_batch(batch, config.mode), batch, config.loss)
        optimizer = optimizers[kernels.current().fused_adam]
        with record_function("vbes/backward"):
            optimizer.zero_grad(set_to_none=True)
            terms["total"].backward()
        with record_function("vbes/optimizer"):
            optimizer.step()

    selector = Selector(net, config, data.library)
    views = {k: data.train[0][k][:3] for k in ("rgb", "depth", "intrinsics", "world_T_cam")}
    return Setup(
        config,
        net,
        new_batch,
        train_step,
        lambda: selector.predict(views),
        lambda: selector.predict(views, box_source="detector"),
    )


def bench_selector(preset: str = "small", steps: int = 10, rounds: int = 3, scenes: int = 2) -> dict:
    """Measure one preset on simulator scenes (rendered once, 8 views each)."""
    s = setup(preset, scenes)
    config, net, infer, infer_raw = s.config, s.net, s.infer, s.infer_raw
    batch = s.new_batch()

    def train_step() -> None:
        s.train_step(batch)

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


def _kernel_results(s: Setup, batch: Any) -> tuple[dict[str, float], Any]:
    """The loss terms of ``batch`` (no step taken) and a 3-view prediction, with the kernels in use."""
    with torch.no_grad():
        terms = losses(s.net, s.net.forward_batch(batch, s.config.mode), batch, s.config.loss)
        return {k: float(v) for k, v in terms.items()}, s.infer()


def compare_kernels(preset: str = "small", steps: int = 10, rounds: int = 3, scenes: int = 2) -> dict:
    """Today's kernels against :data:`vbes.perception.kernels.REFERENCE` (every speed-up off:
    the code before them) on one preset, timed interleaved in one run with the matmul baseline;
    also the largest difference of the loss terms and of the predicted probabilities between
    the two (the speed-ups change speed, not results)."""
    s = setup(preset, scenes)
    batch = s.new_batch()
    today = kernels.current()
    with kernels.using(kernels.REFERENCE):
        ref_terms, ref_pred = _kernel_results(s, batch)
    new_terms, new_pred = _kernel_results(s, batch)
    a = torch.randn(MATMUL_N, MATMUL_N)

    def under(k: kernels.Kernels, fn: Callable[[], Any]) -> Callable[[], None]:
        def run() -> None:
            with kernels.using(k):
                fn()

        return run

    def train() -> None:
        s.train_step(batch)

    flops = {"train": count_flops(train)}
    with torch.no_grad():
        flops["infer"], flops["infer-raw"] = count_flops(s.infer), count_flops(s.infer_raw)
    fns: dict[str, Callable[[], None]] = {"matmul": lambda: a @ a}
    for what, fn in (("train", train), ("infer", s.infer), ("infer-raw", s.infer_raw)):
        fns[f"{what}/reference"] = under(kernels.REFERENCE, fn)
        fns[f"{what}/today"] = under(today, fn)
    t = interleave(fns, max(1, steps), rounds)
    rate = 2.0 * MATMUL_N**3 / t["matmul"]
    rows = []
    names = {
        "train": f"training step (batch {s.config.batch_size}, {s.config.input_views} views)",
        "infer-raw": "inference, 3 views (+ detector)",
        "infer": "inference, 3 views (+ detector, depth refinement)",
    }
    for what, name in names.items():
        ref, new = t[f"{what}/reference"], t[f"{what}/today"]
        rows.append({"name": name, "reference": ref, "today": new, "flops": flops[what]})
    probs = [np.array([p for _, p in sorted(pred.ranking)]) for pred in (ref_pred, new_pred)]
    return {
        "preset": preset,
        "threads": torch.get_num_threads(),
        "batch_size": s.config.batch_size,
        "kernels": today,
        "matmul_gflops": rate / 1e9,
        "rows": rows,
        "loss_diff": max(abs(ref_terms[k] - new_terms[k]) for k in ref_terms),
        "prob_diff": float(np.abs(probs[0] - probs[1]).max()),
        "box_diff": float(np.abs(ref_pred.box_center - new_pred.box_center).max()),
    }


def format_kernels(result: dict) -> str:
    on = ", ".join(f.name for f in fields(result["kernels"]) if getattr(result["kernels"], f.name)) or "none"
    lines = [
        f"selector preset {result['preset']}, {result['threads']} threads: today's kernels ({on}) against the "
        f"reference (all off), interleaved in one run; {MATMUL_N}^3 float32 matmul "
        f"{result['matmul_gflops']:.1f} GFLOP/s",
        f"{'what':<50} {'reference':>10} {'today':>9} {'speed-up':>9} {'% of matmul rate':>17}",
    ]
    for r in result["rows"]:
        fraction = [100 * r["flops"] / r[k] / 1e9 / result["matmul_gflops"] for k in ("reference", "today")]
        lines.append(
            f"{r['name']:<50} {1000 * r['reference']:>8.1f}ms {1000 * r['today']:>7.1f}ms "
            f"{r['reference'] / r['today']:>8.2f}x {fraction[0]:>7.1f}% -> {fraction[1]:.1f}%"
        )
    b = result["batch_size"]
    train = result["rows"][0]
    lines.append(f"training samples/s: {b / train['reference']:.2f} -> {b / train['today']:.2f}")
    lines.append(
        f"same results: loss terms differ by at most {result['loss_diff']:.2e}, predicted probabilities by "
        f"{result['prob_diff']:.2e}, the box centre by {result['box_diff']:.2e} m"
    )
    return "\n".join(lines)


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


#: The parts of the selector scoped by ``record_function("vbes/<part>")``, in the order of a step.
PARTS = (
    "data",
    "lift",
    "encoder3d",
    "crop",
    "heads/occupancy",
    "heads/view",
    "heads/detector",
    "heads/keys",
    "boxes",
    "losses",
    "backward",
    "optimizer",
)


#: The aten ops of convolutions, forward and backward (oneDNN's or ATen's own kernels).
CONVOLUTIONS = frozenset(
    f"aten::{op}"
    for op in (
        "mkldnn_convolution",
        "convolution_backward",
        "_convolution",
        "convolution",
        "conv_transpose3d",
        "slow_conv3d_forward",
        "slow_conv_transpose3d",
        "_slow_conv2d_forward",
        "_slow_conv2d_backward",
    )
)


@dataclass
class Part:
    name: str
    ms: float  # per step
    percent: float  # of the step
    top: list[tuple[str, float]]  # (aten op, self ms per step), the 3 largest


def breakdown(prof: Any, calls: int) -> dict:
    """Per part (the innermost ``vbes/`` scope around each event) the self CPU time of its events,
    per step of ``vbes/step`` scopes; unscoped time inside a step is the part ``other``."""
    own: dict[str, float] = defaultdict(float)
    ops: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    step_us = 0.0
    for e in prof.events():
        if e.name == "vbes/step":
            step_us += e.cpu_time_total
        scope = e
        while scope is not None and not scope.name.startswith("vbes/"):
            scope = scope.cpu_parent
        if scope is None:
            continue  # outside the profiled steps
        part = "other" if scope.name == "vbes/step" else scope.name.removeprefix("vbes/")
        own[part] += e.self_cpu_time_total
        if e.name.startswith("aten::"):
            ops[part][e.name] += e.self_cpu_time_total
    step_ms = step_us / 1000 / calls

    def ms(us: float) -> float:
        return us / 1000 / calls

    names = [p for p in PARTS if p in own] + sorted(set(own) - set(PARTS) - {"other"}) + ["other"]
    parts = [
        Part(
            p,
            ms(own[p]),
            100 * ms(own[p]) / step_ms,
            [(op, ms(t)) for op, t in sorted(ops[p].items(), key=lambda kv: -kv[1])[:3]],
        )
        for p in names
    ]
    totals: dict[str, float] = defaultdict(float)
    for per_part in ops.values():
        for op, t in per_part.items():
            totals[op] += t
    top = [(op, ms(t), 100 * ms(t) / step_ms) for op, t in sorted(totals.items(), key=lambda kv: -kv[1])[:10]]
    conv_ms = ms(sum(t for op, t in totals.items() if op in CONVOLUTIONS))
    return {"step_ms": step_ms, "calls": calls, "parts": parts, "top": top, "conv_ms": conv_ms}


def profile_selector(preset: str = "small", steps: int = 3, scenes: int = 2) -> dict:
    """``steps`` training steps (a fresh batch each) and ``steps`` 3-view inferences under
    ``torch.profiler`` (CPU), each broken down by :func:`breakdown`."""
    s = setup(preset, scenes)
    steps = max(1, steps)

    def train() -> None:
        s.train_step(s.new_batch())

    result = {"preset": preset, "threads": torch.get_num_threads(), "batch_size": s.config.batch_size}
    for name, fn in (("train", train), ("infer", s.infer)):
        fn()  # warm-up, outside the profile
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(steps):
                with record_function("vbes/step"):
                    fn()
        result[name] = breakdown(prof, steps)
    return result


def format_profile(result: dict) -> str:
    lines = []
    what = {
        "train": f"training step (batch {result['batch_size']}, fresh batch each)",
        "infer": "inference, 3 views (+ detector, depth refinement)",
    }
    for name in ("train", "infer"):
        r = result[name]
        lines.append(
            f"{what[name]}, preset {result['preset']}, {result['threads']} threads: "
            f"{r['step_ms']:.1f} ms/step over {r['calls']} profiled steps"
        )
        lines.append(f"  {'part':<16} {'ms/step':>9} {'%':>6}  top aten ops (self ms/step)")
        for p in r["parts"]:
            top = ", ".join(f"{op.removeprefix('aten::')} {t:.1f}" for op, t in p.top)
            lines.append(f"  {p.name:<16} {p.ms:>9.1f} {p.percent:>5.1f}%  {top}")
        conv, share = r["conv_ms"], 100 * r["conv_ms"] / r["step_ms"]
        lines.append(
            f"  convolutions (forward and backward) {conv:.1f} ms/step, {share:.1f}% of the step: "
            f"with all else free a step would be {r['step_ms'] / max(conv, 1e-9):.2f}x faster"
        )
        lines.append("  top 10 aten ops by self CPU time:")
        for op, t, pct in r["top"]:
            lines.append(f"    {op:<40} {t:>9.1f} ms/step {pct:>5.1f}%")
        lines.append("")
    return "\n".join(lines).rstrip()
