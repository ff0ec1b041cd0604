"""The Lava process graph as plain data: processes, ports, connections, parameters.

The compiler passes (`backends.loihi_stub.passes`) produce a `GraphPlan` without importing
Lava; `backends.loihi_stub.graph` instantiates it as lava-nc 0.10 processes, and
`backends.loihi_stub.export` writes it as JSON (FORMATS.md, "Lava graph description"). The plan
is the one description both read, so the JSON is exactly the graph that runs.

Placement says where a process sits on Loihi 2: `neuro_core` (Dense synapses and LIF
compartments), `embedded_cpu` (the Lakemont x86 cores next to the mesh: the encoder and the
readout, which read and write neuron state every step), `host` (the input buffer and the plant
of the closed loop: they stand for the blimp's radar and motors).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

PLACEMENTS = ("neuro_core", "embedded_cpu", "host")


@dataclass(frozen=True, eq=False)
class Proc:
    """One Lava process: its class, role, placement, shape, ports and parameters."""

    name: str                  # unique in the graph, e.g. "hidden_0"
    lava_type: str             # "LIF", "Dense", "RingBuffer", "PositionEncoder", ...
    role: str                  # input | encoder | synapses | hidden | trace | readout | plant
    placement: str             # one of PLACEMENTS
    shape: tuple[int, ...]     # the process's neuron (or output) shape
    params: dict[str, Any]     # constructor arguments (numpy arrays or numbers)
    ports: dict[str, tuple[int, ...]] = field(default_factory=dict)  # port name -> shape
    # hidden / trace groups: the (network, neuron) of each compartment, in order
    members: tuple[tuple[int, int], ...] = ()


@dataclass(frozen=True)
class Conn:
    """A connection: `OutPort -> InPort` (spikes or values) or `RefPort -> Var` (state reads)."""

    src: str                   # "process.port"
    dst: str                   # "process.port" or "process.var" for a RefPort
    kind: str                  # "spike" | "value" | "ref"


@dataclass(frozen=True, eq=False)
class GraphPlan:
    """The whole graph of B networks side by side (B = 1 for one controller)."""

    mode: str                  # "float" | "fixed"
    n_networks: int
    n_inputs: int              # N, input neurons per network
    n_hidden: int              # H, hidden neurons per network
    procs: tuple[Proc, ...]
    conns: tuple[Conn, ...]
    readout: dict[str, Any]    # readout parameters (weights in SPEC order, u_max, ...)

    def proc(self, name: str) -> Proc:
        for p in self.procs:
            if p.name == name:
                return p
        raise KeyError(name)

    def by_role(self, role: str) -> list[Proc]:
        return [p for p in self.procs if p.role == role]

    @property
    def depth(self) -> dict[str, int]:
        """Lava steps between the encoder's spike and each process's output (one per Dense)."""
        return stage_depths(self)

    @property
    def latency(self) -> int:
        """Pipeline latency in steps: the readout's u at Lava step s answers the error at s - L."""
        return pipeline_latency(self)

    def to_dict(self) -> dict[str, Any]:
        """The JSON description of the graph (FORMATS.md, "Lava graph description")."""
        return {
            "mode": self.mode,
            "networks": self.n_networks,
            "inputs": self.n_inputs,
            "hidden": self.n_hidden,
            "latency": self.latency,
            "processes": [_proc_dict(p, self.depth.get(p.name)) for p in self.procs],
            "connections": [{"src": c.src, "dst": c.dst, "kind": c.kind} for c in self.conns],
        }


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating,)):
        return float(v)
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return v


def _proc_dict(p: Proc, depth: int | None) -> dict[str, Any]:
    d: dict[str, Any] = {"name": p.name, "type": p.lava_type, "role": p.role,
                         "placement": p.placement, "shape": list(p.shape),
                         "ports": {k: list(s) for k, s in p.ports.items()},
                         "params": _jsonable(p.params)}
    if p.members:
        d["members"] = [list(m) for m in p.members]
    if depth is not None:
        d["stage"] = depth
    return d


def stage_depths(plan: GraphPlan) -> dict[str, int]:
    """For every process reachable from the encoder over OutPort -> InPort connections, the
    number of Dense processes on the longest path up to and including it (the encoder is 0).
    A process sees the encoder's spike of Lava step s at step s + depth."""
    edges: dict[str, list[str]] = {}
    for c in plan.conns:
        if c.kind == "ref":
            continue
        edges.setdefault(c.src.split(".")[0], []).append(c.dst.split(".")[0])
    kinds = {p.name: p.lava_type for p in plan.procs}
    enc = [p.name for p in plan.procs if p.role == "encoder"]
    depth: dict[str, int] = {}
    stack = [(e, 0) for e in enc]
    while stack:
        name, d = stack.pop()
        if kinds[name] == "Dense":
            d += 1
        if depth.get(name, -1) >= d:
            continue
        depth[name] = d
        for nxt in edges.get(name, []):
            if plan.proc(nxt).role in ("readout", "plant"):   # host side: not a stage
                continue
            stack.append((nxt, d))
    return depth


def pipeline_latency(plan: GraphPlan) -> int:
    """The readout reads the traces (RefPorts) after the spike phase of the same step, so the
    latency is the deepest stage among the Vars it reads."""
    depth = stage_depths(plan)
    reads = [c.dst.split(".")[0] for c in plan.conns if c.kind == "ref"]
    if not reads:
        raise ValueError("the graph has no readout")
    return max(depth[r] for r in reads)
