"""Commands of the `evolve` package."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Add this package's commands to the `neuroblimp` parser."""
