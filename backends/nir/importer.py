"""NIR -> snnir: `ir from-nir` (snnir/SPEC.md, section 11).

An SNN imports from

    Input(N) -> Linear|Affine(bias 0) -> LIF|IF -> [Scale] -> LI|I -> Linear|Affine(bias 0)
             -> Output

(or the version-1 encoder `Input(1) -> Linear ones -> Threshold -> one-hot Affine` in place of
`Input(N)`, or several such branches from the Input joined by a 1x1 identity Linear before the
Output, as `--nir-decay-one split` writes). The encoder's edges come from the Threshold bank,
the graph's `metadata["encoder_edges"]`, or the caller (`ir from-nir --edges`). Every other
graph is refused in one line naming the first node that does not fit; nothing is clipped or
inserted. Each node is read as its Euler step of the graph's dt: decay `1 - dt/tau` (1 for IF
and I), input gain `dt r / tau` (`dt r`), which become `tau_v`, `alpha_v` (`tau_t`, `alpha_t`
times the Scale) with W_in and w_out the Linear weights; `theta = nextafter(v_threshold, +inf)`
(NIR's `>` as snnir's `>=` for float64 v).

A graph neuroblimp wrote carries the exact network (`neuroblimp_ir`) and its export options
(`neuroblimp_export`): when exporting that network with those options gives the graph's
parameters bit for bit, it is the result (the round trip is exact); otherwise (a graph edited
in a NIR tool) the values derived from the NIR parameters are.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from backends.nir.mapping import (
    FORMAT,
    FORMAT_KEY,
    VERSION,
    VERSION_KEY,
    ExportOptions,
    as_str,
    onehot_code,
    tau_to_decay,
)
from nbcore.errors import UserError
from nbcore.fileio import loads_json
from snnir.network import Network, ann, snn

#: tau within this relative distance below dt is tau = dt rounded to float32 (decay 0).
F32_EPS = 2.0**-23
#: NIR array parameters compared by the exact-metadata check.
PARAMS = ("weight", "bias", "tau", "r", "v_leak", "v_threshold", "v_reset", "scale",
          "threshold")


def import_(graph: Any, *, dt: float | None = None, u_max: float | None = None,
            edges: Any = None) -> Network:
    """The snnir network of a NIR graph (dt, u_max, edges from its metadata unless given)."""
    meta = dict(getattr(graph, "metadata", None) or {})
    version = _version(meta)
    graph_dt = _meta_float(meta, "dt", dt)
    u_max = _meta_float(meta, "u_max", u_max if u_max is not None else 3.3)
    net_meta: dict[str, Any] = loads_json(as_str(meta["snnir_meta"]),
                                          source="the NIR metadata snnir_meta") \
        if "snnir_meta" in meta else {}
    kind = as_str(meta["kind"]) if "kind" in meta else "snn"
    if kind == "ann":
        return import_ann(graph, graph_dt, u_max, net_meta)
    if kind != "snn":
        raise UserError(f"unknown kind {kind!r} in the NIR graph metadata (expected snn or ann)")
    if version == 1:
        from backends.nir.legacy import import_snn_v1

        return import_snn_v1(graph, graph_dt, u_max, net_meta)
    rec = meta.get("neuroblimp_export")
    control_dt = float(np.asarray(rec["control_dt"])) if isinstance(rec, dict) else graph_dt
    derived = _Parser(graph, graph_dt).network(meta, edges, u_max, control_dt, net_meta)
    exact = _exact(graph, meta, derived, rec)
    return exact if exact is not None else derived


def _version(meta: dict[str, Any]) -> int | None:
    if FORMAT_KEY not in meta:
        return None
    if as_str(meta[FORMAT_KEY]) != FORMAT:
        return None
    v = int(np.asarray(meta.get(VERSION_KEY, 1)))
    if v not in (1, VERSION):
        raise UserError(f"this NIR graph is neuroblimp_version {v}; this neuroblimp reads "
                        f"versions 1 and {VERSION}")
    return v


def _meta_float(meta: dict[str, Any], key: str, given: float | None) -> float:
    if key in meta:
        v = float(np.asarray(meta[key]))
        if given is not None and key == "dt" and v != given:
            raise UserError(f"the NIR graph says dt = {v!r}, the command line {given!r}")
        return v
    if given is None:
        raise UserError(f"the NIR graph has no '{key}' in its metadata: pass --{key}")
    return float(given)


def _arr(x: Any) -> np.ndarray:
    return np.array(x, dtype=np.float64)


def _exact(graph: Any, meta: dict[str, Any], derived: Network, rec: Any) -> Network | None:
    """The network in the metadata, if exporting it again reproduces this graph bit for bit."""
    ir = meta.get("neuroblimp_ir")
    if not isinstance(ir, dict) or not isinstance(rec, dict):
        return None
    from backends.nir.exporter import build_snn

    try:
        cand = snn(ir["w_in"], ir["theta"], ir["tau_v"], ir["alpha_v"], ir["tau_t"],
                   ir["alpha_t"], ir["w_out"], edges=meta["encoder_edges"],
                   u_max=derived.u_max, dt=derived.dt, meta=derived.meta)
        again = build_snn(cand, ExportOptions.from_record(rec))
    except (KeyError, ValueError, TypeError):
        return None
    return cand if _same(again, graph) else None


def _same(a: Any, b: Any) -> bool:
    if set(a.nodes) != set(b.nodes) or {tuple(e) for e in a.edges} != \
            {tuple(e) for e in b.edges}:
        return False
    for k, na in a.nodes.items():
        nb = b.nodes[k]
        if type(na) is not type(nb):
            return False
        for p in PARAMS:
            if hasattr(na, p) and not np.array_equal(_arr(getattr(na, p)),
                                                     _arr(getattr(nb, p, np.nan))):
                return False
    return True


class _Parser:
    """Walks the graph from its Input; every refusal names the node where it stopped."""

    def __init__(self, graph: Any, dt: float) -> None:
        self.g, self.dt = graph, dt
        self.succ: dict[str, list[str]] = {k: [] for k in graph.nodes}
        for a, b in graph.edges:
            if a not in graph.nodes or b not in graph.nodes:
                raise UserError(f"the NIR graph has an edge {a!r} -> {b!r} to a node it lacks")
            self.succ[a].append(b)
        self.seen: set[str] = set()

    def type(self, name: str) -> str:
        return type(self.g.nodes[name]).__name__

    def refuse(self, name: str, why: str) -> UserError:
        return UserError(f"node {name!r} ({self.type(name)}) does not fit: {why}")

    def next(self, name: str) -> str:
        nxt = self.succ[name]
        if len(nxt) != 1:
            raise self.refuse(name, f"it has {len(nxt)} outgoing edges where one is expected")
        self.seen.add(nxt[0])
        return nxt[0]

    def param(self, name: str, attr: str, h: int) -> np.ndarray:
        a = _arr(getattr(self.g.nodes[name], attr))
        if a.size == 1:
            return np.full(h, float(a.ravel()[0]))
        if a.shape != (h,):
            raise self.refuse(name, f"{attr} has shape {a.shape}, expected ({h},)")
        return a

    def linear(self, name: str, rows: int | None, what: str) -> np.ndarray:
        t = self.type(name)
        node = self.g.nodes[name]
        if t not in ("Linear", "Affine"):
            raise self.refuse(name, f"expected {what} (Linear, or Affine with bias 0)")
        w = _arr(node.weight)
        if t == "Affine" and np.any(_arr(node.bias) != 0):
            raise self.refuse(name, f"{what} is an Affine with a nonzero bias; snnir has none")
        if w.ndim != 2 or (rows is not None and w.shape[0] != rows):
            raise self.refuse(name, f"{what} has weights of shape {w.shape}")
        return w

    def decay(self, name: str, h: int) -> tuple[np.ndarray, np.ndarray]:
        """(decay, gain) of a LIF/LI/IF/I node of size h (after its checks)."""
        t = self.type(name)
        r = self.param(name, "r", h)
        if not np.all(np.isfinite(r)) or np.any(r < 0):
            raise self.refuse(name, "r must be finite and >= 0")
        if t in ("IF", "I"):
            return np.ones(h), self.dt * r
        tau = self.param(name, "tau", h)
        if np.any(self.param(name, "v_leak", h) != 0):
            raise self.refuse(name, "v_leak != 0; snnir's neurons leak to 0")
        if not np.all(np.isfinite(tau)) or np.any(tau <= 0):
            raise self.refuse(name, "tau must be finite and > 0")
        bad = np.flatnonzero(tau < self.dt * (1.0 - F32_EPS))
        if bad.size:
            raise self.refuse(name, f"tau = {tau[bad[0]]!r} < dt = {self.dt!r}: unstable Euler "
                              "step (decay 1 - dt/tau < 0); write it for a smaller dt")
        decay, gain = tau_to_decay(tau, r, self.dt)
        # tau = dt stored in float32 (snnTorch's beta = 0) may round below dt: that is decay 0
        return np.where(tau < self.dt, 0.0, decay), gain

    def hidden(self, name: str, h: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(theta, decay, gain) of the spiking node."""
        t = self.type(name)
        if t == "CubaLIF":
            raise self.refuse(name, "a current-based LIF has a synaptic current that snnir's "
                              "LIF lacks (not imported)")
        if t not in ("LIF", "IF"):
            raise self.refuse(name, "expected the spiking neurons (LIF or IF)")
        if np.any(self.param(name, "v_reset", h) != 0):
            raise self.refuse(name, "v_reset != 0; snnir resets to 0")
        decay, gain = self.decay(name, h)
        return np.nextafter(self.param(name, "v_threshold", h), np.inf), decay, gain

    def branch(self, start: str, n: int) -> tuple[dict[str, np.ndarray], str]:
        """The snnir arrays of one branch and the node after its readout."""
        w = self.linear(start, None, "the synapses")
        h = w.shape[0]
        if w.shape[1] != n:
            raise self.refuse(start, f"the synapses have {w.shape[1]} inputs; the input has {n}")
        hid = self.next(start)
        theta, tau_v, g_v = self.hidden(hid, h)
        name, scale = self.next(hid), np.ones(h)
        if self.type(name) == "Scale":
            scale = self.param(name, "scale", h)
            name = self.next(name)
        if self.type(name) not in ("LI", "I"):
            raise self.refuse(name, f"after the spiking node {hid!r} snnir needs a trace (LI or "
                              "I) and a Linear readout (a spiking core is not a network)")
        tau_t, g_t = self.decay(name, h)
        ro = self.next(name)
        w_out = self.linear(ro, 1, "the readout")
        return ({"w_in": w, "alpha_v": g_v, "theta": theta, "tau_v": tau_v, "tau_t": tau_t,
                 "alpha_t": g_t * scale, "w_out": w_out[0]}, self.next(ro))

    def encoder(self, name: str) -> tuple[str, np.ndarray]:
        """The version-1 encoder from the Input: (its one-hot node, the edges)."""
        thr = self.next(name)
        if self.type(thr) != "Threshold":
            raise self.refuse(thr, "after the Input's fan-out Linear, the encoder's Threshold "
                              "bank is expected")
        edges = np.nextafter(_arr(self.g.nodes[thr].threshold), np.inf)
        oh = self.next(thr)
        n = edges.shape[0] + 1
        want, bias = onehot_code(n)
        node = self.g.nodes[oh]
        if self.type(oh) != "Affine" or not (np.array_equal(_arr(node.weight), want)
                                             and np.array_equal(_arr(node.bias), bias)):
            raise self.refuse(oh, "the encoder's one-hot Affine (s_j = c_{j-1} - c_j) is "
                              "expected after the Threshold bank")
        fan = _arr(self.g.nodes[name].weight)
        if not np.array_equal(fan, np.ones((n - 1, 1))):
            raise self.refuse(name, "the encoder's fan-out is Linear ones (N-1, 1)")
        return oh, edges

    def network(self, meta: dict[str, Any], edges: Any, u_max: float, dt: float,
                net_meta: dict[str, Any]) -> Network:
        ins = [k for k in self.g.nodes if self.type(k) == "Input"]
        if len(ins) != 1:
            raise UserError(f"expected a NIR graph with one Input node, got {len(ins)}")
        head = ins[0]
        self.seen.add(head)
        first = self.succ[head]
        enc_edges = None
        if len(first) == 1 and self.type(first[0]) in ("Linear", "Affine") and \
                self.succ[first[0]] and self.type(self.succ[first[0]][0]) == "Threshold":
            self.seen.add(first[0])
            head, enc_edges = self.encoder(first[0])
        if not self.succ[head]:
            raise self.refuse(head, "nothing follows it")
        parts, ends = [], set()
        for start in self.succ[head]:
            self.seen.add(start)
            n = enc_edges.shape[0] + 1 if enc_edges is not None else \
                _arr(self.g.nodes[start].weight).shape[-1]
            part, end = self.branch(start, n)
            parts.append(part)
            ends.add(end)
        end = ends.pop()
        if ends:
            raise self.refuse(end, "the branches from the Input end in different nodes")
        if self.type(end) != "Output":
            w = self.linear(end, 1, "the join of the branches")
            if not np.array_equal(w, np.ones((1, 1))):
                raise self.refuse(end, "after the readout the Output is expected")
            end = self.next(end)
            if self.type(end) != "Output":
                raise self.refuse(end, "after the join of the branches the Output is expected")
        if self.succ[end]:
            raise self.refuse(end, "the Output has outgoing edges")
        extra = [k for k in self.g.nodes if k not in self.seen]
        if extra:
            raise self.refuse(extra[0], "it is not on the path from the Input to the Output")
        cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        n_in = cat["w_in"].shape[1]
        if enc_edges is None:
            enc_edges = _edges(meta, edges, n_in)
        try:
            return snn(cat["w_in"], cat["theta"], cat["tau_v"], cat["alpha_v"], cat["tau_t"],
                       cat["alpha_t"], cat["w_out"], edges=enc_edges, u_max=u_max, dt=dt,
                       meta=net_meta)
        except ValueError as exc:  # IRError and NodeValueError name the field
            raise UserError(f"the NIR graph does not give a valid snnir SNN: {exc}") from None


def _edges(meta: dict[str, Any], given: Any, n_in: int) -> np.ndarray:
    have = meta.get("encoder_edges")
    if given is not None:
        edges = _arr(given).ravel()
        if have is not None and not np.array_equal(_arr(have), edges):
            raise UserError("the NIR graph's metadata has other encoder_edges than --edges")
    elif have is not None:
        edges = _arr(have).ravel()
    else:
        raise UserError(f"the NIR graph has no encoder edges in its metadata: pass --edges with "
                        f"{n_in - 1} increasing numbers (the {n_in} inputs' position code)")
    if edges.shape[0] != n_in - 1:
        raise UserError(f"{edges.shape[0]} encoder edges for {n_in} inputs; expected {n_in - 1}")
    return edges


def import_ann(graph: Any, dt: float, u_max: float, meta: dict[str, Any]) -> Network:
    """An ANN graph written with `--ann-affine-metadata` (or by version 1)."""
    p = _Parser(graph, dt)
    name = next((k for k in graph.nodes if p.type(k) == "Input"), None)
    if name is None:
        raise UserError("expected a NIR graph with one Input node, got 0")
    layers: list[tuple[np.ndarray, np.ndarray]] = []
    acts = []
    name = p.next(name)
    while p.type(name) != "Output":
        node = graph.nodes[name]
        act = (getattr(node, "metadata", None) or {}).get("neuroblimp_activation")
        if p.type(name) != "Affine" or act is None:
            raise p.refuse(name, "an ANN imports only from Affine layers with "
                           "neuroblimp_activation (compile --ann-affine-metadata): NIR states "
                           "no tanh")
        layers.append((_arr(node.weight), _arr(node.bias)))
        acts.append(as_str(act))
        name = p.next(name)
    want = ["tanh"] * (len(layers) - 1) + ["clip"]
    if not layers or acts != want:
        raise UserError(f"the ANN's activations are {acts}; expected {want}")
    try:
        return ann(layers, u_max=u_max, dt=dt, meta=meta)
    except ValueError as exc:
        raise UserError(f"the NIR graph does not give a valid snnir ANN: {exc}") from None
