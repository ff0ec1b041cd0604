"""The `neuroblimp` command.

Each package contributes its subcommands through a `register(subparsers)` function in its
own `cli.py`; heavy imports happen inside the command functions, so `neuroblimp --help` stays
fast on a Pi Zero. Every command runs inside `nbcore.boundary`: a `UserError`, the IR's
`IRError`, an OS error (read-only file system, disk full, ...), a `MemoryError` or an overflow
becomes one line on stderr and its exit code, and a failed command's partial outputs are
removed; nothing a user does wrong shows a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from nbcore import __version__, boundary
from snnir.errors import IRError

#: Modules whose `register(subparsers)` adds commands, in the order `--help` lists them.
COMMAND_MODULES = (
    "neuroblimp.ir",      # ir ...
    "backends.cli",       # infer, compile, simulate
    "blimp.cli",          # identify
    "radar.cli",          # radar ...
    "evolve.cli",         # evolve
    "hardware.cli",       # fly, teleop, log
    "backends.torch.cli",  # train
    "neuroblimp.demo",    # demo
    "neuroblimp.bench",   # bench
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="neuroblimp",
        description="Evolve, compile, simulate and fly spiking neural network altitude "
        "controllers for a radar-guided indoor blimp.",
    )
    parser.add_argument("--version", action="version",
                        version=f"neuroblimp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name is not None and (name + ".").startswith(exc.name + "."):
                continue  # a command module not present in this install
            raise
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    return boundary.run(func, args, prog="neuroblimp", user_errors=(IRError,))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
