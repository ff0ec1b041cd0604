"""Moved to `nbcore.errors` in 0.2.0; this alias keeps 0.1 code importing (CHANGELOG)."""

from nbcore.errors import MissingExtra, UserError, require

__all__ = ["MissingExtra", "UserError", "require"]
