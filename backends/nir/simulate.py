r"""A discrete-time simulator of NIR graphs, written from NIR's own node definitions.

Each node is read as the forward-Euler step of its ODE over one step `dt` (snnir/SPEC.md, NIR
mapping), every edge is an identity with no delay, and a node with several incoming edges sums
them. Nodes run in topological order, so an input of step t reaches the output of step t:

    Input      y = e, or the one-hot input spikes of e (`input_spikes`, metadata encoder_edges)
    Linear     y = W x                 Affine  y = W x + b          Scale  y = s * x
    Threshold  y = [x > threshold]     (Heaviside, strict, as NIR defines it)
    LI         v += dt/tau * ((v_leak - v) + r x);  y = v
    I          v += dt * r x;  y = v
    LIF        v += dt/tau * ((v_leak - v) + r x);  z = [v > v_threshold];  v = v_reset where z;
               y = z
    IF         v += dt * r x;  z = [v > v_threshold];  v = v_reset where z;  y = z
    Output     y = x

Two things NIR 1.0.8 cannot state travel as metadata and are applied here too: an Affine node
with `metadata["neuroblimp_activation"] == "tanh"` is followed by tanh, and the graph's
`output_nonlinearity` (`u_max * tanh(y)` for an SNN, `clip(y, +-u_max)` for an ANN) gives u.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from backends.nir.mapping import input_spikes
from nbcore.errors import UserError
from snnir.protocol import StepController, check_error

#: NIR node types this simulator steps.
SUPPORTED: frozenset[str] = frozenset(
    {"Input", "Output", "Linear", "Affine", "Scale", "Threshold", "LI", "LIF", "I", "IF"})


def _order(graph: Any) -> list[str]:
    """Kahn's topological order of the graph's nodes (a cycle is an error)."""
    indeg = dict.fromkeys(graph.nodes, 0)
    succ: dict[str, list[str]] = {k: [] for k in graph.nodes}
    for a, b in graph.edges:
        succ[a].append(b)
        indeg[b] += 1
    ready = [k for k, d in indeg.items() if d == 0]
    out: list[str] = []
    while ready:
        k = ready.pop(0)
        out.append(k)
        for b in succ[k]:
            indeg[b] -= 1
            if indeg[b] == 0:
                ready.append(b)
    if len(out) != len(indeg):
        raise UserError("the NIR graph has a cycle; this simulator steps feed-forward graphs")
    return out


class NIRSimulator(StepController):
    """Steps one NIR graph over errors e, one step of `dt` seconds each (controller protocol).

    It is a check of the exported graph's meaning, not an executor with a cost model: its
    counters count steps only."""

    backend = "nir"

    def __init__(self, graph: Any, *, dt: float | None = None) -> None:
        meta = dict(getattr(graph, "metadata", None) or {})
        self.graph = graph
        self.dt = float(np.asarray(meta["dt"])) if dt is None else float(dt)
        bad = sorted({type(n).__name__ for n in graph.nodes.values()} - SUPPORTED)
        if bad:
            raise UserError(f"this NIR simulator does not step {', '.join(bad)} nodes")
        self.order = _order(graph)
        self.preds: dict[str, list[str]] = {k: [] for k in graph.nodes}
        for a, b in graph.edges:
            self.preds[b].append(a)
        self.inputs = [k for k in self.order if type(graph.nodes[k]).__name__ == "Input"]
        self.outputs = [k for k in self.order if type(graph.nodes[k]).__name__ == "Output"]
        if len(self.inputs) != 1 or len(self.outputs) != 1:
            raise UserError("expected a NIR graph with one Input and one Output")
        self.edges = np.asarray(meta["encoder_edges"], dtype=np.float64) \
            if "encoder_edges" in meta else None
        size = np.asarray(graph.nodes[self.inputs[0]].input_type["input"]).ravel()
        self.one_hot = int(np.prod(size)) != 1
        if self.one_hot and self.edges is None:
            raise UserError("the graph's input is not e and it has no encoder_edges")
        #: hidden node -> its neurons' snnir indices (split graphs), in node order otherwise
        order = meta.get("neuroblimp_neurons") or {}
        self.hidden = [k for k in self.order if type(graph.nodes[k]).__name__ in ("LIF", "IF")]
        self.neurons = {k: np.asarray(order[k], dtype=int) for k in self.hidden if k in order} \
            if all(k in order for k in self.hidden) else {}
        nl = str(np.asarray(meta.get("output_nonlinearity", "")).astype(str))
        self.u_max = float(np.asarray(meta.get("u_max", np.inf)))
        self.readout = "tanh" if "tanh" in nl else "clip" if "clip" in nl else "identity"
        self.reset()

    def reset(self) -> None:
        self.v: dict[str, np.ndarray] = {}
        for k, n in self.graph.nodes.items():
            if type(n).__name__ in ("LI", "LIF", "I", "IF"):
                self.v[k] = np.zeros(np.asarray(n.r).shape)
        self.reset_counters()

    def _node(self, name: str, n: Any, x: np.ndarray) -> np.ndarray:
        t = type(n).__name__
        if t in ("Output", "Input"):
            return x
        if t == "Linear":
            return np.asarray(n.weight, dtype=np.float64) @ x
        if t == "Affine":
            y = np.asarray(n.weight, dtype=np.float64) @ x + np.asarray(n.bias, dtype=np.float64)
            act = (getattr(n, "metadata", None) or {}).get("neuroblimp_activation")
            return np.tanh(y) if act is not None and str(np.asarray(act).astype(str)) == "tanh" \
                else y
        if t == "Scale":
            return np.asarray(n.scale, dtype=np.float64) * x
        if t == "Threshold":
            return (x > np.asarray(n.threshold, dtype=np.float64)).astype(np.float64)
        r = np.asarray(n.r, dtype=np.float64)
        v = self.v[name]
        if t in ("I", "IF"):
            v = v + self.dt * r * x
        else:
            tau = np.asarray(n.tau, dtype=np.float64)
            v = v + self.dt / tau * ((np.asarray(n.v_leak, dtype=np.float64) - v) + r * x)
        if t in ("LI", "I"):
            self.v[name] = v
            return v
        z = v > np.asarray(n.v_threshold, dtype=np.float64)
        self.v[name] = np.where(z, np.asarray(n.v_reset, dtype=np.float64), v)
        self.spikes[name] = z.copy()
        return z.astype(np.float64)

    def step_input(self, x_in: np.ndarray) -> np.ndarray:
        """One step from the graph's input vector; the Output's vector."""
        vals: dict[str, np.ndarray] = {}
        self.spikes: dict[str, np.ndarray] = {}
        for k in self.order:
            n = self.graph.nodes[k]
            if k == self.inputs[0]:
                x = np.asarray(x_in, dtype=np.float64)
            else:
                x = vals[self.preds[k][0]]
                for p in self.preds[k][1:]:
                    x = x + vals[p]
            vals[k] = self._node(k, n, x)
        parts = [self.spikes[k] for k in self.hidden]
        if self.neurons:
            z = np.zeros(sum(p.shape[0] for p in parts), dtype=bool)
            for k, p in zip(self.hidden, parts):
                z[self.neurons[k]] = p
            self.last_spikes = z
        elif parts:
            self.last_spikes = np.concatenate(parts)
        return vals[self.outputs[0]]

    def step(self, error: float) -> float:
        e = check_error(error)
        self.count({"steps": 1})
        x = input_spikes([e], self.edges, dtype=np.float64)[0] if self.one_hot else np.array([e])
        out = self.step_input(x)
        if out.shape != (1,):
            raise UserError(f"this graph's output has {out.size} values (a spiking core?), not "
                            "a controller's one")
        y = float(out[0])
        if self.readout == "tanh":
            return self.u_max * float(np.tanh(y))
        if self.readout == "clip":
            return float(np.clip(y, -self.u_max, self.u_max))
        return y

