"""Genome <-> IR: the evolvable vectors, their layouts and their search domains.

The layouts are the contract between `evolve/`, the Rust evaluator and the IR:

- SNN (N inputs, H hidden; paper 10-5-1: 80 numbers): `w_in` (H x N, row-major: hidden i,
  input j), `theta` (H), `tau_v` (H), `alpha_v` (H), `tau_t` (H), `alpha_t` (H), `w_out` (H).
- ANN (1-3-2-1: 17 numbers): `W1` (3x1), `b1` (3), `W2` (2x3), `b2` (2), `W3` (1x2), `b3` (1),
  each matrix row-major (output i, input j).
- PID (3 numbers): `Kp`, `Ki`, `Kd`.

Search domains and uniform mutation half-widths sit beside each field: the paper's Table II
for SNN and ANN, theta clamped to [0.001, 1] (0 is not a valid threshold), and our own PID
domains. Validity (snnir.network) is wider than the domains: a hand-made network may leave them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from snnir import network as net_mod
from snnir import nodes as N
from snnir.errors import IRError


@dataclass(frozen=True)
class Field:
    name: str
    shape: tuple[int, ...]
    low: float          # search domain, inclusive
    high: float
    mutation: float     # uniform mutation U(-m, +m), then clamped to [low, high]

    @property
    def size(self) -> int:
        return int(np.prod(self.shape)) if self.shape else 1


@dataclass(frozen=True)
class Layout:
    """The genome of one controller kind: fields in order, with domains."""

    kind: str
    fields: tuple[Field, ...]

    @property
    def size(self) -> int:
        return sum(f.size for f in self.fields)

    def slices(self) -> dict[str, slice]:
        out, i = {}, 0
        for f in self.fields:
            out[f.name] = slice(i, i + f.size)
            i += f.size
        return out

    def _per_gene(self, attr: str) -> np.ndarray:
        return np.concatenate([np.full(f.size, getattr(f, attr), dtype=np.float64)
                               for f in self.fields])

    @property
    def low(self) -> np.ndarray:
        """Lower bound of the search domain, one value per gene."""
        return self._per_gene("low")

    @property
    def high(self) -> np.ndarray:
        return self._per_gene("high")

    @property
    def mutation(self) -> np.ndarray:
        """Half-width of the uniform mutation, one value per gene."""
        return self._per_gene("mutation")

    def unpack(self, genome: Any) -> dict[str, np.ndarray]:
        g = as_genome(genome, self.size, self.kind)
        return {f.name: g[s].reshape(f.shape) for f, s in zip(self.fields, self.slices().values())}


W_DOMAIN = (-5.0, 5.0, 2.5)       # weights and biases
UNIT_DOMAIN = (0.0, 1.0, 0.5)     # decays
THETA_DOMAIN = (0.001, 1.0, 0.5)  # thresholds: > 0 (documented deviation from Table II)
ALPHA_DOMAIN = (0.0, 2.0, 1.0)    # alpha_v, alpha_t


def snn_layout(n_inputs: int = 10, n_hidden: int = 5) -> Layout:
    h, n = n_hidden, n_inputs
    return Layout("snn", (
        Field("w_in", (h, n), *W_DOMAIN),
        Field("theta", (h,), *THETA_DOMAIN),
        Field("tau_v", (h,), *UNIT_DOMAIN),
        Field("alpha_v", (h,), *ALPHA_DOMAIN),
        Field("tau_t", (h,), *UNIT_DOMAIN),
        Field("alpha_t", (h,), *ALPHA_DOMAIN),
        Field("w_out", (h,), *W_DOMAIN),
    ))


def ann_layout(hidden: tuple[int, ...] = (3, 2)) -> Layout:
    widths = (1, *hidden, 1)
    fs: list[Field] = []
    for i, (n_in, n_out) in enumerate(zip(widths[:-1], widths[1:])):
        fs.append(Field(f"W{i + 1}", (n_out, n_in), *W_DOMAIN))
        fs.append(Field(f"b{i + 1}", (n_out,), *W_DOMAIN))
    return Layout("ann", tuple(fs))


def pid_layout() -> Layout:
    return Layout("pid", (
        Field("Kp", (), 0.0, 10.0, 2.5),
        Field("Ki", (), 0.0, 2.0, 0.5),
        Field("Kd", (), 0.0, 20.0, 5.0),
    ))


def layout(kind: str, **sizes: Any) -> Layout:
    """The layout for a kind: `layout("snn", n_inputs=10, n_hidden=5)`."""
    if kind == "snn":
        return snn_layout(**sizes)
    if kind == "ann":
        return ann_layout(**sizes)
    if kind == "pid":
        return pid_layout()
    raise IRError(f"unknown kind {kind!r} (expected snn, ann or pid)", "$.kind")


def layout_of(net: net_mod.Network) -> Layout:
    if net.kind == "snn":
        lif = net.node(N.LIF)
        return snn_layout(lif.n_in, lif.n_out)
    if net.kind == "ann":
        return ann_layout(tuple(n.n_out for n in net.nodes[:-1]))
    return pid_layout()


def as_genome(genome: Any, size: int, kind: str) -> np.ndarray:
    try:
        g = np.asarray(genome, dtype=np.float64)
    except (TypeError, ValueError):
        raise IRError(f"a {kind} genome must be numbers", "genome") from None
    if g.ndim != 1 or g.shape[0] != size:
        raise IRError(f"a {kind} genome has {size} numbers, got shape {g.shape}", "genome")
    bad = np.flatnonzero(~np.isfinite(g))
    if bad.size:
        raise IRError(f"gene {bad[0]} is not finite ({g[bad[0]]!r})", f"genome[{bad[0]}]")
    return g


def from_genome(kind: str, genome: Any, *, dt: float = 0.2, u_max: float = 3.3,
                edges: Any = N.PAPER_EDGES, hidden: Any = None,
                meta: dict[str, Any] | None = None) -> net_mod.Network:
    """The network a genome encodes. `hidden`: H for an SNN, the hidden widths for an ANN."""
    if kind == "snn":
        n_in = len(edges) + 1
        lay = snn_layout(n_in, int(hidden) if hidden is not None else 5)
        p = lay.unpack(genome)
        return net_mod.snn(p["w_in"], p["theta"], p["tau_v"], p["alpha_v"], p["tau_t"],
                           p["alpha_t"], p["w_out"], edges=edges, u_max=u_max, dt=dt, meta=meta)
    if kind == "ann":
        lay = ann_layout(tuple(hidden) if hidden is not None else (3, 2))
        p = lay.unpack(genome)
        n_layers = len(lay.fields) // 2
        return net_mod.ann([(p[f"W{i}"], p[f"b{i}"]) for i in range(1, n_layers + 1)],
                           u_max=u_max, dt=dt, meta=meta)
    if kind == "pid":
        p = pid_layout().unpack(genome)
        return net_mod.pid(float(p["Kp"]), float(p["Ki"]), float(p["Kd"]), u_max=u_max, dt=dt,
                           meta=meta)
    raise IRError(f"unknown kind {kind!r} (expected snn, ann or pid)", "kind")


def to_genome(net: net_mod.Network) -> np.ndarray:
    """The genome of a network (inverse of `from_genome`)."""
    if net.kind == "snn":
        _, lif, tr, out = net.nodes
        parts = [lif.weights, lif.theta, lif.tau_v, lif.alpha_v, tr.tau_t, tr.alpha_t,
                 out.weights]
    elif net.kind == "ann":
        parts = [p for layer in net.nodes for p in (layer.weights, layer.bias)]
    else:
        (p,) = net.nodes
        parts = [np.array([p.kp, p.ki, p.kd])]
    return np.concatenate([np.ravel(a) for a in parts]).astype(np.float64)


def random_genomes(lay: Layout, n: int, rng: np.random.Generator) -> np.ndarray:
    """`n` genomes drawn uniformly from the search domain."""
    return rng.uniform(lay.low, lay.high, size=(n, lay.size))
