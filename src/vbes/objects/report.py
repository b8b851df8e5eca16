"""Text reports of catalogues (``vbes objects list`` / ``build``)."""

from __future__ import annotations

from vbes.objects.catalogue import Catalogue


def format_stats(catalogue: Catalogue) -> str:
    """A table with one row per category and a total row."""
    lo, hi = catalogue.config.scale_range
    rows = catalogue.stats()
    w = max([10, *(len(str(r["category"])) for r in rows)])
    head = (
        f"{'category':<{w}} {'train':>5} {'test':>4} {'rej':>3}  {'size cm':>11}  "
        f"{f'x{lo:g}-{hi:g} cm':>11}  {'concave':<7} {'solidity':>8}  pieces min/mean/max"
    )
    lines = [f"catalogue {catalogue.config.name} (seed {catalogue.config.seed})", head, "-" * len(head)]
    for r in rows:
        s0, s1 = r["size_cm"]  # type: ignore[misc]
        c0, c1 = r["scaled_size_cm"]  # type: ignore[misc]
        p0, pm, p1 = r["pieces"]  # type: ignore[misc]
        lines.append(
            f"{r['category']:<{w}} {r['train']:>5} {r['test']:>4} {r['rejected']:>3}  {s0:5.1f}-{s1:<5.1f}  "
            f"{c0:5.1f}-{c1:<5.1f}  {'yes' if r['concave'] else 'no':<7} {r['solidity']:>8.2f}  "
            f"{p0}/{pm:.1f}/{p1}"
        )
    n_train = sum(1 for n in catalogue.objects if catalogue.split[n] == "train")
    n_test = len(catalogue.objects) - n_train
    confs = catalogue.configurations
    lines.append(
        f"total: {len(catalogue.objects)} objects ({n_train} train / {n_test} test), "
        f"{len(catalogue.rejected)} rejected, {len(catalogue.repaired)} repaired; configurations "
        f"{len(confs['train'])} train / {len(confs['test'])} test"
    )
    for name, reason in catalogue.rejected.items():
        lines.append(f"rejected {name}: {reason}")
    return "\n".join(lines)
