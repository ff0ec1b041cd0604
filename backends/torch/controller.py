"""One IR network behind the controller protocol, executed by the torch modules."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from backends.torch.modules import Population, check_valid, from_networks
from snnir.network import Network
from snnir.reference import COUNTERS, PID_COUNTS, ann_counts, snn_counts


class TorchController:
    """reset / step / run / run_record / counters / step_counters, as `snnir.reference`."""

    backend = "torch"
    latency = 0  # steps between an error and the u it produces

    def __init__(self, net: Network, *, device: Any = None,
                 dtype: torch.dtype = torch.float64) -> None:
        self.net = net
        self.device = torch.device(device) if device is not None else torch.device("cpu")
        self.module: Population = from_networks([net], dtype=dtype, device=self.device)
        check_valid(net.kind, self.module)
        self._params = self.module.prepare()
        if net.kind == "snn":
            self._n_edges = int(net.nodes[0].edges.shape[0])
            self._h = int(net.nodes[1].n_out)
        self._fixed = (ann_counts(net) if net.kind == "ann" else
                       dict(PID_COUNTS) if net.kind == "pid" else None)
        self.reset()

    def reset(self) -> None:
        self._state = self.module.initial_state(1)
        self._total = dict.fromkeys(COUNTERS, 0)
        self._last = dict.fromkeys(COUNTERS, 0)
        self.last_spikes: np.ndarray | None = None

    def step(self, error: float) -> float:
        e = float(error)
        if not np.isfinite(e):
            raise ValueError(f"error must be finite, got {e!r}")
        et = torch.tensor([[e]], dtype=self.module.genome.dtype, device=self.device)
        with torch.no_grad():
            u, self._state = self.module.step(self._params, self._state, et)
        if self.net.kind == "snn":
            spikes = self.module.last_spikes  # set by every SNN step
            self.last_spikes = None if spikes is None else spikes[0, 0].cpu().numpy().copy()
            n_spikes = 0 if self.last_spikes is None else int(self.last_spikes.sum())
            self._last = snn_counts(self._n_edges, self._h, n_spikes)
        else:
            self._last = dict(self._fixed)  # type: ignore[arg-type]
        for k, v in self._last.items():
            self._total[k] += v
        return float(u[0, 0])

    def run(self, errors: Any) -> np.ndarray:
        return np.array([self.step(e) for e in np.asarray(errors, dtype=np.float64).ravel()])

    def run_record(self, errors: Any) -> dict[str, np.ndarray]:
        """u per step, and for an SNN the hidden spikes per step (T, H) as booleans."""
        us, spikes = [], []
        for e in np.asarray(errors, dtype=np.float64).ravel():
            us.append(self.step(e))
            if self.last_spikes is not None:
                spikes.append(self.last_spikes)
        out = {"u": np.array(us)}
        if spikes:
            out["spikes"] = np.array(spikes, dtype=bool)
        return out

    def counters(self) -> dict[str, int]:
        return dict(self._total)

    def step_counters(self) -> dict[str, int]:
        return dict(self._last)
