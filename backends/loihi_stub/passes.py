r"""Compiler passes: IR (float `snnir` or quantized `snnir-fixed`) -> `GraphPlan`, no Lava import.

Each pass is one function with its own tests (`tests/backends/loihi_stub/test_passes.py`).
Several networks may be compiled side by side into one graph (a batch): neurons of different
networks with equal Lava parameters share one LIF process.

Floating point (Lava's `PyLifModelFloat`, `PyDenseModelFloat`):

    u = u (1 - du) + a_in;  v = v (1 - dv) + u + bias;  z = v > vth;  v[z] = 0

- `float_hidden_groups`: one LIF process per set of neurons with equal (tau_v, theta), since
  Lava has one du, dv, vth per process.
- `float_decay`: `du = 1` (so `u = a_in`), and `dv` chosen so that the float64 `1 - dv` is
  `tau_v` (exactly where a float `dv` with that property exists, else the nearest).
- `float_vth`: `vth = nextafter(theta, -inf)`, so that Lava's strict `v > vth` is SPEC's
  `v >= theta` for every float64 v.
- `input_weights`: one Dense per hidden group, `alpha_v` folded into the weights (SPEC allows
  the one float64 product), columns `b * N + j` for input neuron j of network b.
- `float_trace_groups` / `trace_weights`: traces are non-spiking LIF integrators
  (`vth` = the largest float) grouped by tau_t, fed by one Dense per (hidden group, trace
  group) pair of diagonal `alpha_t` weights (Lava 0.10 has no ConcatPort, so a Dense cannot
  read several LIF processes).

Fixed point: the quantized IR already holds Lava's integers (its groups, weight exponents,
du/dv/vth, trace bounds and readout); `fixed_hidden_groups` merges equal groups across a
batch and `lower_fixed` lays them out the same way. Lava's own strict rule applies unchanged.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from typing import Any

import numpy as np

from backends.loihi_stub.plan import Conn, GraphPlan, Proc

Member = tuple[int, int]          # (network b, hidden neuron i)

#: The trace integrators' float threshold: never reached.
FLOAT_TRACE_VTH = float(np.finfo(np.float64).max)


# ---------------------------------------------------------------------------- generic


def group_by(keys: Sequence[Hashable]) -> list[list[int]]:
    """Indices with equal keys, groups in order of first appearance, indices ascending."""
    out: dict[Hashable, list[int]] = {}
    for i, k in enumerate(keys):
        out.setdefault(k, []).append(i)
    return list(out.values())


def _snn_parts(net: Any) -> tuple[Any, Any, Any, Any]:
    if getattr(net, "kind", None) != "snn":
        raise ValueError(f"the Lava backend compiles SNNs only, got a "
                         f"{getattr(net, 'kind', type(net).__name__)!r} network")
    return net.nodes  # type: ignore[no-any-return]


def _check_batch(edges: list[np.ndarray], n_hidden: list[int], u_max: list[float]) -> None:
    if any(not np.array_equal(edges[0], e) for e in edges):
        raise ValueError("networks compiled side by side must share the encoder edges")
    if len(set(n_hidden)) != 1:
        raise ValueError("networks compiled side by side must have equal hidden sizes")
    if len(set(u_max)) != 1:
        raise ValueError("networks compiled side by side must share u_max")


# ---------------------------------------------------------------------------- float passes


def float_vth(theta: float) -> float:
    """Lava's threshold for SPEC's `v >= theta`: the float64 just below theta."""
    return float(np.nextafter(np.float64(theta), -np.inf))


def float_decay(tau: float) -> float:
    """The `dv` whose float64 `1 - dv` (what Lava's model computes) is nearest to `tau`;
    exact whenever such a float exists (always for tau >= 0.5)."""
    tau = float(tau)
    d0 = 1.0 - tau
    best, err = d0, abs((1.0 - d0) - tau)
    cand = d0
    for direction in (np.inf, -np.inf):
        cand = d0
        for _ in range(4):
            cand = float(np.nextafter(cand, direction))
            e = abs((1.0 - cand) - tau)
            if e < err:
                best, err = cand, e
    return best


def float_hidden_groups(nets: Sequence[Any]) -> list[list[Member]]:
    """Hidden neurons of all networks grouped by equal (tau_v, theta)."""
    members: list[Member] = []
    keys: list[tuple[float, float]] = []
    for b, net in enumerate(nets):
        lif = _snn_parts(net)[1]
        for i in range(lif.n_out):
            members.append((b, i))
            keys.append((float(lif.tau_v[i]), float(lif.theta[i])))
    return [[members[k] for k in g] for g in group_by(keys)]


def float_trace_groups(nets: Sequence[Any]) -> list[list[Member]]:
    """Trace integrators of all networks grouped by equal tau_t."""
    members: list[Member] = []
    keys: list[float] = []
    for b, net in enumerate(nets):
        tr = _snn_parts(net)[2]
        for i in range(tr.n_in):
            members.append((b, i))
            keys.append(float(tr.tau_t[i]))
    return [[members[k] for k in g] for g in group_by(keys)]


def input_weights(members: Sequence[Member], w: np.ndarray) -> np.ndarray:
    """The Dense matrix (n_g, B*N) of a hidden group: row r is neuron members[r] = (b, i),
    `w[b, i, :]` in columns b*N .. b*N + N - 1, zeros elsewhere. `w` is (B, H, N)."""
    n_b, _, n = w.shape
    out = np.zeros((len(members), n_b * n), dtype=w.dtype)
    for r, (b, i) in enumerate(members):
        out[r, b * n:(b + 1) * n] = w[b, i]
    return out


def trace_weights(hidden: Sequence[Member], trace: Sequence[Member],
                  alpha: dict[Member, Any]) -> np.ndarray | None:
    """The Dense (n_trace, n_hidden) from a hidden group to a trace group: `alpha[m]` where
    both hold neuron m, zeros elsewhere; None when they share no neuron."""
    col = {m: c for c, m in enumerate(hidden)}
    pairs = [(r, col[m]) for r, m in enumerate(trace) if m in col]
    if not pairs:
        return None
    dtype = np.asarray(next(iter(alpha.values()))).dtype
    out = np.zeros((len(trace), len(hidden)), dtype=dtype)
    for r, c in pairs:
        out[r, c] = alpha[trace[r]]
    return out


def gather_index(groups: Sequence[Sequence[Member]], n_networks: int, n_hidden: int
                 ) -> np.ndarray:
    """(B, H) positions of each neuron in the concatenation of the groups' vectors."""
    idx = np.full((n_networks, n_hidden), -1, dtype=np.int64)
    pos = 0
    for g in groups:
        for b, i in g:
            idx[b, i] = pos
            pos += 1
    if np.any(idx < 0):
        raise ValueError("the groups do not cover every neuron")
    return idx


# ---------------------------------------------------------------------------- layout


def _layout(mode: str, n_b: int, n_in: int, h: int, edges: np.ndarray,
            hidden: list[tuple[list[Member], dict[str, Any], list[tuple[np.ndarray, dict]]]],
            traces: list[tuple[list[Member], dict[str, Any]]],
            trace_dense: list[tuple[int, int, np.ndarray, dict[str, Any]]],
            readout: dict[str, Any]) -> GraphPlan:
    """Processes and connections shared by both modes.

    hidden: (members, LIF params, [(Dense weights, Dense params), ...]) per hidden LIF;
    traces: (members, LIF params) per trace LIF; trace_dense: (hidden index, trace index,
    weights, Dense params)."""
    procs: list[Proc] = []
    conns: list[Conn] = []
    procs.append(Proc("input", "RingBuffer", "input", "host", (n_b,), {},
                      {"s_out": (n_b,)}))
    procs.append(Proc("encoder", "PositionEncoder", "encoder", "embedded_cpu", (n_b * n_in,),
                      {"edges": edges, "networks": n_b}, {"e_in": (n_b,),
                                                          "s_out": (n_b * n_in,)}))
    conns.append(Conn("input.s_out", "encoder.e_in", "value"))
    n_dense = 0
    for g, (members, lif_p, denses) in enumerate(hidden):
        n = len(members)
        lif = f"hidden_{g}"
        for w, dp in denses:
            d = f"dense_in_{n_dense}"
            n_dense += 1
            procs.append(Proc(d, "Dense", "synapses", "neuro_core", (n,), {"weights": w, **dp},
                              {"s_in": (n_b * n_in,), "a_out": (n,)}))
            conns.append(Conn("encoder.s_out", f"{d}.s_in", "spike"))
            conns.append(Conn(f"{d}.a_out", f"{lif}.a_in", "value"))
        procs.append(Proc(lif, "LIF", "hidden", "neuro_core", (n,), lif_p,
                          {"a_in": (n,), "s_out": (n,)}, tuple(members)))
    for t, (members, lif_p) in enumerate(traces):
        n = len(members)
        procs.append(Proc(f"trace_{t}", "LIF", "trace", "neuro_core", (n,), lif_p,
                          {"a_in": (n,), "s_out": (n,)}, tuple(members)))
    for k, (g, t, w, dp) in enumerate(trace_dense):
        d = f"dense_trace_{k}"
        procs.append(Proc(d, "Dense", "synapses", "neuro_core", (w.shape[0],),
                          {"weights": w, **dp}, {"s_in": (w.shape[1],), "a_out": (w.shape[0],)}))
        conns.append(Conn(f"hidden_{g}.s_out", f"{d}.s_in", "spike"))
        conns.append(Conn(f"{d}.a_out", f"trace_{t}.a_in", "value"))
    ports: dict[str, tuple[int, ...]] = {"u_out": (n_b,)}
    for t, (members, _) in enumerate(traces):
        ports[f"x_{t}"] = (len(members),)
        conns.append(Conn(f"readout.x_{t}", f"trace_{t}.v", "ref"))
    for g, (members, _, _) in enumerate(hidden):
        ports[f"z_{g}"] = (len(members),)
        conns.append(Conn(f"hidden_{g}.s_out", f"readout.z_{g}", "spike"))
    readout = dict(readout)
    readout["x_index"] = gather_index([m for m, _ in traces], n_b, h)
    readout["z_index"] = gather_index([m for m, _, _ in hidden], n_b, h)
    procs.append(Proc("readout", "TanhReadout", "readout", "embedded_cpu", (n_b,), readout,
                      ports))
    return GraphPlan(mode, n_b, n_in, h, tuple(procs), tuple(conns), readout)


def lower_float(nets: Sequence[Any]) -> GraphPlan:
    """The floating-point graph of one or more float SNNs (`snnir.Network`)."""
    nets = list(nets)
    if not nets:
        raise ValueError("nothing to compile")
    parts = [_snn_parts(n) for n in nets]
    _check_batch([p[0].edges for p in parts], [p[1].n_out for p in parts],
                 [p[3].u_max for p in parts])
    n_b, h, n_in = len(nets), parts[0][1].n_out, parts[0][1].n_in
    w = np.stack([p[1].alpha_v[:, None] * p[1].weights for p in parts])     # (B, H, N)
    hidden = []
    for members in float_hidden_groups(nets):
        b, i = members[0]
        lif = parts[b][1]
        lif_p = {"du": 1.0, "dv": float_decay(lif.tau_v[i]), "vth": float_vth(lif.theta[i]),
                 "bias_mant": 0.0, "tau_v": float(lif.tau_v[i]), "theta": float(lif.theta[i])}
        hidden.append((members, lif_p, [(input_weights(members, w), {})]))
    traces = []
    for members in float_trace_groups(nets):
        b, i = members[0]
        tau = float(parts[b][2].tau_t[i])
        traces.append((members, {"du": 1.0, "dv": float_decay(tau), "vth": FLOAT_TRACE_VTH,
                                 "bias_mant": 0.0, "tau_t": tau}))
    alpha = {(b, i): float(parts[b][2].alpha_t[i]) for b in range(n_b) for i in range(h)}
    trace_dense = []
    for g, (hm, _, _) in enumerate(hidden):
        for t, (tm, _) in enumerate(traces):
            wt = trace_weights(hm, tm, alpha)
            if wt is not None:
                trace_dense.append((g, t, wt, {}))
    readout = {"mode": "float", "w_out": np.stack([p[3].weights for p in parts]),
               "u_max": float(parts[0][3].u_max)}
    return _layout("float", n_b, n_in, h, np.asarray(parts[0][0].edges, dtype=np.float64),
                   hidden, traces, trace_dense, readout)


# ---------------------------------------------------------------------------- fixed passes


def fixed_lif_params(g: Any) -> dict[str, int]:
    """A quantized group's LIF parameters, as Lava's `PyLifModelBitAcc` takes them."""
    return {"du": int(g.du), "dv": int(g.dv), "vth": int(g.vth), "bias_mant": int(g.bias_mant),
            "bias_exp": int(g.bias_exp)}


def fixed_hidden_groups(qnets: Sequence[Any]) -> list[tuple[list[Member], dict[str, int],
                                                            list[tuple[list[int], int, str]]]]:
    """Hidden LIF processes of a batch of quantized networks: the IR's groups merged across
    networks when their LIF parameters are equal; within one process, one Dense per
    (weight_exp, sign mode). Returns (members, LIF params, [(rows, weight_exp, sign_mode)])."""
    by_lif: dict[tuple[int, ...], list[tuple[Member, int, str]]] = {}
    for b, q in enumerate(qnets):
        for g in q.hidden:
            p = fixed_lif_params(g)
            key = tuple(p.values())
            for i in g.neurons:
                by_lif.setdefault(key, []).append(((b, int(i)), int(g.weight_exp), g.sign_mode))
    out = []
    for key, rows in by_lif.items():
        members = [m for m, _, _ in rows]
        dense_keys = group_by([(e, s) for _, e, s in rows])
        denses = [(idx, rows[idx[0]][1], rows[idx[0]][2]) for idx in dense_keys]
        out.append((members, dict(zip(("du", "dv", "vth", "bias_mant", "bias_exp"), key)),
                    denses))
    return out


def fixed_trace_groups(qnets: Sequence[Any]) -> list[tuple[list[Member], dict[str, int],
                                                           dict[Member, tuple[int, int]]]]:
    """Trace LIF processes of a batch: the IR's trace groups merged across networks when their
    LIF parameters are equal. Returns (members, LIF params, {member: (a_q, weight_exp)})."""
    by_lif: dict[tuple[int, ...], tuple[list[Member], dict[Member, tuple[int, int]]]] = {}
    for b, q in enumerate(qnets):
        for g in q.traces:
            p = fixed_lif_params(g)
            members, w = by_lif.setdefault(tuple(p.values()), ([], {}))
            for r, i in enumerate(g.neurons):
                members.append((b, int(i)))
                w[(b, int(i))] = (int(g.weights[r]), int(g.weight_exp))
    return [(m, dict(zip(("du", "dv", "vth", "bias_mant", "bias_exp"), key)), w)
            for key, (m, w) in by_lif.items()]


def _sign_mode_enum_name(mode: str) -> str:
    return {"excitatory": "EXCITATORY", "inhibitory": "INHIBITORY", "mixed": "MIXED"}[mode]


def lower_fixed(qnets: Sequence[Any]) -> GraphPlan:
    """The bit-accurate graph of one or more quantized SNNs (`snnir.quantize`)."""
    from snnir.quantize import lava_dense_weights

    qnets = list(qnets)
    if not qnets:
        raise ValueError("nothing to compile")
    _check_batch([q.edges for q in qnets], [q.n_hidden for q in qnets],
                 [q.u_max for q in qnets])
    n_b, h, n_in = len(qnets), qnets[0].n_hidden, int(qnets[0].edges.shape[0]) + 1
    w = np.zeros((n_b, h, n_in), dtype=np.int64)
    for b, q in enumerate(qnets):
        w[b] = q.flat().w_q
    hidden = []
    for members, lif_p, denses in fixed_hidden_groups(qnets):
        ds = []
        for rows, e, mode in denses:
            m = np.zeros((len(members), n_b * n_in), dtype=np.int64)
            sub = input_weights([members[r] for r in rows], w)
            m[rows] = sub
            if not np.array_equal(lava_dense_weights(m), m):
                raise ValueError("quantized weights are not a fixpoint of Lava's weight rules")
            ds.append((m, {"weight_exp": e, "num_weight_bits": 8,
                           "sign_mode": _sign_mode_enum_name(mode)}))
        hidden.append((members, lif_p, ds))
    traces = [(m, p) for m, p, _ in fixed_trace_groups(qnets)]
    tw = {k: v for _, _, d in fixed_trace_groups(qnets) for k, v in d.items()}
    trace_dense = []
    for g, (hm, _, _) in enumerate(hidden):
        for t, (tm, _) in enumerate(traces):
            exps = {tw[m][1] for m in tm if m in set(hm)}
            for e in sorted(exps):
                a = {m: (tw[m][0] if tw[m][1] == e else 0) for m in tm}
                wt = trace_weights(hm, tm, a)
                if wt is not None:
                    trace_dense.append((g, t, wt.astype(np.int64),
                                        {"weight_exp": e, "num_weight_bits": 8,
                                         "sign_mode": "EXCITATORY"}))
    readout = {"mode": "fixed", "w_out": np.stack([q.w_out for q in qnets]).astype(np.int64),
               "shift": np.array([q.shift for q in qnets], dtype=np.int64),
               "u_max": float(qnets[0].u_max), "tanh_lut": "tanh16-q10"}
    return _layout("fixed", n_b, n_in, h, np.asarray(qnets[0].edges, dtype=np.float64),
                   hidden, traces, trace_dense, readout)
