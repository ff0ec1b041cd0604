"""The JSON Schema of the `snnir` format, shipped in the package (`snnir/schema.json`).

The schema describes structure for other tools (editors, other languages); `snnir.load` is
stricter (shapes across nodes, increasing edges) and is the authority.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path
from typing import Any

SCHEMA_PATH = Path(__file__).with_name("schema.json")


@lru_cache(maxsize=1)
def schema() -> dict[str, Any]:
    return json.loads(SCHEMA_PATH.read_text())
