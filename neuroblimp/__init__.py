"""neuroblimp: compiler and runtime for evolved SNN altitude controllers of a radar-guided blimp.

This package is the roof of the project (ARCHITECTURE.md): the `neuroblimp` command, the demo,
its report and the benchmarks. The packages it drives sit beside it, each importing only the
layers below: `nbcore` (errors, file IO, provenance), `snnir` (the IR and its reference
semantics), `radar`, `blimp`, `backends`, `evolve` and `hardware`.
"""

from nbcore import __version__

__all__ = ["__version__"]
