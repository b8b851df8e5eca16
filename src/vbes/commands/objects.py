"""The ``vbes objects`` group, for :func:`vbes.cli.build_parser` to mount: object catalogues
(list, build, settle, gallery) and the import of a folder of meshes as an object set."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from vbes.commands.guards import claim_file, claim_out, mark_out, visible
from vbes.files import OVERWRITE_HELP

if TYPE_CHECKING:
    from vbes.objects.importer import ImportReport

#: The kind of output folder ``vbes objects build`` writes (see vbes.files.claim_folder).
OBJECTS_KIND = "object summaries folder"

_CATALOGUE_HELP = (
    "catalogue presets (grasp-tiny/small/paper, grasp-small-plus, grasp-broad, grasp-broad-val, real-pybullet, "
    "real-robosuite, push-tiny/small/paper; vbes.objects.catalogue.PRESETS) or JSON config files"
)
_WORKERS_HELP = "parallel build processes (default: all cores)"


def object_summaries(path: Path) -> bool:
    """A ``vbes objects build`` folder: NAME/catalogue.json per catalogue (and the gallery PNG)."""
    entries = visible(path)
    return bool(entries) and all((p / "catalogue.json").is_file() or p.suffix == ".png" for p in entries)


def _catalogue(name: str, args: argparse.Namespace, progress: bool = True):
    from vbes.objects.catalogue import build_catalogue, catalogue_config
    from vbes.sim.settle import SettleCheck

    config = catalogue_config(name)
    validator = None if getattr(args, "no_validate", False) else SettleCheck()
    return build_catalogue(config, validator=validator, workers=args.workers, progress=progress)


def _cmd_objects_list(args: argparse.Namespace) -> int:
    from vbes.objects.families import FAMILIES
    from vbes.objects.report import format_stats

    if args.families:
        width = max(len(n) for n in FAMILIES)
        for name, fam in FAMILIES.items():
            paragraph = " ".join((fam.generate.__doc__ or "").strip().split("\n\n")[0].split())
            doc = paragraph.split(". ")[0].rstrip(".") + "."
            print(f"{name:<{width}} {'(also lying on its side) ' if fam.tilted else ''}{doc}")
        return 0
    for name in args.catalogues:
        print(format_stats(_catalogue(name, args, progress=False)))
    return 0


def _cmd_objects_build(args: argparse.Namespace) -> int:
    import json
    import time

    from vbes.files import atomic_write_bytes
    from vbes.objects.report import format_stats

    claim_out(args.out, OBJECTS_KIND, args.overwrite, object_summaries)
    for name in args.catalogues:
        start = time.perf_counter()
        catalogue = _catalogue(name, args)
        seconds = time.perf_counter() - start
        print(format_stats(catalogue))
        print(f"built {catalogue.config.name} in {seconds:.1f} s with {args.workers or 'all'} workers")
        out = Path(args.out) / catalogue.config.name / "catalogue.json"
        summary = {
            "name": catalogue.config.name,
            "seed": catalogue.config.seed,
            "build_seconds": round(seconds, 2),
            "stats": catalogue.stats(),
            "split": catalogue.split,
            "rejected": catalogue.rejected,
            "repaired": list(catalogue.repaired),
            "configurations": {k: [c.__dict__ for c in v] for k, v in catalogue.configurations.items()},
        }
        mark_out(args.out, OBJECTS_KIND)
        atomic_write_bytes(out, json.dumps(summary, indent=1).encode())
        print(f"summary: {out}")
    return 0


def _cmd_objects_import(args: argparse.Namespace) -> int:
    from vbes.objects.importer import ImportConfig, import_meshes
    from vbes.sim.settle import SettleCheck

    config = ImportConfig(
        name=args.name,
        units=args.units,
        up_axis=args.up_axis,
        rest=args.rest,
        size_range=tuple(args.size_range),
        root_category=args.category,
        remesh_open=not args.no_remesh,
    )
    validator = None if args.no_validate else SettleCheck()
    report = import_meshes(Path(args.dir), Path(args.out), config, validator, overwrite=args.overwrite)
    return _print_import_report(report)


def _print_import_report(report: ImportReport) -> int:
    """Print what an import accepted and rejected; the exit status (1 when nothing was accepted)."""
    from vbes.objects.importer import units_note

    for e in report.accepted:
        print(f"imported {e['name']:<28} {e['category']:<10} {e['size_m'] * 100:5.1f} cm  {e['pieces']:>2} pieces")
        note = units_note(e)
        if note:
            print(f"         {note}")
    for e in report.rejected:
        print(f"rejected {e['reason']}")
    where = report.out if report.written else f"nothing written, {report.out} left as it was"
    print(f"{len(report.accepted)} imported, {len(report.rejected)} rejected -> {where}")
    return 0 if report.accepted else 1


def _cmd_objects_gallery(args: argparse.Namespace) -> int:
    from vbes.sim.gallery import gallery

    claim_file(args.out, "--out", ".png", "PNG")
    catalogue = _catalogue(args.catalogue, args)
    rows: dict[str, list] = {}
    for name, obj in catalogue.objects.items():
        if args.split == "all" or catalogue.split[name] == args.split:
            rows.setdefault(obj.category, []).append(obj)
    out = gallery(rows, Path(args.out), columns=args.columns, size=args.size, title=f"catalogue {args.catalogue}")
    print(f"gallery: {out} ({sum(min(len(v), args.columns) for v in rows.values())} objects)")
    return 0


def _cmd_objects_settle(args: argparse.Namespace) -> int:
    import numpy as np
    from tqdm import tqdm

    from vbes.objects.catalogue import rest_poses
    from vbes.sim.settle import SettleCheck

    check = SettleCheck()
    for name in args.catalogues:
        catalogue = _catalogue(name, args, progress=False)
        rows: dict[str, list] = {}
        for obj in tqdm(list(catalogue.objects.values()), desc=f"settle {name}", unit="obj"):
            for pose in rest_poses(obj):
                rows.setdefault(f"{obj.category}/{pose}", []).append(check.run(obj, pose))
        print(f"catalogue {name}: drop {check.drop_height * 100:.0f} cm, limit {check.max_steps} control steps")
        print(f"{'category/pose':<18} {'drops':>5} {'failed':>6}  settled step median/max  penetration max mm")
        for key in sorted(rows):
            res = rows[key]
            steps = [r.settled_step for r in res if r.settled_step is not None] or [0]
            print(
                f"{key:<18} {len(res):>5} {sum(r.reason is not None for r in res):>6}  "
                f"{np.median(steps):>13.0f}/{max(steps):<10} {max(r.max_penetration for r in res) * 1000:>10.2f}"
            )
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Add ``objects`` (``list``, ``build``, ``settle``, ``import``, ``gallery``) to the ``vbes`` subcommands."""
    objects = sub.add_parser("objects", help="object catalogues: list, build, import meshes, gallery")
    obj_sub = objects.add_subparsers(dest="objects", required=True, metavar="ACTION")

    def catalogue_command(name: str, func, nargs: str, default=None, **texts: str) -> argparse.ArgumentParser:
        cmd = obj_sub.add_parser(name, **texts)
        cmd.add_argument("catalogues", nargs=nargs, default=default, help=_CATALOGUE_HELP)
        cmd.add_argument("--workers", type=int, default=None, help=_WORKERS_HELP)
        cmd.set_defaults(func=func)
        return cmd

    lst = catalogue_command(
        "list",
        _cmd_objects_list,
        "*",
        ["grasp-small", "push-small"],
        help="per-category statistics of catalogues (builds them if needed)",
        description="Print, per category: train/test/rejected counts, base and scaled size range, "
        "whether the objects are concave (decomposed into several pieces), mean solidity (volume / "
        "hull volume) and collision pieces. Builds and validates objects not in the cache yet.",
    )
    lst.add_argument("--families", action="store_true", help="list the procedural families instead")

    build = catalogue_command(
        "build",
        _cmd_objects_build,
        "+",
        help="generate, decompose and settle-check every object of catalogues; time it",
        description="Build catalogues: generate meshes, convex-decompose them (cached by content "
        "hash), drop every object from 10 cm and check it settles (cached too), split by instance "
        "and draw configurations. Writes <out>/<name>/catalogue.json.",
    )
    build.add_argument("--out", default="runs/objects", help="summary folder (default: runs/objects)")
    build.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    build.add_argument("--no-validate", action="store_true", help="skip the settle check")

    catalogue_command(
        "settle",
        _cmd_objects_settle,
        "+",
        help="drop every accepted object again and print settle statistics per category",
        description="Re-run the settle check (drop from 10 cm, at most 100 control steps) on every "
        "accepted object and rest pose; print per category and pose the number of drops, failures, "
        "the control step at which objects came to rest and the deepest table contact.",
    )
    _add_import(obj_sub)
    _add_import_real(obj_sub)
    _add_gallery(obj_sub)


def _add_import(obj_sub: argparse._SubParsersAction) -> None:
    """``vbes objects import``."""
    imp = obj_sub.add_parser(
        "import",
        help="import a folder of meshes (one sub-folder per category) as an object set",
        description="Read OBJ/STL/GLB/GLTF/PLY/OFF files from DIR/<category>/ (files directly in DIR "
        "get --category), repair, convert units, stand upright on a resting face, rescale into "
        "--size-range, decompose, settle-check, and write an imported set to --out. Catalogue "
        "configs list such folders in 'imported'. Rejected files are printed with the reason.",
    )
    imp.add_argument("dir", help="folder of meshes")
    imp.add_argument(
        "--out",
        required=True,
        help="imported-set folder to write; a previous imported set there is replaced once the new one "
        "is complete (and kept if every mesh is rejected); anything else there is refused",
    )
    imp.add_argument(
        "--overwrite",
        action="store_true",
        help="replace whatever --out holds (a file, a data store, any folder), not only a previous imported set",
    )
    imp.add_argument("--name", default=None, help="set name (default: the folder name)")
    imp.add_argument("--units", choices=["auto", "m", "cm", "mm"], default="auto", help="file units (default: auto)")
    imp.add_argument(
        "--up-axis", choices=["+z", "-z", "+y", "-y", "+x", "-x"], default="+z", help="mesh up axis (ShapeNet: +y)"
    )
    imp.add_argument(
        "--rest",
        choices=["as-is", "nearest-stable", "most-stable"],
        default="nearest-stable",
        help="resting face: nearest to upright (default), most probable, or keep orientation",
    )
    imp.add_argument(
        "--size-range", nargs=2, type=float, default=[0.08, 0.25], metavar=("LO", "HI"), help="largest extent, metres"
    )
    imp.add_argument("--category", default="misc", help="category of files directly in DIR (default: misc)")
    imp.add_argument(
        "--no-remesh",
        action="store_true",
        help="reject open or self-intersecting meshes instead of closing them by voxel remeshing",
    )
    imp.add_argument("--no-validate", action="store_true", help="skip the settle check")
    imp.set_defaults(func=_cmd_objects_import)


def _cmd_objects_import_real(args: argparse.Namespace) -> int:
    from vbes.objects.real_sets import import_real_set
    from vbes.sim.settle import SettleCheck

    out, data = (Path(p) if p else None for p in (args.out, args.data_dir))
    report, missing = import_real_set(args.set, SettleCheck(), out, data, overwrite=args.overwrite)
    for line in missing:
        print(f"missing  {line}")
    return _print_import_report(report)


def _add_import_real(obj_sub: argparse._SubParsersAction) -> None:
    """``vbes objects import-real``."""
    from vbes.objects.real_sets import REAL_SETS

    imp = obj_sub.add_parser(
        "import-real",
        help="import the meshes a robot-learning package ships as a test-only real-mesh set",
        description="Arrange a package's object meshes by category (pybullet: pybullet_data's 25 toys, "
        "blocks, mugs, trays and tables; robosuite: its bottle, can, cereal box, milk carton, bread and "
        "lemon), import them as `vbes objects import` does (units, upright, 8-25 cm, decomposition, "
        "settle check) and write the set where the catalogue preset real-SET reads it. make's set-up "
        "installs both packages (robosuite without its dependencies: only its files are read).",
    )
    imp.add_argument("set", choices=sorted(REAL_SETS), help="which package's meshes")
    imp.add_argument("--out", default=None, help="imported-set folder (default: $VBES_CACHE_DIR/real-sets/SET)")
    imp.add_argument("--data-dir", default=None, help="the package's mesh folder (default: the installed package's)")
    imp.add_argument("--overwrite", action="store_true", help="replace whatever --out holds")
    imp.set_defaults(func=_cmd_objects_import_real)


def _add_gallery(obj_sub: argparse._SubParsersAction) -> None:
    """``vbes objects gallery``."""
    gal = obj_sub.add_parser(
        "gallery",
        help="render a catalogue as a PNG grid, a row per category",
        description="Drop every object on the table and photograph it at rest; one row per "
        "category, up to --columns objects each.",
    )
    gal.add_argument("catalogue", nargs="?", default="push-small", help=_CATALOGUE_HELP)
    gal.add_argument("--out", default="runs/objects/gallery.png", help="PNG to write")
    gal.add_argument("--columns", type=int, default=8, help="objects per row (default: 8)")
    gal.add_argument("--size", type=int, default=160, help="pixels per picture (default: 160)")
    gal.add_argument("--split", choices=["all", "train", "test"], default="all", help="which objects")
    gal.add_argument("--workers", type=int, default=None, help=_WORKERS_HELP)
    gal.set_defaults(func=_cmd_objects_gallery)
