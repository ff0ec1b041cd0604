"""Population evaluators that evolution can use: a registry of engines.

An engine evaluates a whole generation in one call, with the signature of the reference
`snnir.episode.evaluate_population`:

    evaluate(kind, genomes[N, P], plant, references[R, T], noise_std, seed) -> rmsae[N]

(the mean RMSAE over the R episodes, SPEC section 5). An engine may also support the
training-only extras `delay` (radar delay, in steps) and `dropout` (a boolean mask [R, T] of
lost readings); `Engine.features` says which, and evolution refuses an option the chosen
engine lacks in one line.

To add an engine, add one line to `ENGINES` (or call `register_engine` at run time):

    ENGINES["torch"] = EngineSpec("backends.torch:evaluate_population",
                                  frozenset({"delay", "dropout"}))

The target is imported only when the engine is chosen, so a missing optional dependency is a
one-line error naming the engine. `"auto"` is the Rust engine when its extension is built, and
otherwise numpy.

Extras, as the numpy engine implements them (an engine that supports them must match):

    m_k = h_{k-delay} + n_k             (h_j = 0 for j < 0)
    m_k = m_{k-1}  where dropout[r, k]  (the last reading is held; never at k = 0)
    e_k = h_ref[k] - m_k
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from nbcore.errors import UserError

Evaluate = Callable[..., np.ndarray]


@dataclass(frozen=True)
class EngineSpec:
    """Where an engine lives ("module:function", or the function itself) and which extras
    it supports."""

    target: str | Callable[..., np.ndarray]
    features: frozenset[str] = frozenset()
    available: str | None = None   # "module:ATTR" that must be true (e.g. an extension built)


ENGINES: dict[str, EngineSpec] = {
    "rust": EngineSpec("backends.cpu:evaluate_population", available="backends.cpu:AVAILABLE"),
    "numpy": EngineSpec("evolve.engines:numpy_evaluate", frozenset({"delay", "dropout"})),
    "torch": EngineSpec("backends.torch:evaluate_population", frozenset({"delay", "dropout"})),
}


@dataclass(frozen=True)
class Engine:
    name: str
    evaluate: Evaluate
    features: frozenset[str]

    def __call__(self, kind: str, genomes: np.ndarray, plant: Any, references: np.ndarray,
                 noise_std: float, seed: int, *, delay: int = 0,
                 dropout: np.ndarray | None = None, **net_opts: Any) -> np.ndarray:
        extras: dict[str, Any] = dict(net_opts)
        if delay:
            extras["delay"] = int(delay)
        if dropout is not None and dropout.any():
            extras["dropout"] = dropout
        out = self.evaluate(kind, genomes, plant, references, noise_std, seed, **extras)
        out = np.asarray(out, dtype=np.float64).reshape(-1)
        if out.shape[0] != len(genomes):
            raise RuntimeError(f"engine {self.name} returned {out.shape[0]} fitnesses for "
                               f"{len(genomes)} genomes")
        return out


def register_engine(name: str, spec: EngineSpec | str | Callable[..., np.ndarray],
                    features: tuple[str, ...] = ()) -> None:
    """Add (or replace) an engine: `register_engine("torch", "backends.torch:evaluate")`.

    A function registered directly is not importable on dask workers; give its
    "module:function" for a cluster."""
    from evolve import ga

    ENGINES[name] = spec if isinstance(spec, EngineSpec) else EngineSpec(spec,
                                                                         frozenset(features))
    ga.clear_cache()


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


def resolve_name(name: str) -> str:
    """The concrete engine name `name` stands for ("auto": rust if built, else numpy)."""
    if name == "auto":
        return "rust" if is_available("rust") else "numpy"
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


# ----------------------------------------------------------------------- numpy engine


def numpy_evaluate(kind: str, genomes: Any, plant: Any, references: Any, noise_std: float,
                   seed: int, *, delay: int = 0, dropout: np.ndarray | None = None,
                   per_episode: bool = False, **net_opts: Any) -> np.ndarray:
    """The numpy reference evaluator, plus the training extras (radar delay, dropouts)."""
    from snnir.episode import evaluate_population

    if not delay and dropout is None:
        return evaluate_population(kind, genomes, plant, references, noise_std, seed,
                                   per_episode=per_episode, **net_opts)
    from snnir.episode import as_references
    from snnir.genome import from_genome
    from snnir.noise import episode_noise
    from snnir.reference import Batch

    g = np.atleast_2d(np.asarray(genomes, dtype=np.float64))
    refs = as_references(references)
    n_ep, n_steps = refs.shape
    if dropout is not None and dropout.shape != refs.shape:
        raise ValueError(f"dropout mask shape {dropout.shape} != references {refs.shape}")
    noise = episode_noise(seed, n_ep, n_steps, noise_std)
    batch = Batch([from_genome(kind, row, dt=plant.dt, **net_opts) for row in g])
    b = batch.size
    rmsae = np.empty((b, n_ep))
    for r in range(n_ep):
        batch.reset()
        hist = np.zeros((n_steps + 2, b))   # hist[k] = h_k; hist[T + 1] stays 0 (h_{<0})
        h_prev = np.zeros(b)
        u_prev = np.zeros(b)
        sq = np.zeros(b)
        m = np.zeros(b)
        for k in range(n_steps):
            h = hist[k]
            if not (dropout is not None and k > 0 and dropout[r, k]):
                m = hist[k - delay if k >= delay else n_steps + 1] + noise[r, k]
            u = batch.step(refs[r, k] - m)
            d = refs[r, k] - h
            sq = sq + d * d
            hist[k + 1] = plant.step(h, h_prev, u, u_prev)
            h_prev = h
            u_prev = u
        rmsae[:, r] = np.sqrt(sq / n_steps)
    return rmsae if per_episode else rmsae.mean(axis=1)
