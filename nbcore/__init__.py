"""nbcore: the ground floor of neuroblimp.

The plumbing every other package shares, and nothing else: errors a user can act on
(`nbcore.errors`), atomic file writing and user-file reading (`nbcore.fileio`), what every
written file records (`nbcore.provenance`), what `--json` prints (`nbcore.console`), and the
version. It imports nothing of the project (ARCHITECTURE.md), so `snnir` and the on-board
runtime can depend on it without pulling anything else in.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
