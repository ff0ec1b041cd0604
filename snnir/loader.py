"""Load any network file the project reads: float IR (`snnir`) or quantized (`snnir-fixed`)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from snnir.errors import IRError


def load_any(path: str | os.PathLike[str]) -> Any:
    """A `snnir.Network`, or the quantized network of `snnir.quantize` for `snnir-fixed` files."""
    import snnir

    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise IRError("file not found", "$", source=str(p)) from None
    except (IsADirectoryError, PermissionError) as exc:
        raise IRError(f"cannot read ({exc.strerror})", "$", source=str(p)) from None
    fmt = _peek_format(data)
    if fmt == "snnir-fixed":
        from snnir import quantize

        return quantize.loads(data, source=str(p))
    return snnir.loads(data, source=str(p))


def _peek_format(data: bytes) -> Any:
    try:
        obj = json.loads(data)
    except (ValueError, RecursionError):
        return None
    return obj.get("format") if isinstance(obj, dict) else None
