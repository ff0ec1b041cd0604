"""Comparing NIR peers with the reference: B exported graphs stacked into one (so a peer runs
200 networks as one module), and the reference stepped with the peer's spikes at ties.

Used by tests/backends/nir/test_nir_peers.py and bench/nir_peers.py (docs/NIR_PEERS.md).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from backends.nir.mapping import input_spikes
from snnir import reference
from snnir.network import Network

#: A pre-reset voltage this close to theta (relative) is a tie rounding may decide.
TIE_RTOL = 1e-5


def stack(graphs: list[Any]) -> Any:
    """One graph holding `graphs` (same node names, edges and encoder edges) side by side, so B
    networks run as one peer module: they share the Input (the same input spikes), the
    synapses stack by rows, every later Linear is block-diagonal and the neuron parameters are
    concatenated. Each network's parameters are its exported ones, bit for bit."""
    import nir
    from scipy.linalg import block_diag

    g0 = graphs[0]
    assert all(np.array_equal(g.metadata["encoder_edges"], g0.metadata["encoder_edges"])
               for g in graphs)
    fed = {b for a, b in g0.edges if type(g0.nodes[a]).__name__ == "Input"}
    nodes: dict[str, Any] = {}
    for name, n0 in g0.nodes.items():
        ns = [g.nodes[name] for g in graphs]
        t = type(n0).__name__
        if t == "Input":
            nodes[name] = n0
        elif t == "Output":
            size = sum(int(np.prod(n.output_type["output"])) for n in ns)
            nodes[name] = nir.Output(output_type={"output": np.array([size])})
        elif t == "Linear" and name in fed:
            nodes[name] = nir.Linear(weight=np.concatenate([n.weight for n in ns]))
        elif t == "Linear":
            nodes[name] = nir.Linear(weight=block_diag(*[n.weight for n in ns]))
        elif t == "Affine":
            nodes[name] = nir.Affine(weight=block_diag(*[n.weight for n in ns]),
                                     bias=np.concatenate([n.bias for n in ns]))
        else:
            fields = {"LIF": ("tau", "r", "v_leak", "v_threshold", "v_reset"),
                      "LI": ("tau", "r", "v_leak"), "IF": ("r", "v_threshold", "v_reset"),
                      "I": ("r",), "Scale": ("scale",), "Threshold": ("threshold",)}[t]
            nodes[name] = type(n0)(**{f: np.concatenate([getattr(n, f) for n in ns])
                                      for f in fields})
    return nir.NIRGraph(nodes=nodes, edges=list(g0.edges), metadata=dict(g0.metadata))


def stacked_input(nets: list[Network], errors: np.ndarray) -> np.ndarray:
    """(T, N) input spikes of a stacked graph (its networks share the encoder edges)."""
    return input_spikes(errors, nets[0].nodes[0].edges)


def forced_reference(nets: list[Network], errors: np.ndarray,
                     spikes: np.ndarray) -> dict[str, Any]:
    """The reference of B networks stepped with the peer's spikes where they differ at a tie.

    `spikes` is (T, B*H). Where the reference and the peer disagree on a spike the pre-reset
    voltage must be within TIE_RTOL of theta (a tie; counted), and the reference then follows
    the peer, so the states stay comparable. Returns y (T, B), the tie count and the first
    non-tie mismatch (None when there is none)."""
    p = reference.snn_params(nets)
    b, h = p.theta.shape
    v, x = np.zeros((b, h)), np.zeros((b, h))
    ys, ties, first_tie, bad = [], 0, np.full(b, errors.shape[0]), None
    peer_z = spikes.reshape(errors.shape[0], b, h).astype(bool)
    for k, e in enumerate(errors):
        j = reference.encode(p.edges, np.full(b, e))
        w_j = np.take_along_axis(p.w, j[:, None, None], axis=2)[:, :, 0]
        v = p.tau_v * v + p.alpha_v * w_j
        z = v >= p.theta
        diff = z != peer_z[k]
        if diff.any():
            tie = np.abs(v - p.theta) <= TIE_RTOL * p.theta
            if bad is None and np.any(diff & ~tie):
                i, n = np.argwhere(diff & ~tie)[0]
                bad = (k, int(i), int(n), float(v[i, n]), float(p.theta[i, n]))
            ties += int(np.count_nonzero(np.any(diff, axis=1)))
            first_tie = np.where(np.any(diff, axis=1) & (first_tie > k), k, first_tie)
            z = peer_z[k]
        v = np.where(z, 0.0, v)
        x = p.tau_t * x + p.alpha_t * z
        ys.append(np.sum(p.w_out * x, axis=1))
    return {"y": np.array(ys), "ties": ties, "first_tie": first_tie, "mismatch": bad,
            "steps": errors.shape[0] * b}
