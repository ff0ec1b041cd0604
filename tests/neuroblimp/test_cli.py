"""The `neuroblimp` command itself: version, help on every command, no tracebacks."""

from __future__ import annotations

import re

from conftest import run_cli

import neuroblimp
from neuroblimp.cli import build_parser


def test_version() -> None:
    r = run_cli("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"neuroblimp {neuroblimp.__version__}"


def _commands(parser, prefix=()):
    for action in parser._actions:
        if action.__class__.__name__ == "_SubParsersAction":
            for name, sub in action.choices.items():
                yield (*prefix, name)
                yield from _commands(sub, (*prefix, name))


def test_help_on_every_command() -> None:
    commands = list(_commands(build_parser()))
    assert ("ir", "validate") in commands and ("infer",) in commands
    for cmd in commands:
        r = run_cli(*cmd, "--help")
        assert r.returncode == 0, (cmd, r.stderr)
        assert re.search(r"usage: neuroblimp", r.stdout)


def test_unknown_command_is_an_error() -> None:
    r = run_cli("fly-to-the-moon")
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_help_imports_no_numpy() -> None:
    """`neuroblimp --help` on a Pi Zero must not pay for numpy (about 1 s there)."""
    import subprocess
    import sys

    code = ("import sys; import neuroblimp.cli as c; c.build_parser(); "
            "print(sorted(m for m in ('numpy', 'scipy', 'torch', 'lava') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
