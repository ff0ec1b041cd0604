"""What commands print for machines: one JSON document per `--json`."""

from __future__ import annotations

import json
import sys


def print_json(obj: object) -> None:
    """What `--json` prints: one JSON document on stdout (NaN and inf are errors)."""
    json.dump(obj, sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")
