"""The controller protocol (`snnir.reference`) on a Lava graph.

    c = compile(net, mode="float")     # or "fixed"
    u = c.run(errors)                  # aligned: u[k] answers errors[k] (T + latency steps run)
    rec = c.run_record(errors)         # u, spikes (T, H) and traces (T, H), aligned
    u = c.step(e)                      # one Lava step on a live runtime: the graph's output
                                       # now, which answers the error `latency` steps ago

`run` / `run_record` build a graph for the whole sequence (a RingBuffer of the errors) and
return outputs aligned to the input steps, so `neuroblimp infer --backend lava` lines up with
every other backend. `step` cannot look ahead: it returns the pipeline's current output (0.0
for the first `latency` steps), exactly what a controller in a closed loop on Loihi sees.
`counters()` are SPEC's op counts of the answered steps (float: `snn_counts`; fixed:
`fixed_counts`), from the recorded spikes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from backends.loihi_stub.plan import GraphPlan
from snnir.reference import COUNTERS


class LavaController:
    """One SNN compiled to a Lava process graph, simulated on CPU."""

    def __init__(self, plan: GraphPlan, source_net: Any, mode: str, *,
                 hardware: bool = False) -> None:
        self.plan = plan
        self.net = source_net
        self.mode = mode
        self.backend = "lava" if mode == "float" else "lava-fixed"
        self.latency: int = plan.latency
        self.hardware = hardware
        self._graph: Any = None
        self.timing: dict[str, float] = {}
        self.reset()

    # ------------------------------------------------------------------ protocol

    def reset(self) -> None:
        self._close()
        self._total = dict.fromkeys(COUNTERS, 0)
        self._last = dict.fromkeys(COUNTERS, 0)
        self.last_spikes: np.ndarray | None = None
        self._step_spikes: list[np.ndarray] = []

    def run(self, errors: Any) -> np.ndarray:
        return self.run_record(errors)["u"]

    def run_record(self, errors: Any) -> dict[str, np.ndarray]:
        """Aligned u (T,), spikes (T, H) bool and traces (T, H) over the errors; the state
        starts from zero (as after `reset`) and is reset afterwards."""
        from backends.loihi_stub.runtime import simulate

        e = np.asarray(errors, dtype=np.float64).ravel()
        self.reset()
        if e.shape[0] == 0:
            h = self.plan.n_hidden
            return {"u": np.zeros(0), "spikes": np.zeros((0, h), dtype=bool),
                    "traces": np.zeros((0, h))}
        res = simulate(self.plan, e[None, :], hardware=self.hardware)
        self.timing = res["timing"]
        spikes = res["spikes"][0]
        for z in spikes:
            self._count(z)
        self.last_spikes = spikes[-1].copy()
        return {"u": res["u"][0], "spikes": spikes, "traces": res["traces"][0]}

    def step(self, error: float) -> float:
        """One Lava step with the encoder fed `error`; returns the readout's u of this step,
        the answer to the error of `latency` steps before (0.0 while the pipeline fills)."""
        from backends.loihi_stub.graph import build

        e = float(error)
        if not np.isfinite(e):
            raise ValueError(f"error must be finite, got {e!r}")
        if self._graph is None:
            self._graph = build(self.plan, 1, source="host", hardware=self.hardware)
        g = self._graph
        if g._started:
            g.procs["encoder"].e_host.set(np.array([e]))
        else:
            g.procs["encoder"].e_host.init = np.array([e])
        g.run(1)
        rec = g.record()
        z_lat = max(self.plan.depth[p.name] for p in self.plan.by_role("hidden"))
        self._step_spikes.append(rec["z"][-1, 0].copy())
        # the hidden spikes answering an error arrive z_lat steps after it
        if g.steps_run > z_lat:
            self.last_spikes = self._step_spikes[-1]
            self._count(self.last_spikes)
        return float(rec["u"][-1, 0])

    def counters(self) -> dict[str, int]:
        return dict(self._total)

    def step_counters(self) -> dict[str, int]:
        return dict(self._last)

    def close(self) -> None:
        """Stop a live runtime (the one `step` starts); `reset` does it too."""
        self._close()

    def __del__(self) -> None:  # pragma: no cover - best effort at interpreter exit
        try:
            self._close()
        except Exception:
            pass

    # ------------------------------------------------------------------ internals

    def _close(self) -> None:
        if self._graph is not None:
            g, self._graph = self._graph, None
            g.stop()

    def _count(self, z: np.ndarray) -> None:
        from snnir.fixed import fixed_counts
        from snnir.reference import snn_counts

        n_edges, h, s = self.plan.n_inputs - 1, self.plan.n_hidden, int(np.sum(z))
        self._last = (snn_counts if self.mode == "float" else fixed_counts)(n_edges, h, s)
        for k, v in self._last.items():
            self._total[k] += v
