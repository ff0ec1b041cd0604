"""snnir <-> NIR graphs: the discrete-time mapping of snnir/SPEC.md, section "NIR mapping".

NIR describes continuous-time primitives; snnir is discrete (one step every `dt`). The mapping
reads every NIR node as its forward-Euler step of length `dt` (`x += dt/tau * (...)`), the
reading that snnTorch and Norse use for NIR graphs. SNN chain (node names as written):

    input          Input (1,)                          the error e
    enc_fanout     Linear ones (N-1, 1)                e copied to N-1 comparators
    enc_threshold  Threshold nextafter(b, -inf)        thermometer c_i = [e >= b_i]
    enc_onehot     Affine (N, N-1), bias e_0           s_j = c_{j-1} - c_j (one-hot position code)
    synapses       Linear alpha_v * W_in (H, N)        the folded synaptic input (SPEC, SNN step)
    lif            LIF tau = dt/(1-tau_v), r = tau/dt, v_leak 0, v_reset 0,
                       v_threshold = nextafter(theta, -inf)   (NIR spikes on `>`, snnir on `>=`)
    trace_gain     Scale alpha_t                       the trace increment per spike
    trace          LI tau = dt/(1-tau_t), r = tau/dt, v_leak 0
    readout        Linear w_out (1, H)                 y = sum_i w_i X_i
    output         Output (1,)                         u = u_max * tanh(y): graph metadata

A decay of exactly 1 (no leak) becomes tau = dt * 2^60, r = 2^60 (finite, so that every NIR
consumer can read it; `1 - dt/tau` rounds to exactly 1.0). The exact snnir values travel in each
node's metadata (`neuroblimp_*` keys), so that an import restores the IR bit for bit; an import
of a graph without them (or whose NIR parameters were edited) derives the values from the NIR
parameters instead. NIR 1.0.8 has no tanh primitive: the ANN's tanh layers are `Affine` nodes
with `metadata["neuroblimp_activation"] = "tanh"`, and a PID is refused.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nbcore.errors import UserError
from snnir.network import Network, ann, snn

#: Graph metadata keys (all under the graph's `metadata`).
FORMAT_KEY = "neuroblimp_format"
FORMAT = "snnir-nir"
VERSION = 1
#: tau / dt for a decay of exactly 1 (no leak): finite, and 1 - 2^-60 rounds to 1.0.
NO_LEAK = float(2.0**60)
#: Relative agreement needed to take a node's exact metadata over its NIR parameters.
SNAP_RTOL = 1e-9

SNN_NODES = ("input", "enc_fanout", "enc_threshold", "enc_onehot", "synapses", "lif",
             "trace_gain", "trace", "readout", "output")


def decay_to_tau(decay: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(tau, r) of a NIR LIF/LI whose Euler step of `dt` decays by `decay` with unit input gain."""
    decay = np.asarray(decay, dtype=np.float64)
    leak = 1.0 - decay
    with np.errstate(divide="ignore"):
        ratio = np.where(leak > 0, 1.0 / np.where(leak > 0, leak, 1.0), NO_LEAK)
    tau = dt * ratio
    r = tau / dt
    return tau, r


def tau_to_decay(tau: np.ndarray, r: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(decay, gain) of the Euler step of `dt`: decay = 1 - dt/tau, gain = dt*r/tau."""
    tau = np.asarray(tau, dtype=np.float64)
    r = np.asarray(r, dtype=np.float64)
    a = np.where(np.isinf(tau), 0.0, dt / np.where(tau == 0, 1.0, tau))
    gain = np.where(np.isinf(tau) & np.isinf(r), 1.0, dt * r / np.where(np.isinf(tau), 1.0, tau))
    return 1.0 - a, gain


# ---------------------------------------------------------------------------- export


def export(net: Network, *, provenance: dict[str, Any] | None = None) -> Any:
    """The NIR graph (`nir.NIRGraph`) of an SNN or ANN; a PID raises `UserError`."""
    import nir  # noqa: F401 - checked by the caller through `require`

    if net.kind == "snn":
        graph = _export_snn(net)
    elif net.kind == "ann":
        graph = _export_ann(net)
    else:
        raise UserError(f"NIR has no primitive for a {net.kind.upper()} controller (NIR exports "
                        "SNN and ANN networks; see snnir/SPEC.md, NIR mapping)")
    meta = _graph_meta(net)
    if provenance:
        meta["provenance"] = {k: str(v) for k, v in provenance.items() if v is not None}
    graph.metadata = meta
    return graph


def _graph_meta(net: Network) -> dict[str, Any]:
    meta: dict[str, Any] = {
        FORMAT_KEY: FORMAT, "neuroblimp_version": VERSION, "kind": net.kind, "dt": float(net.dt),
        "u_max": float(net.u_max),
        "mapping": "forward Euler of step dt; snnir/SPEC.md, section NIR mapping",
    }
    if net.kind == "snn":
        meta["output_nonlinearity"] = "u = u_max * tanh(y)"
    else:
        meta["output_nonlinearity"] = "u = clip(y, -u_max, u_max)"
    if net.meta:
        import json

        meta["snnir_meta"] = json.dumps(net.meta, allow_nan=False)
    return meta


def _export_snn(net: Network) -> Any:
    import nir

    enc, lif, tr, out = net.nodes
    dt = float(net.dt)
    b = enc.edges
    n = b.shape[0] + 1
    h = lif.n_out
    onehot = np.zeros((n, n - 1))
    bias = np.zeros(n)
    bias[0] = 1.0
    for j in range(n):
        if j >= 1:
            onehot[j, j - 1] = 1.0
        if j <= n - 2:
            onehot[j, j] = -1.0
    tau_v, r_v = decay_to_tau(lif.tau_v, dt)
    tau_t, r_t = decay_to_tau(tr.tau_t, dt)
    zeros = np.zeros(h)
    nodes = {
        "input": nir.Input(input_type={"input": np.array([1])}),
        "enc_fanout": nir.Linear(weight=np.ones((n - 1, 1))),
        "enc_threshold": nir.Threshold(
            threshold=np.nextafter(b, -np.inf),
            metadata={"neuroblimp_edges": b.copy(),
                      "neuroblimp_role": "position encoder: c_i = [e >= edge_i]"}),
        "enc_onehot": nir.Affine(weight=onehot, bias=bias,
                                 metadata={"neuroblimp_role": "one-hot position code"}),
        "synapses": nir.Linear(weight=lif.alpha_v[:, None] * lif.weights),
        "lif": nir.LIF(tau=tau_v, r=r_v, v_leak=zeros.copy(),
                       v_threshold=np.nextafter(lif.theta, -np.inf), v_reset=zeros.copy(),
                       metadata={"neuroblimp_weights": lif.weights.copy(),
                                 "neuroblimp_theta": lif.theta.copy(),
                                 "neuroblimp_tau_v": lif.tau_v.copy(),
                                 "neuroblimp_alpha_v": lif.alpha_v.copy()}),
        "trace_gain": nir.Scale(scale=tr.alpha_t.copy()),
        "trace": nir.LI(tau=tau_t, r=r_t, v_leak=zeros.copy(),
                        metadata={"neuroblimp_tau_t": tr.tau_t.copy()}),
        "readout": nir.Linear(weight=out.weights[None, :].copy()),
        "output": nir.Output(output_type={"output": np.array([1])}),
    }
    edges = list(zip(SNN_NODES[:-1], SNN_NODES[1:]))
    return nir.NIRGraph(nodes=nodes, edges=edges)


def _export_ann(net: Network) -> Any:
    import nir

    nodes: dict[str, Any] = {"input": nir.Input(input_type={"input": np.array([1])})}
    names = ["input"]
    for i, layer in enumerate(net.nodes):
        last = i == len(net.nodes) - 1
        name = "output_layer" if last else f"layer{i + 1}"
        act = {"neuroblimp_activation": "clip" if last else "tanh"}
        nodes[name] = nir.Affine(weight=layer.weights.copy(), bias=layer.bias.copy(),
                                 metadata=act)
        names.append(name)
    nodes["output"] = nir.Output(output_type={"output": np.array([1])})
    names.append("output")
    return nir.NIRGraph(nodes=nodes, edges=list(zip(names[:-1], names[1:])))


# ---------------------------------------------------------------------------- import


def import_(graph: Any, *, dt: float | None = None, u_max: float | None = None) -> Network:
    """The snnir network of a NIR graph written by `export` (or of the same shape).

    `dt` and `u_max` are read from the graph metadata; pass them for a graph without it.
    """
    meta = dict(getattr(graph, "metadata", None) or {})
    dt = _meta_float(meta, "dt", dt)
    u_max = _meta_float(meta, "u_max", u_max if u_max is not None else 3.3)
    kind = _str(meta.get("kind")) if "kind" in meta else _guess_kind(graph)
    net_meta: dict[str, Any] = {}
    if "snnir_meta" in meta:
        from nbcore.fileio import loads_json

        net_meta = loads_json(_str(meta["snnir_meta"]), source="the NIR metadata snnir_meta")
    if kind == "snn":
        return _import_snn(graph, dt, u_max, net_meta)
    if kind == "ann":
        return _import_ann(graph, dt, u_max, net_meta)
    raise UserError(f"unknown kind {kind!r} in the NIR graph metadata (expected snn or ann)")


def _meta_float(meta: dict[str, Any], key: str, given: float | None) -> float:
    if key in meta:
        v = float(np.asarray(meta[key]))
        if given is not None and key == "dt" and v != given:
            raise UserError(f"the NIR graph says dt = {v!r}, the command line {given!r}")
        return v
    if given is None:
        raise UserError(f"the NIR graph has no '{key}' in its metadata: pass --{key}")
    return float(given)


def _str(x: Any) -> str:
    if isinstance(x, bytes):
        return x.decode("utf-8")
    if isinstance(x, np.ndarray) and x.shape == ():
        return _str(x[()])
    return str(x)


def _guess_kind(graph: Any) -> str:
    types = {type(n).__name__ for n in graph.nodes.values()}
    return "snn" if "LIF" in types else "ann"


def _chain(graph: Any) -> list[tuple[str, Any]]:
    """The nodes of a linear chain, from its Input to its Output."""
    succ: dict[str, list[str]] = {}
    for a, b in graph.edges:
        succ.setdefault(a, []).append(b)
    starts = [k for k, v in graph.nodes.items() if type(v).__name__ == "Input"]
    if len(starts) != 1:
        raise UserError(f"expected a NIR graph with one Input node, got {len(starts)}")
    chain, name, seen = [], starts[0], set()
    while True:
        if name in seen:
            raise UserError(f"the NIR graph has a cycle through {name!r}")
        seen.add(name)
        chain.append((name, graph.nodes[name]))
        nxt = succ.get(name, [])
        if not nxt:
            break
        if len(nxt) > 1:
            raise UserError(f"node {name!r} fans out to {len(nxt)} nodes; expected a chain")
        name = nxt[0]
    if type(chain[-1][1]).__name__ != "Output" or len(chain) != len(graph.nodes):
        raise UserError("expected a NIR graph that is one chain from Input to Output")
    return chain


def _expect(chain: list[tuple[str, Any]], types: tuple[str, ...], kind: str) -> None:
    got = tuple(type(n).__name__ for _, n in chain)
    if got != types:
        raise UserError(f"a {kind} NIR graph is {' -> '.join(types)}; got {' -> '.join(got)}")


def _arr(x: Any) -> np.ndarray:
    return np.array(x, dtype=np.float64)


def _snap(derived: np.ndarray, node: Any, key: str) -> np.ndarray:
    """The exact value in the node's metadata when it agrees with the NIR parameters."""
    md = getattr(node, "metadata", None) or {}
    if f"neuroblimp_{key}" not in md:
        return derived
    exact = _arr(md[f"neuroblimp_{key}"])
    if exact.shape == derived.shape and np.all(
            np.abs(exact - derived) <= SNAP_RTOL * np.maximum(1.0, np.abs(exact))):
        return exact
    return derived


def _import_snn(graph: Any, dt: float, u_max: float, meta: dict[str, Any]) -> Network:
    chain = _chain(graph)
    _expect(chain, ("Input", "Linear", "Threshold", "Affine", "Linear", "LIF", "Scale", "LI",
                    "Linear", "Output"), "snn")
    nodes = [n for _, n in chain]
    _, fan, thr, onehot, syn, lif, gain, tr, ro, _ = nodes
    # Encoder: the threshold bank, checked against the one-hot code it must feed.
    edges = _snap(np.nextafter(_arr(thr.threshold), np.inf), thr, "edges")
    n = edges.shape[0] + 1
    want_onehot = np.zeros((n, n - 1))
    for j in range(n):
        if j >= 1:
            want_onehot[j, j - 1] = 1.0
        if j <= n - 2:
            want_onehot[j, j] = -1.0
    want_bias = np.zeros(n)
    want_bias[0] = 1.0
    if not (np.array_equal(_arr(fan.weight), np.ones((n - 1, 1))) and
            np.array_equal(_arr(onehot.weight), want_onehot) and
            np.array_equal(_arr(onehot.bias), want_bias)):
        raise UserError("the encoder of this NIR graph is not a position code "
                        "(Linear ones -> Threshold -> one-hot Affine)")
    # LIF: decays and gains from tau and r; alpha_v folded into the synaptic weights.
    w_syn = _arr(syn.weight)
    for name in ("v_leak", "v_reset"):
        if np.any(_arr(getattr(lif, name)) != 0):
            raise UserError(f"the LIF node has a nonzero {name}; snnir's LIF has 0")
    tau_v, g_v = tau_to_decay(lif.tau, lif.r, dt)
    tau_v = _snap(tau_v, lif, "tau_v")
    theta = _snap(np.nextafter(_arr(lif.v_threshold), np.inf), lif, "theta")
    alpha_v, w_in = (np.ones_like(g_v) if _unit(g_v) else g_v), w_syn
    md = getattr(lif, "metadata", None) or {}
    if "neuroblimp_weights" in md and "neuroblimp_alpha_v" in md:
        w_md, a_md = _arr(md["neuroblimp_weights"]), _arr(md["neuroblimp_alpha_v"])
        # The exact values hold when they still multiply to the NIR weights (the export's fold).
        if w_md.shape == w_syn.shape and a_md.shape == g_v.shape and _unit(g_v) and \
                np.array_equal(a_md[:, None] * w_md, w_syn):
            alpha_v, w_in = a_md, w_md
    # Trace: LI with the spike increment alpha_t as a Scale before it.
    if np.any(_arr(tr.v_leak) != 0):
        raise UserError("the LI node has a nonzero v_leak; snnir's trace has 0")
    tau_t, g_t = tau_to_decay(tr.tau, tr.r, dt)
    tau_t = _snap(tau_t, tr, "tau_t")
    alpha_t = _arr(gain.scale) if _unit(g_t) else _arr(gain.scale) * g_t
    w_out = _arr(ro.weight)
    if w_out.ndim != 2 or w_out.shape[0] != 1:
        raise UserError(f"the readout must be a Linear with one output, got {w_out.shape}")
    try:
        return snn(w_in, theta, np.clip(tau_v, 0.0, 1.0), alpha_v, np.clip(tau_t, 0.0, 1.0),
                   alpha_t, w_out[0], edges=edges, u_max=u_max, dt=dt, meta=meta)
    except Exception as exc:  # IRError and NodeValueError are ValueErrors with one line
        raise UserError(f"the NIR graph does not give a valid snnir SNN: {exc}") from None


def _import_ann(graph: Any, dt: float, u_max: float, meta: dict[str, Any]) -> Network:
    chain = _chain(graph)
    layers = [n for _, n in chain[1:-1]]
    if len(layers) < 1 or any(type(n).__name__ != "Affine" for n in layers):
        raise UserError("an ann NIR graph is Input -> Affine ... -> Output")
    for i, layer in enumerate(layers):
        md = getattr(layer, "metadata", None) or {}
        act = _str(md.get("neuroblimp_activation", "tanh" if i < len(layers) - 1 else "clip"))
        want = "tanh" if i < len(layers) - 1 else "clip"
        if act != want:
            raise UserError(f"layer {i + 1} of the ANN has activation {act!r}; expected {want!r}")
    try:
        return ann([(_arr(la.weight), _arr(la.bias)) for la in layers], u_max=u_max, dt=dt,
                   meta=meta)
    except Exception as exc:
        raise UserError(f"the NIR graph does not give a valid snnir ANN: {exc}") from None


def _unit(gain: np.ndarray) -> bool:
    """True when every Euler input gain dt*r/tau is 1 up to rounding (the export's convention)."""
    return bool(np.all(np.abs(gain - 1.0) <= SNAP_RTOL))
