"""One IR network behind the controller protocol, executed by the torch modules."""

from __future__ import annotations

from typing import Any

import torch

from backends.torch.modules import Population, check_valid, from_networks
from snnir.network import Network
from snnir.protocol import StepController, check_error
from snnir.reference import PID_COUNTS, ann_counts, snn_counts


class TorchController(StepController):
    """reset / step / run / run_record / counters / step_counters, as `snnir.reference`."""

    backend = "torch"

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
        self.reset_counters()

    def step(self, error: float) -> float:
        e = check_error(error)
        et = torch.tensor([[e]], dtype=self.module.genome.dtype, device=self.device)
        with torch.no_grad():
            u, self._state = self.module.step(self._params, self._state, et)
        if self.net.kind == "snn":
            spikes = self.module.last_spikes  # set by every SNN step
            self.last_spikes = None if spikes is None else spikes[0, 0].cpu().numpy().copy()
            n_spikes = 0 if self.last_spikes is None else int(self.last_spikes.sum())
            self.count(snn_counts(self._n_edges, self._h, n_spikes))
        else:
            self.count(dict(self._fixed))  # type: ignore[arg-type]
        return float(u[0, 0])

