"""The controller the loop runs: the compiled CPU kernel, or the numpy reference without it.

Both follow the controller protocol of `snnir.protocol` (reset/step/run/counters) and come
from `backends.registry`. `cpu` falls back to `reference`, with a note, where the Rust
extension is not built (a Pi where the wheel had no kernel).
"""

from __future__ import annotations

from typing import Any

from nbcore.errors import UserError

BACKEND_CHOICES = ("cpu", "reference")

#: backend asked for -> the backends tried in order.
FALLBACK = {"cpu": ("cpu", "reference"), "reference": ("reference",)}


def make_controller(net: Any, backend: str = "cpu") -> tuple[Any, str, str | None]:
    """(controller, backend used, note): the first available backend of `FALLBACK[backend]`;
    the note says why the one asked for was not used."""
    from backends import registry

    if backend not in BACKEND_CHOICES:
        raise UserError(f"unknown backend {backend!r} (choose from "
                        f"{', '.join(BACKEND_CHOICES)})")
    skipped = []
    for name in FALLBACK[backend]:
        entry = registry.get(registry.EXECUTOR, name)
        if entry.is_available():
            note = None
            if skipped:
                note = (f"{', '.join(skipped)} backend unavailable ({_why(skipped[0])}); "
                        f"using {name}")
            return registry.compile(net, name), name, note
        skipped.append(name)
    raise UserError(f"no backend available for {backend!r} (tried {', '.join(skipped)})")


def _why(name: str) -> str:
    if name == "cpu":
        import backends.cpu as cpu

        return cpu.NOT_BUILT
    return "not installed"
