"""The one network-file loader: `snnir.load(path)`, and `fixed=True` for quantized files too.

    load("snn.json")                    -> snnir.Network (a quantized file is an IRError)
    load("snn.fixed.json", fixed=True)  -> snnir.quantize.QuantizedNetwork
    load("snn.json", fixed=True)        -> snnir.Network (fixed=True accepts both formats)

It reads the file's `format` and dispatches to `snnir.network.loads` or
`snnir.quantize.loads`; every error is an `IRError` naming the file and the JSON path.
"""

from __future__ import annotations

import json
import os
from typing import Any


def load(path: str | os.PathLike[str], *, fixed: bool = False) -> Any:
    """The network in `path`: a float `snnir.Network`, or with `fixed` also a quantized one."""
    from snnir.errors import IRError
    from snnir.network import loads, read_source

    data = read_source(path)
    if _peek_format(data) == "snnir-fixed":
        if not fixed:
            raise IRError("a quantized (snnir-fixed) network; this needs a float network "
                          "(snnir)", "$.format", source=str(path))
        from snnir import quantize

        return quantize.loads(data, source=str(path))
    return loads(data, source=str(path))


def _peek_format(data: bytes) -> Any:
    try:
        obj = json.loads(data)
    except (ValueError, RecursionError):
        return None
    return obj.get("format") if isinstance(obj, dict) else None
