"""Moved to `nbcore.fileio` in 0.2.0; this alias keeps 0.1 code importing (CHANGELOG)."""

from nbcore.fileio import *  # noqa: F403
from nbcore.fileio import __all__  # noqa: F401
