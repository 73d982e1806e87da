"""The ``pdejepa`` command line: one subcommand per stage of the pipeline.

Each stage module exposes ``add_parser(subparsers)``; the subcommand's handler is stored as
the parser's ``func`` default and receives the parsed arguments.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from pdejepa import threads
from pdejepa.files import Busy

threads.set_passive_wait()  # before any stage module imports torch

# Stage modules, in pipeline order; each registers its subcommands.
STAGES = [
    "pdejepa.eval.quickstart",
    "pdejepa.eval.simulate",
    "pdejepa.data.cli",
    "pdejepa.train.cli",
    "pdejepa.eval.cli",
    "pdejepa.reproduce.cli",
]


QUICK_COMMANDS = ("compare", "plot")  # no heavy compute: no thread sampling at start-up


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pdejepa",
        description=(
            "Goal-agnostic control of PDEs with a joint-embedding (JEPA) world model: simulate "
            "PDE Control Gym's 2D Navier-Stokes cavity, generate offline data, train the world "
            "model, and control the simulator with latent MPPI."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in STAGES:
        importlib.import_module(name).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        if args.command not in QUICK_COMMANDS:
            threads.apply(getattr(args, "threads", None))
        return int(args.func(args) or 0)
    except (ValueError, OSError, Busy, ModuleNotFoundError) as e:  # bad input, a file problem, a busy output,
        # an optional dependency not installed
        if os.environ.get("PDEJEPA_DEBUG"):
            raise
        print(f"pdejepa {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
