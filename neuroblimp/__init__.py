"""neuroblimp: compiler and runtime for evolved SNN altitude controllers of a radar-guided blimp.

The packages of the project sit beside this one: `snnir` (the IR and its reference semantics),
`backends` (CPU kernel in Rust, Lava), `radar`, `blimp`, `evolve` and `hardware`. This package
holds what they share: the command line, errors and file writing with provenance.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
