"""The ``vbes`` command line: one subcommand per job.

Errors in what the user gave (configs, options, files) print one line naming the field and
exit with status 2; nothing is left half-written. Errors of the system (permissions, a full
disk, a path that is not a folder) print one line ``vbes: COMMAND: PATH: REASON`` and exit
with status 1; ``vbes --debug ...`` raises them with their traceback instead.

This module is the registry: each command group lives in a module of :mod:`vbes.commands`
whose ``add_commands`` mounts it here (the order below is the order of ``vbes --help``).
"""

from __future__ import annotations

import argparse
import sys

from vbes.commands import baselines, bench, data, demo, errors, evaluation, library, objects, robot, selector
from vbes.config import ConfigError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vbes",
        description="Visually-grounded libraries of behaviors: simulation, libraries, selector, evaluation.",
    )
    parser.add_argument(
        "--debug",
        action="store_true",
        help="on an error, raise it with its full traceback instead of printing one line (before COMMAND)",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    demo.add_commands(sub)  # demo, scenes
    bench_sub = bench.add_commands(sub)  # bench sim, bench objects, bench push-training
    data.add_bench(bench_sub)  # bench collect, bench store
    data.add_commands(sub)  # collect, data
    selector.add_bench(bench_sub)  # bench selector
    train_sub = selector.add_commands(sub)  # train selector, selector
    baselines.add_train_imitation(train_sub)  # train imitation
    evaluation.add_commands(sub)  # evaluate, reproduce
    objects.add_commands(sub)  # objects
    library.add_commands(sub)  # library, library zoo
    robot.add_commands(sub)  # run
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command: a ConfigError prints one line and gives status 2, an OSError one line
    and 1, a closed stdout (``vbes ... | head``) ends quietly with 1, Ctrl-C one line and 130;
    ``--debug`` raises them."""
    parser = build_parser()
    args = None
    try:
        try:
            args = parser.parse_args(argv)
            code = int(args.func(args))
        except SystemExit:  # --help and usage errors: their text may meet a closed pipe too
            sys.stdout.flush()
            raise
        sys.stdout.flush()
        return code
    except ConfigError as err:
        if getattr(args, "debug", False):
            raise
        print("vbes: error: " + " ".join(str(err).splitlines()), file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: what was written is whole (atomic writes), say so in one line
        if getattr(args, "debug", False):
            raise
        print(f"vbes: {' '.join(errors.command_words(parser, args))}: interrupted", file=sys.stderr)
        return 130
    except Exception as err:
        os_err = errors.os_error(err)
        if os_err is None or getattr(args, "debug", False):
            raise
        if isinstance(os_err, BrokenPipeError):
            errors.silence_stdout()
            return 1
        print(errors.os_error_line(errors.command_words(parser, args), os_err), file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
