"""Import of version-1 graphs (`neuroblimp_version` 1, written before 0.2.0), kept unchanged.

A version-1 SNN is the 10-node chain `Input(1) -> Linear ones -> Threshold -> one-hot Affine ->
Linear -> LIF -> Scale -> LI -> Linear -> Output` with `r = tau/dt` and
`v_threshold = nextafter(theta, -inf)`; each node carries the exact snnir values, taken where
they agree with the NIR parameters (relative 1e-9). `tests/backends/nir/data/v1_*.nir` are
files of that version.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from backends.nir.mapping import tau_to_decay
from nbcore.errors import UserError
from snnir.network import Network, snn

#: Relative agreement needed to take a node's exact metadata over its NIR parameters.
SNAP_RTOL = 1e-9
CHAIN = ("Input", "Linear", "Threshold", "Affine", "Linear", "LIF", "Scale", "LI", "Linear",
         "Output")


def _arr(x: Any) -> np.ndarray:
    return np.array(x, dtype=np.float64)


def _chain(graph: Any) -> list[Any]:
    """The nodes of the chain from the Input, in order (UserError if it is no such chain)."""
    succ: dict[str, list[str]] = {}
    for a, b in graph.edges:
        succ.setdefault(a, []).append(b)
    name = next(k for k, v in graph.nodes.items() if type(v).__name__ == "Input")
    out = [graph.nodes[name]]
    while succ.get(name) and len(out) <= len(graph.nodes):
        name = succ[name][0]
        out.append(graph.nodes[name])
    got = tuple(type(n).__name__ for n in out)
    if got != CHAIN or len(out) != len(graph.nodes):
        raise UserError(f"a version-1 snn NIR graph is {' -> '.join(CHAIN)}; got "
                        f"{' -> '.join(got)}")
    return out


def _snap(derived: np.ndarray, node: Any, key: str) -> np.ndarray:
    md = getattr(node, "metadata", None) or {}
    if f"neuroblimp_{key}" not in md:
        return derived
    exact = _arr(md[f"neuroblimp_{key}"])
    if exact.shape == derived.shape and np.all(
            np.abs(exact - derived) <= SNAP_RTOL * np.maximum(1.0, np.abs(exact))):
        return exact
    return derived


def _unit(gain: np.ndarray) -> bool:
    return bool(np.all(np.abs(gain - 1.0) <= SNAP_RTOL))


def import_snn_v1(graph: Any, dt: float, u_max: float, meta: dict[str, Any]) -> Network:
    """The snnir network of a version-1 SNN graph."""
    _, fan, thr, onehot, syn, lif, gain, tr, ro, _ = _chain(graph)
    edges = _snap(np.nextafter(_arr(thr.threshold), np.inf), thr, "edges")
    w_syn = _arr(syn.weight)
    tau_v, g_v = tau_to_decay(lif.tau, lif.r, dt)
    tau_v = _snap(tau_v, lif, "tau_v")
    theta = _snap(np.nextafter(_arr(lif.v_threshold), np.inf), lif, "theta")
    alpha_v, w_in = (np.ones_like(g_v) if _unit(g_v) else g_v), w_syn
    md = getattr(lif, "metadata", None) or {}
    if "neuroblimp_weights" in md and "neuroblimp_alpha_v" in md:
        w_md, a_md = _arr(md["neuroblimp_weights"]), _arr(md["neuroblimp_alpha_v"])
        if w_md.shape == w_syn.shape and a_md.shape == g_v.shape and _unit(g_v) and \
                np.array_equal(a_md[:, None] * w_md, w_syn):
            alpha_v, w_in = a_md, w_md
    tau_t, g_t = tau_to_decay(tr.tau, tr.r, dt)
    tau_t = _snap(tau_t, tr, "tau_t")
    alpha_t = _arr(gain.scale) if _unit(g_t) else _arr(gain.scale) * g_t
    try:
        return snn(w_in, theta, tau_v, alpha_v, tau_t, alpha_t, _arr(ro.weight)[0],
                   edges=edges, u_max=u_max, dt=dt, meta=meta)
    except ValueError as exc:  # IRError and NodeValueError name the field
        raise UserError(f"the NIR graph does not give a valid snnir SNN: {exc}") from None
