"""The evaluation report: one folder per run.

``table.md`` (the layout of the paper's Table 1: success on unseen objects per method, with
the episode count, a 95% Wilson interval over episodes and a 95% bootstrap interval over
objects per cell (an object's episodes are not independent); one column per camera rig; the
selector's paired differences from every other row, and the targets read off them),
``episodes.csv`` / ``episodes.json`` (every episode: where, what each behavior did, what each
policy chose), ``summary.json``, ``bars.png`` (success with intervals), ``categories.png``
(per category), ``confusion.png`` (the selector's behavior vs the episode's best one),
``samples/*.gif`` (episodes replayed live with the chosen behavior written on them) and
``index.html``, which shows it all.
"""

from __future__ import annotations

import csv
import html
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from vbes.evaluation.online import Rollouts
from vbes.evaluation.policies import Scores
from vbes.files import atomic_write_bytes
from vbes.stats import Rate, object_bootstrap, paired_object_bootstrap

#: Margins over the best single behavior (chosen on the training data) the issue on Table 1 at
#: the paper's object scale asks of V-BEs, per task, with the paired interval above 0.
MARGIN = {"grasp": 0.20, "push": 0.05}
#: Success the same issue asks of V-BEs (push: the paper's figure).
SUCCESS = {"grasp": 0.85, "push": 0.88}
#: The hindsight row's key: the behavior best on the scored episodes themselves.
HINDSIGHT = "best-single-hindsight"


def rate(success: np.ndarray) -> Rate:
    return Rate(int(np.sum(success)), len(success))


def object_index(rollouts: Rollouts) -> np.ndarray:
    """Per episode, the index of its object (sorted names): the resampling unit of the intervals."""
    names = sorted({e.object for e in rollouts.episodes})
    return np.asarray([names.index(e.object) for e in rollouts.episodes], dtype=np.int64)


def _per_object(values: np.ndarray, objects: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Successes and episodes per object (objects without episodes dropped)."""
    n = np.bincount(objects)
    s = np.bincount(objects, weights=np.asarray(values, dtype=np.float64), minlength=len(n))
    return s[n > 0], n[n > 0]


def rate_cell(success: np.ndarray, objects: np.ndarray) -> dict[str, Any]:
    """A cell: the rate with its Wilson interval over episodes and the bootstrap over objects."""
    out: dict[str, Any] = rate(success).as_dict()
    if len(success):
        s, n = _per_object(success, objects)
        out["objects"] = len(n)
        out["objects_ci95_low"], out["objects_ci95_high"] = object_bootstrap(s.astype(int), n)
    return out


def paired(a: np.ndarray, b: np.ndarray, objects: np.ndarray) -> dict[str, float]:
    """a - b over the same episodes, with its 95% paired bootstrap interval over objects."""
    sa, n = _per_object(a, objects)
    sb, _ = _per_object(b, objects)
    value, lo, hi = paired_object_bootstrap(sa.astype(int), sb.astype(int), n)
    return {"value": value, "ci95_low": lo, "ci95_high": hi}


def with_hindsight(rollouts: Rollouts, scores: Scores) -> Scores:
    """``scores`` with the in-hindsight best single behavior (the one best on these episodes,
    which no deployed system could know) after the best single chosen on the training data."""
    if HINDSIGHT in scores.policies or not rollouts.episodes:
        return scores
    success = np.stack([ep.success for ep in rollouts.episodes])
    best = int(np.argmax(success.mean(0)))
    policies = list(scores.policies)
    after = policies.index("best-single") + 1 if "best-single" in policies else min(1, len(policies))
    policies.insert(after, HINDSIGHT)
    name = rollouts.behaviors[best]
    labels = {**scores.labels, HINDSIGHT: f"Best single behavior in hindsight ({name}, best on these episodes)"}
    choice, won = dict(scores.choice), dict(scores.success)
    for rig in scores.rigs:
        choice[HINDSIGHT, rig] = np.full(len(success), best, np.int64)
        won[HINDSIGHT, rig] = success[:, best].astype(np.int64)
    return Scores(policies, labels, scores.rigs, choice, won, scores.extras)


def differences(rollouts: Rollouts, scores: Scores, key: str) -> dict[str, Any]:
    """Paired differences: ``key`` minus every other row, per rig (``"vbes - best-single"``),
    and every selector row's other rigs minus its first (``"vbes@unseen - vbes@training"``)."""
    if key not in scores.policies or not rollouts.episodes:
        return {}
    objects = object_index(rollouts)
    first = scores.rigs[0]
    out: dict[str, Any] = {}
    for other in scores.policies:
        if other != key:
            out[f"{key} - {other}"] = {
                rig: paired(scores.success[key, rig], scores.success[other, rig], objects) for rig in scores.rigs
            }
    for sel in [key, *(k for k in scores.extras if k != key and k in scores.policies)]:
        for rig in scores.rigs[1:]:
            out[f"{sel}@{rig} - {sel}@{first}"] = paired(scores.success[sel, rig], scores.success[sel, first], objects)
    return out


def best_behavior(rollouts: Rollouts, prior: np.ndarray) -> list[str]:
    """Per episode: the succeeding behavior with the highest training success, or "none"."""
    names = rollouts.behaviors
    out = []
    for ep in rollouts.episodes:
        out.append(names[int(np.argmax(ep.success * 10.0 + prior))] if ep.success.any() else "none")
    return out


def category_groups(categories: set[str]) -> dict[str, set[str]]:
    """Each category alone, and each ``type`` of categories named ``type/family`` (the transport
    task's rigid, granular and liquid) with all of its families, in sorted order."""
    groups: dict[str, set[str]] = {c: {c} for c in categories}
    for c in categories:
        if "/" in c:
            groups.setdefault(c.split("/", 1)[0], set()).add(c)
    return {name: groups[name] for name in sorted(groups)}


def summarise(rollouts: Rollouts, scores: Scores, selector_key: str = "vbes") -> dict[str, Any]:
    """Rates per (policy, rig) and per category, and the issue's targets with their margins."""
    eps = rollouts.episodes
    groups = category_groups({e.category for e in eps})
    table: dict[str, dict[str, Any]] = {}
    per_category: dict[str, dict[str, dict[str, Any]]] = {}
    objects = object_index(rollouts)
    for key in scores.policies:
        table[key] = {"label": scores.labels[key]}
        for rig in scores.rigs:
            table[key][rig] = rate_cell(scores.success[key, rig], objects)
        per_category[key] = {}
        for c, members in groups.items():
            mask = np.asarray([e.category in members for e in eps])
            per_category[key][c] = {
                rig: rate_cell(scores.success[key, rig][mask], objects[mask]) for rig in scores.rigs
            }
    out: dict[str, Any] = {
        "task": rollouts.task,
        "library": rollouts.header["library"]["name"],
        "catalogue": rollouts.header["catalogue"]["name"],
        "split": rollouts.config.split,
        "episodes": len(eps),
        "configurations": len({e.configuration for e in eps}),
        "objects": len({e.object for e in eps}),
        "seed": rollouts.config.seed,
        "rigs": scores.rigs,
        "table": table,
        "per_category": per_category,
        "extras": scores.extras,
    }
    out["differences"] = differences(rollouts, scores, selector_key)
    selectors = [k for k in scores.extras if k in scores.policies]
    out["targets"] = targets(rollouts.task, table, scores.rigs, selector_key, out["differences"], selectors)
    return out


def targets(
    task: str,
    table: dict[str, Any],
    rigs: list[str],
    key: str,
    diffs: dict[str, Any] | None = None,
    selectors: list[str] | None = None,
) -> dict[str, Any]:
    """On the first rig: V-BEs >= the task's success (SUCCESS) and >= 0.90 x oracle, V-BEs - best
    single (chosen on the training data) >= the task's margin with its paired interval above 0
    where ``diffs`` (:func:`differences`) has it; for ``key`` and every other selector row, each
    other rig within 0.05 of the first."""
    if key not in table or "oracle" not in table:
        return {}
    diffs = diffs or {}
    first = rigs[0]
    v = table[key][first]["rate"]
    out: dict[str, Any] = {}
    if task in SUCCESS:
        out["vbes_success"] = {"value": v, "target": SUCCESS[task]}
    oracle = table["oracle"][first]["rate"]
    out["vbes_over_oracle"] = {"value": v / oracle if oracle else None, "target": 0.90}
    if "best-single" in table:
        out["vbes_minus_best_single"] = {
            "value": v - table["best-single"][first]["rate"],
            "target": MARGIN.get(task, 0.0),
        }
        pair = diffs.get(f"{key} - best-single", {}).get(first)
        if pair is not None:
            out["vbes_minus_best_single"]["interval"] = [pair["ci95_low"], pair["ci95_high"]]
    for sel in [key, *(s for s in selectors or [] if s != key and s in table)]:
        for rig in rigs[1:]:
            name = f"{rig}_minus_{first}" if sel == key else f"{sel}_{rig}_minus_{first}"
            out[name] = {"value": table[sel][rig]["rate"] - table[sel][first]["rate"], "target": -0.05}
            pair = diffs.get(f"{sel}@{rig} - {sel}@{first}")
            if pair is not None:
                out[name]["interval"] = [pair["ci95_low"], pair["ci95_high"]]
    for name, t in out.items():
        t["met"] = t["value"] is not None and t["value"] >= t["target"] - 1e-12
        if name == "vbes_minus_best_single" and "interval" in t:
            t["met"] = t["met"] and t["interval"][0] > 0  # the margin, and the paired interval above 0
    return out


def cell(r: dict[str, Any]) -> str:
    """``rate [Wilson] [objects] (n=episodes)``; the objects' interval where the cell has one."""
    objects = f" [{r['objects_ci95_low']:.3f}, {r['objects_ci95_high']:.3f}]" if "objects_ci95_low" in r else ""
    return f"{r['rate']:.3f} [{r['ci95_low']:.3f}, {r['ci95_high']:.3f}]{objects} (n={r['n']})"


def difference_cell(d: dict[str, float]) -> str:
    return f"{d['value']:+.3f} [{d['ci95_low']:+.3f}, {d['ci95_high']:+.3f}]"


def _target_cells(name: str, t: dict[str, Any]) -> tuple[str, str]:
    """Measured (with its paired interval) and wanted, as the tables print them."""
    signed = "minus" in name
    value = "-" if t["value"] is None else f"{t['value']:+.3f}" if signed else f"{t['value']:.3f}"
    if "interval" in t:
        value += f" [{t['interval'][0]:+.3f}, {t['interval'][1]:+.3f}]"
    want = f">= {t['target']:+.2f}" if signed else f">= {t['target']:.2f}"
    if name == "vbes_minus_best_single" and "interval" in t:
        want += ", interval above 0"
    return value, want


def table_md(summary: dict[str, Any]) -> str:
    rigs = summary["rigs"]
    lines = [
        f"# {summary['task']}: success on unseen objects ({summary['catalogue']} {summary['split']}, "
        f"{summary['objects']} objects, {summary['configurations']} configurations, {summary['episodes']} episodes, "
        f"seed {summary['seed']})",
        "",
        "Success rate [95% Wilson interval over episodes] [95% bootstrap interval over objects: objects "
        "resampled, each with all its episodes] (episodes); one column per camera rig.",
        "",
        "| Method | " + " | ".join(f"{r} rig" for r in rigs) + " |",
        "|---|" + "---|" * len(rigs),
    ]
    for row in summary["table"].values():
        lines.append(f"| {row['label']} | " + " | ".join(cell(row[r]) for r in rigs) + " |")
    diffs = summary.get("differences") or {}
    rows = [(name, d) for name, d in diffs.items() if "@" not in name]
    if rows:
        labels = {k: v["label"] for k, v in summary["table"].items()}
        lines += ["", "Paired differences on the same episodes [95% bootstrap over objects, both rows together]:", ""]
        lines += ["| Difference | " + " | ".join(f"{r} rig" for r in rigs) + " |", "|---|" + "---|" * len(rigs)]
        for name, d in rows:
            a, b = name.split(" - ")
            lines.append(f"| {labels[a]} minus {labels[b]} | " + " | ".join(difference_cell(d[r]) for r in rigs) + " |")
    if summary.get("targets"):
        lines += ["", "| Target | Measured | Wanted | Met |", "|---|---|---|---|"]
        for name, t in summary["targets"].items():
            value, want = _target_cells(name, t)
            lines.append(f"| {name.replace('_', ' ')} | {value} | {want} | {'yes' if t['met'] else 'no'} |")
    lines += ["", "## Per category (first rig)", ""]
    keys = list(summary["table"])
    lines += ["| Category | " + " | ".join(summary["table"][k]["label"] for k in keys) + " |"]
    lines += ["|---|" + "---|" * len(keys)]
    for c in next(iter(summary["per_category"].values())):
        row = [summary["per_category"][k][c][rigs[0]] for k in keys]
        lines.append(f"| {c} | " + " | ".join(f"{r['rate']:.2f} (n={r['n']})" for r in row) + " |")
    return "\n".join(lines) + "\n"


def episode_rows(rollouts: Rollouts, scores: Scores) -> list[dict[str, Any]]:
    """One row per episode: its scene, every behavior's outcome, every policy's choice per rig."""
    names = rollouts.behaviors + rollouts.baselines  # choices past the library are baselines
    rows = []
    for e, ep in enumerate(rollouts.episodes):
        row: dict[str, Any] = {
            "episode": ep.index,
            "configuration": ep.configuration,
            "object": ep.object,
            "category": ep.category,
            "pose": ep.pose,
            "scale": round(ep.scale, 4),
            "yaw": round(ep.yaw, 4),
            "seed": ep.seed,
        }
        for key in scores.policies:
            for rig in scores.rigs:
                row[f"{key}@{rig}"] = names[int(scores.choice[key, rig][e])]
                row[f"{key}@{rig}:success"] = int(scores.success[key, rig][e])
        for rig in scores.rigs:
            row[f"views@{rig}"] = " ".join(str(int(i)) for i in ep.views[rig]["camera_ids"])
        row.update({f"behavior:{b}": int(s) for b, s in zip(rollouts.behaviors, ep.success, strict=True)})
        for rig in scores.rigs:  # baselines that look at views may differ between rigs
            base = ep.baseline_success[rig]
            row.update({f"behavior:{b}@{rig}": int(s) for b, s in zip(rollouts.baselines, base, strict=True)})
        rows.append(row)
    return rows


def _csv(rows: list[dict[str, Any]]) -> bytes:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue().encode()


def _png(fig: Any) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def tick_label(label: str, width: int = 16) -> str:
    """A row label wrapped to lines of at most ``width`` characters (words kept whole), so
    that neighbouring bars' labels do not run into each other."""
    import textwrap

    return "\n".join(textwrap.wrap(label, width, break_long_words=False, break_on_hyphens=False))


def policy_colors(n: int) -> list[Any]:
    """``n`` distinct colours (tab10, then tab20 beyond ten policies)."""
    import matplotlib

    cmap = matplotlib.colormaps["tab10" if n <= 10 else "tab20"]
    return [cmap(i % cmap.N) for i in range(n)]


def bars_png(summary: dict[str, Any]) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(summary["table"].values())
    rigs = summary["rigs"]
    width = 0.8 / len(rigs)
    fig, ax = plt.subplots(figsize=(1.6 + 1.3 * len(rows), 3.6))
    x = np.arange(len(rows))
    for i, rig in enumerate(rigs):
        r = np.asarray([row[rig]["rate"] for row in rows])
        lo = np.maximum(r - np.asarray([row[rig]["ci95_low"] for row in rows]), 0.0)  # float noise at 0 and 1
        hi = np.maximum(np.asarray([row[rig]["ci95_high"] for row in rows]) - r, 0.0)
        ax.bar(x + (i - (len(rigs) - 1) / 2) * width, r, width, yerr=[lo, hi], capsize=3, label=f"{rig} rig")
    ax.set_xticks(x, [tick_label(row["label"]) for row in rows], fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success on unseen objects")
    ax.set_title(f"{summary['task']} ({summary['episodes']} episodes, 95% Wilson intervals)", fontsize=10)
    ax.legend(fontsize=8, loc="upper left")
    return _png(fig)


def categories_png(summary: dict[str, Any]) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rig = summary["rigs"][0]
    keys = list(summary["table"])
    cats = list(next(iter(summary["per_category"].values())))
    width = 0.8 / len(keys)
    fig, ax = plt.subplots(figsize=(1.5 + 0.9 * len(cats), 3.4))
    x = np.arange(len(cats))
    for i, (k, color) in enumerate(zip(keys, policy_colors(len(keys)), strict=True)):
        r = [summary["per_category"][k][c][rig]["rate"] for c in cats]
        ax.bar(x + (i - (len(keys) - 1) / 2) * width, r, width, color=color, label=summary["table"][k]["label"])
    ax.set_xticks(x, cats, fontsize=8, rotation=30)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel(f"success ({rig} rig)")
    ax.legend(fontsize=7, ncol=2, loc="upper left", bbox_to_anchor=(0, -0.25))
    return _png(fig)


def confusion_png(best: list[str], chosen: list[str], succeeded: np.ndarray, title: str) -> bytes:
    """Counts of (episode's best behavior, selected behavior); a cell's share of successes as text."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted(set(best), key=lambda b: (b == "none", b))
    cols = sorted(set(chosen))
    counts = np.zeros((len(rows), len(cols)), np.int64)
    wins = np.zeros_like(counts)
    for b, c, s in zip(best, chosen, succeeded, strict=True):
        counts[rows.index(b), cols.index(c)] += 1
        wins[rows.index(b), cols.index(c)] += int(s)
    fig, ax = plt.subplots(figsize=(2.5 + 0.45 * len(cols), 2 + 0.35 * len(rows)))
    ax.imshow(counts, cmap="Blues")
    for i in range(len(rows)):
        for j in range(len(cols)):
            if counts[i, j]:
                ax.text(j, i, f"{wins[i, j]}/{counts[i, j]}", ha="center", va="center", fontsize=7)
    ax.set_xticks(range(len(cols)), cols, rotation=60, ha="right", fontsize=7)
    ax.set_yticks(range(len(rows)), rows, fontsize=7)
    ax.set_xlabel("selected behavior (cell: succeeded / episodes)")
    ax.set_ylabel("best behavior of the episode")
    ax.set_title(title, fontsize=9)
    return _png(fig)


def caption_frames(frames: list[np.ndarray], lines: list[str]) -> list[np.ndarray]:
    """``lines`` written in a dark band at the top of every frame."""
    from PIL import Image, ImageDraw

    out = []
    for f in frames:
        img = Image.fromarray(f)
        draw = ImageDraw.Draw(img)
        draw.rectangle([0, 0, img.width, 12 * len(lines) + 4], fill=(0, 0, 0))
        for i, text in enumerate(lines):
            draw.text((4, 2 + 12 * i), text, fill=(255, 255, 255))
        out.append(np.asarray(img))
    return out


def gif_bytes(frames: list[np.ndarray], fps: int = 20, every: int = 2) -> bytes:
    import imageio.v3 as iio

    kept = frames[::every] + [frames[-1]] * 10  # hold the last frame
    return iio.imwrite("<bytes>", np.stack(kept), extension=".gif", duration=int(1000 * every / fps), loop=0)


def _html(summary: dict[str, Any], samples: list[dict[str, Any]], files: dict[str, str]) -> str:
    rigs = summary["rigs"]
    esc = html.escape
    head = "".join(f"<th>{esc(r)} rig</th>" for r in rigs)
    body = "".join(
        f"<tr><td>{esc(row['label'])}</td>" + "".join(f"<td>{esc(cell(row[r]))}</td>" for r in rigs) + "</tr>"
        for row in summary["table"].values()
    )
    target_rows = ""
    for k, t in summary.get("targets", {}).items():
        value, want = _target_cells(k, t)
        verdict = "<td class=ok>met</td>" if t["met"] else "<td class=miss>missed</td>"
        name = esc(k.replace("_", " "))
        target_rows += f"<tr><td>{name}</td><td>{esc(value)}</td><td>{esc(want)}</td>{verdict}</tr>"
    sample_html = "".join(
        f"<figure><img src='{esc(s['file'])}' width=320><figcaption>{esc(s['caption'])}</figcaption></figure>"
        for s in samples
    )
    links = " · ".join(f"<a href='{esc(v)}'>{esc(k)}</a>" for k, v in files.items())
    title = f"vbes evaluation: {summary['task']} on {summary['catalogue']} {summary['split']}"
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>{esc(title)}</title>
<style>
body {{ font-family: sans-serif; margin: 2em; max-width: 1200px; }}
table {{ border-collapse: collapse; margin: 1em 0; }}
td, th {{ border: 1px solid #bbb; padding: 4px 10px; font-size: 14px; }}
th {{ background: #eee; }} .ok {{ color: #070; }} .miss {{ color: #b00; }}
img {{ max-width: 100%; height: auto; }}
figure {{ display: inline-block; margin: 6px; }} figcaption {{ font-size: 12px; max-width: 320px; }}
</style></head><body>
<h1>{esc(title)}</h1>
<p>{summary["objects"]} unseen objects, {summary["configurations"]} configurations, {summary["episodes"]} episodes
(seed {summary["seed"]}); library {esc(summary["library"])}. Success rate [95% Wilson interval over episodes]
[95% bootstrap interval over objects] (episodes).</p>
<table><tr><th>Method</th>{head}</tr>{body}</table>
<h2>Targets</h2><table><tr><th>target</th><th>measured [paired interval]</th><th>wanted</th><th></th></tr>
{target_rows}</table>
<h2>Success with intervals</h2><img src="bars.png">
<h2>Per category</h2><img src="categories.png">
<h2>Selected vs best behavior</h2><img src="confusion.png">
<h2>Sample episodes (replayed live)</h2>{sample_html}
<h2>Files</h2><p>{links}</p>
</body></html>
"""


def write_report(
    out: Path,
    rollouts: Rollouts,
    scores: Scores,
    prior: np.ndarray,
    samples: int = 4,
    selector_key: str = "vbes",
    run_info: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write every report file under ``out``; returns the summary (also in summary.json)."""
    from vbes.evaluation.online import Replayer

    out = Path(out)
    scores = with_hindsight(rollouts, scores)
    summary = summarise(rollouts, scores, selector_key)
    summary["run"] = run_info or {}
    rows = episode_rows(rollouts, scores)
    atomic_write_bytes(out / "episodes.csv", _csv(rows))
    atomic_write_bytes(out / "episodes.json", json.dumps(rows, indent=1).encode())
    atomic_write_bytes(out / "bars.png", bars_png(summary))
    atomic_write_bytes(out / "categories.png", categories_png(summary))
    key = selector_key if selector_key in scores.policies else scores.policies[-1]
    rig = scores.rigs[0]
    names = rollouts.behaviors + rollouts.baselines
    best = best_behavior(rollouts, prior)
    chosen = [names[int(i)] for i in scores.choice[key, rig]]
    title = f"{scores.labels[key]}, {rig} rig"
    atomic_write_bytes(out / "confusion.png", confusion_png(best, chosen, scores.success[key, rig], title))

    sample_info: list[dict[str, Any]] = []
    if samples:
        replayer = Replayer(rollouts)
        picks = _sample_episodes(scores.success[key, rig], [e.object for e in rollouts.episodes], samples)
        for e in picks:
            ep = rollouts.episodes[e]
            b = int(scores.choice[key, rig][e])
            success, frames = replayer.replay(ep, b, rig)
            lines = [
                f"{scores.labels[key]} chose {names[b]}",
                f"{ep.category} {ep.object} ({ep.pose}): {'SUCCESS' if success else 'failure'}",
            ]
            name = f"samples/episode-{ep.index:05d}-{names[b]}.gif"
            atomic_write_bytes(out / name, gif_bytes(caption_frames(frames, lines)))
            sample_info.append(
                {
                    "episode": ep.index,
                    "behavior": names[b],
                    "success": success,
                    "recorded_success": bool(ep.outcome(b, rig)),
                    "file": name,
                    "caption": " / ".join(lines),
                }
            )
        replayer.close()
    summary["samples"] = sample_info
    summary["replay_agrees"] = sum(s["success"] == s["recorded_success"] for s in sample_info)
    files = {
        "table.md": "table.md",
        "summary.json": "summary.json",
        "episodes.csv": "episodes.csv",
        "episodes.json": "episodes.json",
    }
    atomic_write_bytes(out / "table.md", table_md(summary).encode())
    atomic_write_bytes(out / "summary.json", json.dumps(summary, indent=1, default=float).encode())
    atomic_write_bytes(out / "index.html", _html(summary, sample_info, files).encode())
    return summary


def _sample_episodes(success: np.ndarray, objects: list[str], count: int) -> list[int]:
    """Up to ``count`` episodes, half where the policy succeeded and half where it failed,
    each of another object while there are others."""

    def spread(indices: list[int]) -> list[int]:
        first, seen = [], set()
        for i in indices:
            if objects[i] not in seen:
                first.append(i)
                seen.add(objects[i])
        return first + [i for i in indices if i not in first]

    wins = spread([int(i) for i in np.flatnonzero(success)])
    losses = spread([int(i) for i in np.flatnonzero(success == 0)])
    picks = wins[: (count + 1) // 2] + losses[: count // 2]
    rest = [i for i in wins + losses if i not in picks]
    return sorted((picks + rest)[:count])
