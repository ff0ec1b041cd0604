"""The controller the loop runs: the C kernel, the Rust CPU kernel, or the numpy reference.

    auto        the platform's order, the first that loads: on ARM (the Pi) c, cpu, reference;
                elsewhere cpu, c, reference
    c           the C99 kernel through ctypes, built with the system compiler at first use
                (`backends.c.runtime`); falls back to the reference
    cpu         the Rust kernel (`backends.cpu`, not in the pure-Python wheel); falls back to the
                reference
    reference   the numpy reference (no fallback: it is the oracle)

Every one comes from `backends.registry` and follows the controller protocol of
`snnir.protocol`. Every fallback comes with a note (`fly` prints it as a warning and logs it
as an `# event`) naming what did not load, why, and what would fix it on this machine.
"""

from __future__ import annotations

import platform
from typing import Any

from nbcore.errors import UserError

BACKEND_CHOICES = ("auto", "c", "cpu", "reference")


def is_arm() -> bool:
    m = platform.machine().lower()
    return m.startswith("arm") or m.startswith("aarch64")


def platform_order() -> tuple[str, ...]:
    """`auto`'s order: the C kernel first on ARM (no Rust wheel for the Pi Zero's ARMv6)."""
    return ("c", "cpu", "reference") if is_arm() else ("cpu", "c", "reference")


def fallback_order(backend: str) -> tuple[str, ...]:
    """The executors tried, in order, for `--backend backend`."""
    if backend == "auto":
        return platform_order()
    return (backend,) if backend == "reference" else (backend, "reference")


def _try(net: Any, name: str) -> tuple[Any, str | None]:
    """(controller, None), or (None, why it did not load, with the fix)."""
    from backends import registry

    if name == "cpu" and not registry.get(registry.EXECUTOR, "cpu").is_available():
        if is_arm():
            return None, ("the Rust extension is not part of this install (the pure-Python "
                          "wheel has none; --backend c is the compiled kernel on a Pi)")
        import backends.cpu as cpu

        return None, cpu.NOT_BUILT
    try:
        return registry.compile(net, name), None
    except UserError as exc:           # the c backend: no compiler, or the build failed
        return None, str(exc)


def make_controller(net: Any, backend: str = "auto") -> tuple[Any, str, str | None]:
    """(controller, backend used, note): the first of `backend`'s order that loads, and a note
    naming each one skipped and why (None when the first loaded)."""
    if backend not in BACKEND_CHOICES:
        raise UserError(f"unknown backend {backend!r} (choose from "
                        f"{', '.join(BACKEND_CHOICES)})")
    skipped = []
    for name in fallback_order(backend):
        ctl, why = _try(net, name)
        if ctl is not None:
            note = None if not skipped else "; ".join(skipped) + f"; using the {_label(name)}"
            return ctl, name, note
        skipped.append(f"{name} backend unavailable ({why})")
    raise AssertionError("the reference always loads")  # pragma: no cover


def _label(name: str) -> str:
    return {"reference": "numpy reference", "c": "C kernel (c backend)",
            "cpu": "Rust kernel (cpu backend)"}[name]
