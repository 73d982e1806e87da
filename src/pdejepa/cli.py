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
    "pdejepa.eval.tune",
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


def empty_value(argv: list[str]) -> str | None:
    """The option (or argument position) given an empty value: an empty string is never a
    default, nor the current folder, nor a name (``--out ''`` would write into ``.``)."""
    for i, token in enumerate(argv):
        if not token.strip():
            before = argv[i - 1] if i and argv[i - 1].startswith("-") else f"argument {i + 1}"
            return before
        if token.startswith("--") and "=" in token and not token.split("=", 1)[1].strip():
            return token.split("=", 1)[0]
    return None


def main(argv: list[str] | None = None) -> int:
    try:
        parser = build_parser()  # (imports every command's modules: a second or two)
    except KeyboardInterrupt:
        print("pdejepa: interrupted while starting; nothing was written", file=sys.stderr)
        return 130
    argv = sys.argv[1:] if argv is None else list(argv)
    empty = empty_value(argv)
    if empty is not None:
        command = next((a for a in argv if not a.startswith("-")), "")
        print(f"pdejepa {command}: error: {empty}: an empty value (give a path, a name or a number)".replace(
            "pdejepa : ", "pdejepa: "), file=sys.stderr)
        return 2
    args, unknown = parser.parse_known_args(argv)
    if unknown:  # named by the command they were given to (argparse's own message names only pdejepa)
        prog = " ".join(["pdejepa"] + ([args.command] if getattr(args, "command", None) else []))
        print(f"{prog}: error: unrecognized arguments: {' '.join(unknown)} (see {prog} --help)", file=sys.stderr)
        return 2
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
        if isinstance(e, OSError) and e.filename is not None and e.strerror:  # the file, not errno's text
            e = f"{e.filename}: {e.strerror}"
        print(f"pdejepa {args.command}: error: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:  # pathlib's resolve() of a link that leads back to itself (Python < 3.13)
        if not str(e).startswith("Symlink loop") or os.environ.get("PDEJEPA_DEBUG"):
            raise
        print(f"pdejepa {args.command}: error: {e}: a link that leads back to itself; give another path",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # every writer is atomic or resumable: nothing half-written is left as done
        print(f"pdejepa {args.command}: interrupted (what was written completely is kept; rerun to resume or "
              "redo the rest)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
