"""snnir -> NIR: the graphs `compile --target nir` writes (snnir/SPEC.md, section 11).

Default SNN graph (node names as written; `N` inputs, `H` hidden):

    input     Input (N)       one-hot input spikes: `mapping.input_spikes(errors, encoder_edges)`
    synapses  Linear (H, N)   alpha_v W_in / g_v       (g_v: the LIF's Euler input gain)
    lif       LIF             tau = dt/(1 - tau_v), r = 1, v_leak 0, v_reset 0,
                              v_threshold = the largest float32 below theta
    trace     LI              tau = dt/(1 - tau_t), r = 1, v_leak 0
    readout   Linear (1, H)   w_out alpha_t / g_t      (alpha_t folded: no peer maps Scale)
    output    Output (1)      y; u = u_max tanh(y) outside the graph (metadata)

`--nir-core` stops after `lif` (Output (H): the hidden spikes), `--with-encoder` puts the
version-1 encoder (`Input (1)` -> Linear ones -> Threshold -> one-hot Affine) in front and keeps
alpha_t as a `Scale` (`trace_gain`), `--nir-decay-one split` writes one branch per decay class
(`synapses_TAG -> hidden_TAG -> trace_TAG -> readout_TAG -> y -> output`, TAG in lif_li, lif_i,
if_li, if_i; the core: `hidden_TAG -> place_TAG -> spikes -> output`), because no peer sums
several edges into an Output node.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from backends.nir.mapping import (
    FORMAT,
    FORMAT_KEY,
    VERSION,
    VERSION_KEY,
    ExportOptions,
    below_f32,
    integrator_node,
    leaky_node,
    onehot_code,
)
from nbcore.errors import UserError
from snnir.network import Network

ANN_REFUSED = ("an ANN has no faithful NIR graph: NIR 1.0 has no tanh node, so the graph would "
               "state only its affine maps (a different function); --ann-affine-metadata "
               "writes it with the tanh in node metadata (read back by `ir from-nir`)")
TAGS = ("lif_li", "lif_i", "if_li", "if_i")


def export(net: Network, opts: ExportOptions, *,
           provenance: dict[str, Any] | None = None) -> Any:
    """The NIR graph (`nir.NIRGraph`) of an SNN (an ANN with `ann_affine_metadata`)."""
    if net.kind == "snn":
        graph = build_snn(net, opts)
    elif net.kind == "ann":
        if not opts.ann_affine_metadata:
            raise UserError(ANN_REFUSED)
        graph = build_ann(net)
    else:
        raise UserError(f"NIR has no primitive for a {net.kind.upper()} controller (NIR exports "
                        "SNN networks; see snnir/SPEC.md, NIR mapping)")
    if provenance:
        graph.metadata["provenance"] = {k: str(v) for k, v in provenance.items()
                                        if v is not None}
    return graph


def _graph_meta(net: Network, opts: ExportOptions, dt: float) -> dict[str, Any]:
    meta: dict[str, Any] = {
        FORMAT_KEY: FORMAT, VERSION_KEY: VERSION, "kind": net.kind, "dt": dt,
        "u_max": float(net.u_max),
        "mapping": "forward Euler of step dt; snnir/SPEC.md, section NIR mapping",
        "neuroblimp_export": opts.record(float(net.dt)),
    }
    if net.meta:
        meta["snnir_meta"] = json.dumps(net.meta, allow_nan=False)
    return meta


def _encoder(nir: Any, b: np.ndarray) -> dict[str, Any]:
    """The version-1 encoder: e copied to N-1 comparators, a threshold bank, a one-hot Affine."""
    n = b.shape[0] + 1
    onehot, bias = onehot_code(n)
    return {
        "input": nir.Input(input_type={"input": np.array([1])}),
        "enc_fanout": nir.Linear(weight=np.ones((n - 1, 1))),
        "enc_threshold": nir.Threshold(
            threshold=below_f32(b),
            metadata={"neuroblimp_threshold_f64": np.nextafter(b, -np.inf),
                      "neuroblimp_role": "position encoder: c_i = [e >= edge_i]"}),
        "enc_onehot": nir.Affine(weight=onehot, bias=bias,
                                 metadata={"neuroblimp_role": "one-hot position code"}),
    }


def _branches(net: Network, opts: ExportOptions) -> list[tuple[str, np.ndarray]]:
    """(tag, neuron indices) of each branch: one, or one per decay class (`split`)."""
    _, lif, tr, _ = net.nodes
    h = lif.n_out
    if opts.decay_one != "split":
        return [("", np.arange(h))]
    key = 2 * (lif.tau_v == 1.0).astype(int)
    if not opts.core:
        key = key + (tr.tau_t == 1.0).astype(int)
    tags = ("lif", "", "if", "") if opts.core else TAGS
    return [(tags[k], np.flatnonzero(key == k)) for k in range(4) if np.any(key == k)]


def build_snn(net: Network, opts: ExportOptions) -> Any:
    """The NIR graph of an SNN for `opts` (also used by the import to check exact metadata)."""
    import nir

    enc, lif, tr, out = net.nodes
    dt = float(net.dt if opts.nir_dt is None else opts.nir_dt)
    h, n = lif.n_out, lif.n_in
    w = lif.alpha_v[:, None] * lif.weights          # SPEC's product, bit-identical
    thr = lif.theta
    if opts.normalize_thresholds:
        w = w / lif.theta[:, None]
        thr = np.ones(h)
    if opts.with_encoder:
        nodes: dict[str, Any] = _encoder(nir, enc.edges)
        head, edges = "enc_onehot", [("input", "enc_fanout"), ("enc_fanout", "enc_threshold"),
                                     ("enc_threshold", "enc_onehot")]
    else:
        nodes, head, edges = {"input": nir.Input(input_type={"input": np.array([n])})}, "input", []
    branches = _branches(net, opts)
    split = opts.decay_one == "split"
    neurons: dict[str, Any] = {}
    for tag, idx in branches:
        def name(role: str, tag: str = tag) -> str:
            return f"{role}_{tag}" if split else role
        k, zeros = idx.shape[0], np.zeros(idx.shape[0])
        thr_md = {"neuroblimp_v_threshold_f64": np.nextafter(thr[idx], -np.inf)}
        hid = name("hidden") if split else "lif"
        if tag.startswith("if"):
            r, g = integrator_node(k, dt)
            nodes[hid] = nir.IF(r=r, v_threshold=below_f32(thr[idx]), v_reset=zeros.copy(),
                                metadata=thr_md)
        else:
            tau, r, g = leaky_node(lif.tau_v[idx], dt, opts.nir_r)
            nodes[hid] = nir.LIF(tau=tau, r=r, v_leak=zeros.copy(),
                                 v_threshold=below_f32(thr[idx]), v_reset=zeros.copy(),
                                 metadata=thr_md)
        neurons[hid] = idx
        nodes[name("synapses")] = nir.Linear(weight=w[idx] / g[:, None])
        edges += [(head, name("synapses")), (name("synapses"), hid)]
        if opts.core:
            if split:
                place = np.zeros((h, k))
                place[idx, np.arange(k)] = 1.0
                nodes[name("place")] = nir.Linear(weight=place)
                edges += [(hid, name("place")), (name("place"), "spikes")]
            else:
                edges.append((hid, "output"))
            continue
        if tag.endswith("_i"):
            r, g_t = integrator_node(k, dt)
            nodes[name("trace")] = nir.I(r=r)
        else:
            tau, r, g_t = leaky_node(tr.tau_t[idx], dt, opts.nir_r)
            nodes[name("trace")] = nir.LI(tau=tau, r=r, v_leak=zeros.copy())
        if opts.with_encoder:
            nodes[name("trace_gain")] = nir.Scale(scale=tr.alpha_t[idx] / g_t)
            edges += [(hid, name("trace_gain")), (name("trace_gain"), name("trace"))]
            w_ro = out.weights[idx]
        else:
            edges.append((hid, name("trace")))
            w_ro = out.weights[idx] * tr.alpha_t[idx] / g_t
        nodes[name("readout")] = nir.Linear(weight=w_ro[None, :])
        edges += [(name("trace"), name("readout")), (name("readout"), "y" if split else "output")]
    if split:
        join = "spikes" if opts.core else "y"
        size = h if opts.core else 1
        nodes[join] = nir.Linear(weight=np.eye(size))
        edges.append((join, "output"))
    nodes["output"] = nir.Output(output_type={"output": np.array([h if opts.core else 1])})
    meta = _graph_meta(net, opts, dt)
    meta.update({
        "encoder_edges": enc.edges.copy(),
        "graph_input": "e, the error" if opts.with_encoder else
        "one-hot input spikes: input j where j = #{i : encoder_edges[i] <= e} "
        "(backends.nir.input_spikes)",
        "output_nonlinearity": "none: the output is the hidden spikes z" if opts.core else
        "u = u_max * tanh(y)",
        "neuroblimp_ir": {"w_in": lif.weights.copy(), "theta": lif.theta.copy(),
                          "tau_v": lif.tau_v.copy(), "alpha_v": lif.alpha_v.copy(),
                          "tau_t": tr.tau_t.copy(), "alpha_t": tr.alpha_t.copy(),
                          "w_out": out.weights.copy()},
        "neuroblimp_neurons": neurons,
    })
    return nir.NIRGraph(nodes=nodes, edges=edges, metadata=meta)


def build_ann(net: Network) -> Any:
    """The version-1 ANN graph: Affine layers whose tanh/clip is node metadata only."""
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
    meta = _graph_meta(net, ExportOptions(ann_affine_metadata=True), float(net.dt))
    meta["output_nonlinearity"] = "u = clip(y, -u_max, u_max)"
    return nir.NIRGraph(nodes=nodes, edges=list(zip(names[:-1], names[1:])), metadata=meta)
