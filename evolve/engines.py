"""Population evaluators that evolution can use: a registry of engines.

An engine evaluates a whole generation in one call, with the signature of the reference
`snnir.episode.evaluate_population`:

    evaluate(layout, genomes[N, P], scenario) -> rmsae[N]

(the mean RMSAE over the scenario's R episodes, SPEC section 5; +inf for a genome whose
episode diverged). A scenario may use the training extras `delay` and `dropout`, the flight
model (`flight`, SPEC section 5b) and the effort term (`effort`);
`Engine.features` says which an engine supports, and evolution refuses an option the chosen
engine lacks in one line.

To add an engine, add one line to `ENGINES` (or call `register_engine` at run time):

    ENGINES["torch"] = EngineSpec("backends.torch:evaluate_population",
                                  frozenset({"delay", "dropout"}))

The target is imported only when the engine is chosen, so a missing optional dependency is a
one-line error naming the engine. `"auto"` is the Rust engine when its extension is built, and
otherwise numpy.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from nbcore.errors import UserError

if TYPE_CHECKING:
    from snnir.episode import Scenario
    from snnir.genome import Layout

Evaluate = Callable[..., np.ndarray]


@dataclass(frozen=True)
class EngineSpec:
    """Where an engine lives ("module:function", or the function itself) and which extras
    it supports."""

    target: str | Callable[..., np.ndarray]
    features: frozenset[str] = frozenset()
    available: str | None = None   # "module:ATTR" that must be true (e.g. an extension built)


ENGINES: dict[str, EngineSpec] = {
    "rust": EngineSpec("backends.cpu:evaluate_population",
                       frozenset({"delay", "dropout", "flight", "effort"}),
                       available="backends.cpu:AVAILABLE"),
    # float32 controllers for search (`--precision f32`; SPEC's episodes only)
    "rust-f32": EngineSpec("backends.cpu:evaluate_population_f32",
                           frozenset({"delay", "dropout", "effort"}),
                           available="backends.cpu:AVAILABLE"),
    "numpy": EngineSpec("snnir.episode:evaluate_population",
                        frozenset({"delay", "dropout", "flight", "effort"})),
    "torch": EngineSpec("backends.torch:evaluate_population", frozenset({"delay", "dropout"})),
}


_REVISION = 0


@dataclass(frozen=True)
class Engine:
    name: str
    evaluate: Evaluate
    features: frozenset[str]

    def __call__(self, layout: Layout, genomes: np.ndarray, scenario: Scenario) -> np.ndarray:
        """Mean RMSAE of each genome over the scenario's episodes (NaN counts as +inf)."""
        missing = scenario.extras - self.features
        if missing:
            raise UserError(f"engine {self.name} does not support "
                            f"{', '.join(sorted(missing))}; use --engine numpy")
        out = self.evaluate(layout, genomes, scenario)
        out = np.asarray(out, dtype=np.float64).reshape(-1)
        if out.shape[0] != len(genomes):
            raise RuntimeError(f"engine {self.name} returned {out.shape[0]} fitnesses for "
                               f"{len(genomes)} genomes")
        return np.where(np.isnan(out), np.inf, out)


def register_engine(name: str, spec: EngineSpec | str | Callable[..., np.ndarray],
                    features: tuple[str, ...] = ()) -> None:
    """Add (or replace) an engine: `register_engine("torch", "backends.torch:evaluate")`.

    A function registered directly is not importable on dask workers; give its
    "module:function" for a cluster."""
    global _REVISION
    ENGINES[name] = spec if isinstance(spec, EngineSpec) else EngineSpec(spec,
                                                                         frozenset(features))
    _REVISION += 1


def revision() -> int:
    """Incremented by every `register_engine`: caches of resolved engines key on it."""
    return _REVISION


def _resolve(spec: Any) -> Any:
    if callable(spec):
        return spec
    module, _, attr = spec.partition(":")
    return getattr(importlib.import_module(module), attr)


def is_available(name: str) -> bool:
    spec = ENGINES.get(name)
    if spec is None:
        return False
    try:
        if spec.available is not None and not _resolve(spec.available):
            return False
        _resolve(spec.target)
    except (ImportError, AttributeError):
        return False
    return True


def resolve_name(name: str, needs: frozenset[str] = frozenset()) -> str:
    """The concrete engine name `name` stands for ("auto": rust if built and it has the
    features in `needs`, else numpy)."""
    if name == "auto":
        ok = is_available("rust") and needs <= ENGINES["rust"].features
        return "rust" if ok else "numpy"
    if name not in ENGINES:
        raise UserError(f"unknown engine {name!r} (expected auto, {', '.join(ENGINES)})")
    return name


def get_engine(name: str) -> Engine:
    """The engine called `name` (or "auto"), imported now; one-line error if unavailable."""
    name = resolve_name(name)
    if not is_available(name):
        raise UserError(f"engine {name!r} is not available here (its module is not built or "
                        "not installed); try --engine numpy")
    spec = ENGINES[name]
    return Engine(name, _resolve(spec.target), spec.features)
