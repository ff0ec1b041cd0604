"""Run compiled graphs: open loop over recorded errors, aligned to the input steps.

The graph is a pipeline: the encoder's spike of Lava step s reaches the hidden LIFs at s + 1
(one Dense) and the traces at s + 2 (a second Dense), where the readout reads them after the
spike phase. `plan.latency` (= 2) is that depth; `simulate` runs T + latency Lava steps and
drops the first `latency` outputs, so that row k of every result answers error k.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from backends.loihi_stub.graph import LavaGraph, build
from backends.loihi_stub.plan import GraphPlan


def check_errors(errors: Any, n_networks: int) -> np.ndarray:
    """(B, T) float64 errors; raises ValueError for NaN/Inf (a Lava model must not raise)."""
    e = np.asarray(errors, dtype=np.float64)
    if e.ndim == 1:
        e = e[None, :]
    if e.ndim != 2 or e.shape[0] != n_networks:
        raise ValueError(f"errors must be (networks={n_networks}, steps), got shape {e.shape}")
    bad = np.flatnonzero(~np.isfinite(e.ravel()))
    if bad.size:
        raise ValueError(f"error must be finite, got {e.ravel()[bad[0]]!r}")
    return e


def simulate(plan: GraphPlan, errors: Any, *, keep: bool = False, hardware: bool = False
             ) -> dict[str, Any]:
    """Run the graph open loop over errors (B, T). Returns aligned `u` (B, T), `spikes`
    (B, T, H) bool, `traces` (B, T, H) (the trace compartments' v: float, or integers in
    fixed mode), plus `graph` timings (`build_s`, `compile_s`, `run_s`, `steps`)."""
    e = check_errors(errors, plan.n_networks)
    n_b, n_t = e.shape
    lat = plan.latency
    z_lat = max(plan.depth[p.name] for p in plan.by_role("hidden"))
    pad = np.repeat(e[:, -1:], lat, axis=1)           # flushes the pipeline; never read
    data = np.concatenate([e, pad], axis=1)
    g = build(plan, n_t + lat, source="ring", errors=data, hardware=hardware)
    try:
        g.run(1)                                      # compiles and starts the runtime
        if n_t + lat > 1:
            g.run(n_t + lat - 1)
        rec = g.record()
    finally:
        g.stop()
    out: dict[str, Any] = {
        "u": rec["u"][lat:lat + n_t].T.copy(),
        "traces": np.transpose(rec["x"][lat:lat + n_t], (1, 0, 2)).copy(),
        "spikes": np.transpose(rec["z"][z_lat:z_lat + n_t], (1, 0, 2)).copy(),
        "timing": _timing(g, n_t + lat),
    }
    if keep:
        out["raw"] = rec
    return out


def _timing(g: LavaGraph, steps: int) -> dict[str, float]:
    return {"build_s": g.build_s, "compile_s": float(g.compile_s or 0.0), "run_s": g.run_s,
            "steps": steps, "processes": len(g.procs)}
