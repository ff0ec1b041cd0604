"""One registry of what a network can become: executors and targets, with their options.

An **executor** runs a network in this process: `compile(net, name)` returns a controller
with the protocol of `snnir.protocol` (reset / step / run / run_record / counters). A
**target** writes an artefact for another toolchain: `write(net, name, path)` returns a
summary dict. Every caller (`neuroblimp infer`, `simulate`, `compile`, `fly`, `teleop`, the
demo, the benchmarks) goes through these two functions, so a name means the same everywhere.

An entry names its function ("module:function", imported only when used, so a Pi without
Lava or torch never imports them) and carries the options bound to that name
(`cpu-fixed` is `backends.cpu:compile` with `mode="fixed"`), the network formats it accepts,
and, for targets, the options a caller may pass (`nir_dt` for `nir`; any other target refuses
it in one line). Plugins add entries with `register()`.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Callable

from nbcore.errors import UserError

EXECUTOR, TARGET = "executor", "target"
FLOAT, FIXED = "snnir", "snnir-fixed"


@dataclass(frozen=True)
class Entry:
    """One executor or target: where its function lives and what it is bound to."""

    name: str                                  # the CLI name: cpu-fixed, lava, nir, ...
    role: str                                  # EXECUTOR or TARGET
    function: str                              # "module:function"
    options: Mapping[str, Any] = field(default_factory=dict)   # bound keyword options
    formats: frozenset[str] = frozenset({FLOAT})               # network formats it takes
    accepts: frozenset[str] = frozenset()      # options a caller may add (targets)
    summary: str = ""                          # one line for --help
    available: str | None = None               # "module:ATTR" that must be true to use it

    def __post_init__(self) -> None:
        if self.role not in (EXECUTOR, TARGET):
            raise ValueError(f"role must be {EXECUTOR!r} or {TARGET!r}, got {self.role!r}")
        if ":" not in self.function:
            raise ValueError(f"function must be 'module:function', got {self.function!r}")
        object.__setattr__(self, "options", MappingProxyType(dict(self.options)))

    @property
    def module(self) -> str:
        return self.function.partition(":")[0]

    def resolve(self) -> Callable[..., Any]:
        """The entry's function, imported now (a one-line error if it is not installed)."""
        module, _, attr = self.function.partition(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except ModuleNotFoundError as exc:
            raise UserError(f"{self.role} {self.name!r} is not available in this install "
                            f"(missing module {exc.name})") from None

    def is_available(self) -> bool:
        """Whether the entry can be used here (its module imports, its extension is built)."""
        try:
            if self.available is not None:
                module, _, attr = self.available.partition(":")
                if not getattr(importlib.import_module(module), attr):
                    return False
            module, _, attr = self.function.partition(":")
            getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError):
            return False
        return True


def _executor(name: str, function: str, summary: str, *, formats: Any = (FLOAT,),
              available: str | None = None, **options: Any) -> Entry:
    return Entry(name, EXECUTOR, function, options, frozenset(formats), summary=summary,
                 available=available)


_CPU_BUILT = "backends.cpu:AVAILABLE"

_ENTRIES = (
    _executor("reference", "snnir.reference:compile", "the numpy oracle of SPEC.md"),
    _executor("reference-fixed", "snnir.fixed:compile", "the fixed-point oracle (SPEC 12)",
              formats=(FLOAT, FIXED)),
    _executor("cpu", "backends.cpu:compile", "Rust kernel, float64 (= reference to 1e-9)",
              available=_CPU_BUILT, mode="f64"),
    _executor("cpu-f32", "backends.cpu:compile", "Rust kernel, float32 neurons and readout",
              available=_CPU_BUILT, mode="f32"),
    _executor("cpu-fixed", "backends.cpu:compile", "Rust kernel, Lava's fixed point (bit-exact)",
              formats=(FLOAT, FIXED), available=_CPU_BUILT, mode="fixed"),
    _executor("c", "backends.c.runtime:compile", "C99 kernel via ctypes, float64 (built at "
              "first use with the system compiler)", variant="f64"),
    _executor("c-fixed", "backends.c.runtime:compile", "C99 kernel via ctypes, fixed point",
              formats=(FLOAT, FIXED), variant="fixed"),
    _executor("lava", "backends.loihi_stub:compile", "Lava process graph, floating point",
              mode="float"),
    _executor("lava-fixed", "backends.loihi_stub:compile", "Lava process graph, fixed point",
              formats=(FLOAT, FIXED), mode="fixed"),
    _executor("torch", "backends.torch:compile", "batched PyTorch, float64"),
    Entry("lava", TARGET, "backends.loihi_stub.export:write_target",
          formats=frozenset({FLOAT, FIXED}), accepts=frozenset({"plant"}),
          summary="a lava-nc 0.10 process graph description and its resource report"),
    Entry("nir", TARGET, "backends.nir:write_target",
          accepts=frozenset({"nir_dt", "nir_r", "decay_one", "normalize_thresholds", "core",
                             "with_encoder", "ann_affine_metadata"}),
          summary="a NIR graph (HDF5) that snnTorch, Norse and nirtorch run"),
    Entry("c", TARGET, "backends.c:write_target", formats=frozenset({FLOAT, FIXED}),
          summary="a freestanding C99 kernel with a driver"),
)

_REGISTRY: dict[tuple[str, str], Entry] = {(e.role, e.name): e for e in _ENTRIES}


def register(entry: Entry) -> None:
    """Add (or replace) an executor or target, e.g. a plugin's backend."""
    _REGISTRY[(entry.role, entry.name)] = entry


def entries(role: str | None = None) -> list[Entry]:
    """Every entry (of one role), in registration order."""
    return [e for e in _REGISTRY.values() if role is None or e.role == role]


def names(role: str) -> list[str]:
    return [e.name for e in entries(role)]


def get(role: str, name: str) -> Entry:
    """The entry called `name`; a one-line error listing the choices otherwise."""
    entry = _REGISTRY.get((role, name))
    if entry is None:
        raise UserError(f"unknown {role} {name!r} (choose from {', '.join(names(role))})")
    return entry


def network_format(net: Any) -> str:
    """"snnir" for a float network, "snnir-fixed" for a quantized one."""
    return str(getattr(net, "FORMAT", FLOAT))


def _check_format(entry: Entry, net: Any) -> None:
    fmt = network_format(net)
    if fmt not in entry.formats:
        takes = [e.name for e in entries(entry.role) if fmt in e.formats]
        raise UserError(f"a {'quantized (snnir-fixed)' if fmt == FIXED else fmt} network "
                        f"runs only on {', '.join(takes)}; got {entry.role} {entry.name}")


def compile(net: Any, name: str, **options: Any) -> Any:  # noqa: A001 - the entry point
    """The controller of `net` on executor `name`, with the entry's bound options (a caller's
    `options` are added to them)."""
    entry = get(EXECUTOR, name)
    _check_format(entry, net)
    return entry.resolve()(net, **{**entry.options, **options})


def write(net: Any, name: str, out_path: Any, **options: Any) -> dict[str, Any]:
    """Write `net` for target `name` to `out_path`; `options` must be ones the target accepts
    (None values count as not given)."""
    entry = get(TARGET, name)
    _check_format(entry, net)
    given = {k: v for k, v in options.items() if v is not None and v is not False}
    refused = sorted(set(given) - entry.accepts)
    if refused:
        flags = ", ".join("--" + k.replace("_", "-") for k in refused)
        raise UserError(f"{flags}: not an option of target {name!r}")
    return entry.resolve()(net, out_path, **{**entry.options, **given}) or {}
