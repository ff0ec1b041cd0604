"""Load any network file the project reads: float IR (`snnir`) or quantized (`snnir-fixed`)."""

from __future__ import annotations

import json
import os
from typing import Any


def load_any(path: str | os.PathLike[str]) -> Any:
    """A `snnir.Network`, or the quantized network of `snnir.quantize` for `snnir-fixed` files."""
    import snnir
    from snnir.network import read_source

    data = read_source(path)
    fmt = _peek_format(data)
    if fmt == "snnir-fixed":
        from snnir import quantize

        return quantize.loads(data, source=str(path))
    return snnir.loads(data, source=str(path))


def _peek_format(data: bytes) -> Any:
    try:
        obj = json.loads(data)
    except (ValueError, RecursionError):
        return None
    return obj.get("format") if isinstance(obj, dict) else None
