"""Genome <-> IR: the evolvable vectors, their layouts and their search domains.

A `Layout` is the one contract between evolution, every population evaluator (numpy, Rust,
torch) and the IR: the fields of a genome in order, with their search domains, and what the
genome decodes into (the kind, the encoder edges, the hidden sizes, u_max and dt). The Rust
evaluator receives its offsets and sizes (`Layout.native()`) instead of deriving its own.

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

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from snnir import network as net_mod
from snnir import nodes
from snnir.errors import IRError
from snnir.paper import ANN_HIDDEN, DT, PAPER_EDGES, SNN_HIDDEN, U_MAX

KINDS = ("snn", "ann", "pid")


@dataclass(frozen=True)
class Field:
    name: str
    shape: tuple[int, ...]
    low: float          # search domain, inclusive
    high: float
    mutation: float     # uniform mutation U(-m, +m), then clamped to [low, high]

    @property
    def size(self) -> int:
        return math.prod(self.shape)        # 1 for a scalar's (); np.prod costs microseconds


@dataclass(frozen=True)
class Layout:
    """The genome of one controller: its fields in order, with domains, and the network it
    decodes into. Build one with `layout(kind, ...)` or `layout_of(net)`."""

    kind: str
    fields: tuple[Field, ...]
    edges: tuple[float, ...] = ()   # SNN: the encoder's edges (N - 1 of them)
    hidden: tuple[int, ...] = ()    # SNN: (H,); ANN: the hidden widths; PID: ()
    u_max: float = U_MAX            # V
    dt: float = DT                  # s, the control step the genome's network runs at

    @property
    def size(self) -> int:
        return sum(f.size for f in self.fields)

    def slices(self) -> dict[str, slice]:
        out, i = {}, 0
        for f in self.fields:
            out[f.name] = slice(i, i + f.size)
            i += f.size
        return out

    def offsets(self) -> dict[str, int]:
        """Where each field starts in the genome."""
        return {name: s.start for name, s in self.slices().items()}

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

    def network(self, genome: Any, *, meta: dict[str, Any] | None = None) -> net_mod.Network:
        """The network `genome` encodes."""
        p = self.unpack(genome)
        if self.kind == "snn":
            return net_mod.snn(p["w_in"], p["theta"], p["tau_v"], p["alpha_v"], p["tau_t"],
                               p["alpha_t"], p["w_out"], edges=self.edges, u_max=self.u_max,
                               dt=self.dt, meta=meta)
        if self.kind == "ann":
            layers = [(p[f"W{i}"], p[f"b{i}"]) for i in range(1, len(self.fields) // 2 + 1)]
            return net_mod.ann(layers, u_max=self.u_max, dt=self.dt, meta=meta)
        return net_mod.pid(float(p["Kp"]), float(p["Ki"]), float(p["Kd"]), u_max=self.u_max,
                           dt=self.dt, meta=meta)

    def native(self) -> dict[str, Any]:
        """What the Rust evaluator receives: kind, genome size, each field's (offset, size),
        the edges, hidden sizes, u_max and dt (a fresh dict from one built once: the
        evaluator asks for it on every call, hundreds of times a run)."""
        return dict(self._native)

    @functools.cached_property
    def _native(self) -> dict[str, Any]:
        return {"kind": self.kind, "size": self.size,
                "fields": {f.name: (s.start, f.size) for f, s in
                           zip(self.fields, self.slices().values())},
                "edges": [float(e) for e in self.edges], "hidden": [int(h) for h in self.hidden],
                "u_max": float(self.u_max), "dt": float(self.dt)}

    def to_dict(self) -> dict[str, Any]:
        """The layout as JSON (what a run records; `layout(**d)` rebuilds it)."""
        return {"kind": self.kind, "edges": list(self.edges), "hidden": list(self.hidden),
                "u_max": self.u_max, "dt": self.dt}


W_DOMAIN = (-5.0, 5.0, 2.5)       # weights and biases
UNIT_DOMAIN = (0.0, 1.0, 0.5)     # decays
THETA_DOMAIN = (0.001, 1.0, 0.5)  # thresholds: > 0 (documented deviation from Table II)
ALPHA_DOMAIN = (0.0, 2.0, 1.0)    # alpha_v, alpha_t


def _snn_fields(n_inputs: int, n_hidden: int) -> tuple[Field, ...]:
    h, n = n_hidden, n_inputs
    return (
        Field("w_in", (h, n), *W_DOMAIN),
        Field("theta", (h,), *THETA_DOMAIN),
        Field("tau_v", (h,), *UNIT_DOMAIN),
        Field("alpha_v", (h,), *ALPHA_DOMAIN),
        Field("tau_t", (h,), *UNIT_DOMAIN),
        Field("alpha_t", (h,), *ALPHA_DOMAIN),
        Field("w_out", (h,), *W_DOMAIN),
    )


def _ann_fields(hidden: tuple[int, ...]) -> tuple[Field, ...]:
    widths = (1, *hidden, 1)
    fs: list[Field] = []
    for i, (n_in, n_out) in enumerate(zip(widths[:-1], widths[1:])):
        fs.append(Field(f"W{i + 1}", (n_out, n_in), *W_DOMAIN))
        fs.append(Field(f"b{i + 1}", (n_out,), *W_DOMAIN))
    return tuple(fs)


PID_FIELDS = (
    Field("Kp", (), 0.0, 10.0, 2.5),
    Field("Ki", (), 0.0, 2.0, 0.5),
    Field("Kd", (), 0.0, 20.0, 5.0),
)


def layout(kind: str, *, edges: Any = None, hidden: Any = None, u_max: float = U_MAX,
           dt: float = DT) -> Layout:
    """The layout for a kind; defaults are the paper's (`snnir.paper`):
    `layout("snn", hidden=8, edges=(-0.8, -0.4, 0, 0.4, 0.8))`, `layout("ann", hidden=(4,))`.

    `hidden` is H for an SNN (an int, or a 1-tuple) and the hidden widths for an ANN."""
    if kind == "snn":
        e = tuple(float(x) for x in (PAPER_EDGES if edges is None else edges))
        h = SNN_HIDDEN if hidden is None else _one(hidden)
        nodes.PositionEncoder(e)   # strictly increasing, finite: the IR's own check
        if h < 1:
            raise IRError(f"an SNN needs at least one hidden neuron, got {h}", "hidden")
        return Layout("snn", _snn_fields(len(e) + 1, h), e, (h,), float(u_max), float(dt))
    if edges is not None:
        raise IRError(f"a {kind} genome has no encoder edges", "edges")
    if kind == "ann":
        widths = ANN_HIDDEN if hidden is None else tuple(int(w) for w in hidden)
        if not widths or min(widths) < 1:
            raise IRError(f"an ANN needs hidden widths >= 1, got {hidden!r}", "hidden")
        return Layout("ann", _ann_fields(widths), (), widths, float(u_max), float(dt))
    if kind == "pid":
        if hidden not in (None, (), []):
            raise IRError("a PID has no hidden layer", "hidden")
        return Layout("pid", PID_FIELDS, (), (), float(u_max), float(dt))
    raise IRError(f"unknown kind {kind!r} (expected snn, ann or pid)", "$.kind")


def _one(hidden: Any) -> int:
    if isinstance(hidden, (tuple, list)):
        if len(hidden) != 1:
            raise IRError(f"an SNN has one hidden layer, got sizes {list(hidden)}", "hidden")
        hidden = hidden[0]
    return int(hidden)


def layout_of(net: net_mod.Network) -> Layout:
    """The layout whose genomes decode into networks shaped like `net`."""
    if net.kind == "snn":
        enc, lif = net.node(nodes.PositionEncoder), net.node(nodes.LIF)
        return layout("snn", edges=enc.edges, hidden=lif.n_out, u_max=net.u_max, dt=net.dt)
    if net.kind == "ann":
        return layout("ann", hidden=tuple(n.n_out for n in net.nodes[:-1]), u_max=net.u_max,
                      dt=net.dt)
    return layout("pid", u_max=net.u_max, dt=net.dt)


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


def from_genome(kind: str, genome: Any, *, dt: float = DT, u_max: float = U_MAX,
                edges: Any = None, hidden: Any = None,
                meta: dict[str, Any] | None = None) -> net_mod.Network:
    """The network a genome encodes: `layout(kind, ...).network(genome)`. `hidden`: H for an
    SNN, the hidden widths for an ANN."""
    return layout(kind, edges=edges, hidden=hidden, u_max=u_max, dt=dt).network(genome,
                                                                                meta=meta)


def to_genome(net: net_mod.Network) -> np.ndarray:
    """The genome of a network (inverse of `from_genome`), in its layout's field order."""
    values: dict[str, Any]
    if net.kind == "snn":
        _, lif, tr, out = net.nodes
        values = {"w_in": lif.weights, "theta": lif.theta, "tau_v": lif.tau_v,
                  "alpha_v": lif.alpha_v, "tau_t": tr.tau_t, "alpha_t": tr.alpha_t,
                  "w_out": out.weights}
    elif net.kind == "ann":
        values = {}
        for i, layer in enumerate(net.nodes, start=1):
            values[f"W{i}"], values[f"b{i}"] = layer.weights, layer.bias
    else:
        (p,) = net.nodes
        values = {"Kp": p.kp, "Ki": p.ki, "Kd": p.kd}
    return np.concatenate([np.ravel(values[f.name]) for f in layout_of(net).fields]
                          ).astype(np.float64)


def random_genomes(lay: Layout, n: int, rng: np.random.Generator) -> np.ndarray:
    """`n` genomes drawn uniformly from the search domain."""
    return rng.uniform(lay.low, lay.high, size=(n, lay.size))
