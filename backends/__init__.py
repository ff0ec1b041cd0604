"""Backends: each compiles a validated `snnir` network into something that runs.

Every backend is one folder with one `compile()` entry point. `BACKENDS` names the executors
that `neuroblimp infer --backend` offers and `TARGETS` the artefacts `neuroblimp compile
--target` writes; both are resolved lazily so that a Pi without lava or torch never imports
them.
"""

from __future__ import annotations

import importlib
from typing import Any, Callable

#: infer backend name -> "module:function"; function(net, **opts) -> controller
#: (reset/step/run/counters) or, for pipelined graphs, an object with the same protocol.
BACKENDS: dict[str, str] = {
    "reference": "snnir.reference:compile",
    "reference-fixed": "snnir.fixed:compile",
    "cpu": "backends.cpu:compile_f64",
    "cpu-f32": "backends.cpu:compile_f32",
    "cpu-fixed": "backends.cpu:compile_fixed",
    "c": "backends.c.runtime:compile",
    "c-fixed": "backends.c.runtime:compile_fixed",
    "lava": "backends.loihi_stub:compile_float",
    "lava-fixed": "backends.loihi_stub:compile_fixed",
    "torch": "backends.torch:compile",
}

#: compile target -> "module:function"; function(net, out_path, **opts) -> dict (summary).
TARGETS: dict[str, str] = {
    "lava": "backends.loihi_stub.export:write_target",
    "nir": "backends.nir:write_target",
    "c": "backends.c:write_target",
}


def resolve(spec: str) -> Callable[..., Any]:
    """Import "module:function" and return the function."""
    module, _, func = spec.partition(":")
    return getattr(importlib.import_module(module), func)
