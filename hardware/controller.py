"""The controller the loop runs: the compiled CPU kernel, or the numpy reference without it.

Both follow the controller protocol of `snnir.reference` (reset/step/run/counters).
"""

from __future__ import annotations

import os
from typing import Any

from nbcore.errors import UserError

BACKEND_CHOICES = ("cpu", "reference")


def load_network(path: str | os.PathLike[str]) -> Any:
    """A float `snnir` network from NET.json (one-line errors)."""
    import snnir
    from snnir.errors import IRError

    try:
        return snnir.load(path)
    except IRError as exc:
        raise UserError(str(exc)) from None


def make_controller(net: Any, backend: str = "cpu") -> tuple[Any, str, str | None]:
    """(controller, backend used, note): `cpu` falls back to `reference` with a note when the
    Rust extension is not built (`backends.cpu.AVAILABLE` false)."""
    if backend not in BACKEND_CHOICES:
        raise UserError(f"unknown backend {backend!r} (choose from "
                        f"{', '.join(BACKEND_CHOICES)})")
    if backend == "cpu":
        try:
            import backends.cpu as cpu
        except ImportError as exc:
            cpu, why = None, f"backends.cpu does not import ({exc})"
        else:
            why = getattr(cpu, "NOT_BUILT", "the CPU extension is not built")
        if cpu is not None and getattr(cpu, "AVAILABLE", False):
            return cpu.compile(net, mode="f64"), "cpu", None
        from snnir.reference import compile as ref_compile

        return ref_compile(net), "reference", f"cpu backend unavailable ({why}); " \
            "using the numpy reference"
    from snnir.reference import compile as ref_compile

    return ref_compile(net), "reference", None
