"""The ``vbes bench`` group, for :func:`vbes.cli.build_parser` to mount: benchmarks against
baselines measured in the same run. :func:`add_commands` adds the group with the simulation,
catalogue and push-training benchmarks and returns its subparsers, where the other groups add
theirs (``add_bench`` of vbes.commands.data and vbes.commands.selector)."""

from __future__ import annotations

import argparse


def _cmd_bench_sim(args: argparse.Namespace) -> int:
    from vbes.bench.sim import bench_sim, format_results

    results = bench_sim(task=args.task, steps=args.steps, renders=args.renders, rounds=args.rounds)
    print(format_results(results))
    return 0


def _cmd_bench_objects(args: argparse.Namespace) -> int:
    from vbes.bench.objects import bench_objects, format_timing

    print(format_timing(bench_objects(tuple(args.catalogues), args.workers)))
    return 0


def _cmd_bench_push_training(args: argparse.Namespace) -> int:
    from vbes.bench.push_training import bench_push_training, format_results

    print(format_results(bench_push_training(args.steps, args.catalogue)))
    return 0


def _cmd_bench_transport_fidelity(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from vbes.files import atomic_write_bytes
    from vbes.workflows.transport_fidelity import transport_fidelity

    result = transport_fidelity(args.catalogue, args.trials, args.fine_count, args.seed)
    summary = result.summary()
    a, e = summary["agreement"], summary["agreement_where_either_succeeded"]
    print(
        f"{summary['trials']} trials: outcomes agree {a['rate']:.3f} [{a['ci95_low']:.3f}, {a['ci95_high']:.3f}]; "
        f"where either succeeded {e['rate']:.3f} (n={e['n']}); success {summary['coarse_success']['rate']:.3f} "
        f"coarse vs {summary['fine_success']['rate']:.3f} with {args.fine_count} particles; "
        f"time {summary['seconds']['coarse']} s vs {summary['seconds']['fine']} s ({summary['time_ratio']}x)"
    )
    if args.json:
        atomic_write_bytes(Path(args.json), json.dumps({"summary": summary, "trials": result.rows}, indent=1).encode())
    return 0


def add_commands(sub: argparse._SubParsersAction) -> argparse._SubParsersAction:
    """Add ``bench`` (``sim``, ``objects``, ``push-training``, ``transport-fidelity``) to the ``vbes``
    subcommands; returns
    the group's subparsers for the benchmarks of other groups."""
    bench = sub.add_parser("bench", help="benchmarks against baselines measured in the same run")
    bench_sub = bench.add_subparsers(dest="bench", required=True, metavar="BENCH")
    sim = bench_sub.add_parser(
        "sim",
        help="env steps/s vs bare mj_step, and 3-view RGB-D cost vs bare mujoco.Renderer",
        description="Times env.step (through gymnasium.make) against mujoco.mj_step with the same "
        "number of substeps on the same compiled model, and the env's 3-view RGB-D observation "
        "against mujoco.Renderer colour + depth calls for the same cameras. Rounds alternate "
        "baseline and vbes; medians are reported.",
    )
    sim.add_argument(
        "--task", choices=["push", "grasp", "transport"], default="push", help="environment (default: push)"
    )
    sim.add_argument("--steps", type=int, default=200, help="control steps per round (default: 200)")
    sim.add_argument("--renders", type=int, default=30, help="observations per round (default: 30)")
    sim.add_argument("--rounds", type=int, default=5, help="alternating rounds (default: 5)")
    sim.set_defaults(func=_cmd_bench_sim)
    bobj = bench_sub.add_parser(
        "objects",
        help="catalogue build from an empty cache vs the same build from the cache",
        description="Build catalogues (generate, CoACD-decompose, settle-check) into a fresh temporary "
        "cache, then build them again from it; prints both times and their ratio.",
    )
    bobj.add_argument("catalogues", nargs="*", default=["grasp-small", "push-small"], help="catalogue presets")
    bobj.add_argument("--workers", type=int, default=2, help="build processes (default: 2)")
    bobj.set_defaults(func=_cmd_bench_objects)
    bpt = bench_sub.add_parser(
        "push-training",
        help="push-policy training throughput vs the single-env 1:1 DDPG+HER setting",
        description="Train the push recipe (4 envs, 2 gradient steps per vector step) and the baseline "
        "(1 env, 1 gradient step per env step) for --steps env steps each on the same catalogue; print "
        "env and gradient steps per second and their ratio (the time before learning starts included).",
    )
    bpt.add_argument("--steps", type=int, default=3000, help="env steps per configuration (default: 3000)")
    bpt.add_argument("--catalogue", default="push-small", help="object catalogue (default: push-small)")
    bpt.set_defaults(func=_cmd_bench_push_training)
    btf = bench_sub.add_parser(
        "transport-fidelity",
        help="transport outcomes with the preset's particles vs many more of the same volume",
        description="Sample (granular or liquid configuration, pour behavior) trials; run each with the "
        "catalogue's particles and with --fine-count particles of the same total volume and mass. Prints "
        "the outcome agreement with its 95% interval, the agreement where either run succeeded, both "
        "success rates and both run times.",
    )
    btf.add_argument("--catalogue", default="transport-small", help="transport catalogue (default: transport-small)")
    btf.add_argument("--trials", type=int, default=100, help="sampled trials (default: 100)")
    btf.add_argument("--fine-count", type=int, default=1000, help="particles of the fine fill (default: 1000)")
    btf.add_argument("--seed", type=int, default=0, help="seed of the sample (default: 0)")
    btf.add_argument("--json", help="also write the summary and every trial to this JSON file")
    btf.set_defaults(func=_cmd_bench_transport_fidelity)
    return bench_sub
