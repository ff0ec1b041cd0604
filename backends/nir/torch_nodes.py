"""Torch modules that step NIR's neuron nodes, for `nirtorch.nir_to_torch` (nirtorch >= 2).

nirtorch 2.6 wires a NIR graph into a `torch.fx.GraphModule` but maps no neuron node itself (its
default map has Linear, Affine, conv, pool and flatten only, and its Affine leaves the bias
unset). `node_map(dt)` fills that in from NIR's definitions, each node the forward-Euler step of
`dt` (snnir/SPEC.md, section 11), through nirtorch's public argument:

    import nirtorch
    from backends.nir.torch_nodes import node_map
    module = nirtorch.nir_to_torch(graph, node_map(dt), dtype=torch.float64)
    y, state = module(x)            # then: y, state = module(x, state), one call per step

Every neuron module takes `(x, state)` and returns `(y, state)` (the state is None after a
reset); a spiking one keeps its last spikes in `.z` (`module.lif.z`).
"""

from __future__ import annotations

from typing import Any, Callable

from nbcore.errors import require


def node_map(dt: float) -> dict[Any, Callable[[Any], Any]]:
    """nirtorch node map for LIF, IF, LI, I, Scale, Threshold and Affine (bias set)."""
    torch = require("torch", "torch")
    nir = require("nir", "nir")

    def t(x: Any) -> Any:
        return torch.as_tensor(x, dtype=torch.float64)

    class Neuron(torch.nn.Module):  # type: ignore[misc]
        """LIF, IF, LI or I: the Euler step of dt; LIF and IF spike on `v > v_threshold`."""

        def __init__(self, node: Any) -> None:
            super().__init__()
            kind = type(node).__name__
            self.spiking = kind in ("LIF", "IF")
            self.leaky = kind in ("LIF", "LI")
            self.register_buffer("r", t(node.r))
            self.register_buffer("tau", t(node.tau) if self.leaky else t(1.0))
            self.register_buffer("v_leak", t(node.v_leak) if self.leaky else t(0.0))
            self.register_buffer("v_th", t(node.v_threshold) if self.spiking else t(0.0))
            self.register_buffer("v_reset", t(node.v_reset) if self.spiking else t(0.0))

        def forward(self, x: Any, state: Any = None) -> tuple[Any, Any]:
            v = torch.zeros_like(x) if state is None else state
            if self.leaky:
                v = v + dt / self.tau * ((self.v_leak - v) + self.r * x)
            else:
                v = v + dt * self.r * x
            if not self.spiking:
                return v, v
            z = v > self.v_th
            self.z = z          # the last step's spikes, for a caller that records them
            return z.to(x.dtype), torch.where(z, self.v_reset.to(x.dtype), v)

    class Scale(torch.nn.Module):  # type: ignore[misc]
        def __init__(self, node: Any) -> None:
            super().__init__()
            self.register_buffer("s", t(node.scale))

        def forward(self, x: Any) -> Any:
            return self.s * x

    class Threshold(torch.nn.Module):  # type: ignore[misc]
        def __init__(self, node: Any) -> None:
            super().__init__()
            self.register_buffer("th", t(node.threshold))

        def forward(self, x: Any) -> Any:
            return (x > self.th).to(x.dtype)

    def affine(node: Any) -> Any:
        m = torch.nn.Linear(node.weight.shape[1], node.weight.shape[0], bias=True)
        m.weight.data = t(node.weight)
        m.bias.data = t(node.bias)
        return m

    return {nir.LIF: Neuron, nir.IF: Neuron, nir.LI: Neuron, nir.I: Neuron, nir.Scale: Scale,
            nir.Threshold: Threshold, nir.Affine: affine}
