"""The PyTorch backend: batched evaluation and surrogate-gradient training through the loop.

- `compile(net)`: one network behind the controller protocol (reset / step / run /
  run_record / counters / step_counters), for `neuroblimp infer --backend torch`.
- `evaluate_population(layout, genomes, scenario, device=...)`:
  `snnir.episode.evaluate_population` as tensor operations, a whole population x all
  episodes at once, on CUDA when present (the CPU otherwise).
- `backends.torch.modules`: the IR's SNN, ANN and PID as batched `nn.Module`s with SPEC's
  exact semantics, and the spike / encoder surrogates.
- `backends.torch.train`: BPTT through the differentiable closed loop (`neuroblimp train`).
- `backends.torch.state_dict`: the authors' saved ANNs (`neuroblimp ir from-torch`).

torch is imported only when one of these is used (`nbcore.errors.require`), so that
nothing else in the project needs it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

#: IR node types this backend executes.
SUPPORTED = frozenset({"PositionEncoder", "LIF", "Trace", "TanhReadout", "DenseTanh",
                       "LinearClamp", "PID"})


def _torch() -> Any:
    from nbcore.errors import require

    return require("torch", "torch")


def compile(net: Any, *, device: Any = None, dtype: Any = None,  # noqa: A001 - entry point
            **_: Any) -> Any:
    """`net` as a `TorchController` (float64 on the CPU unless told otherwise)."""
    _torch()
    from backends.torch.controller import TorchController
    from backends.torch.episode import torch_dtype

    unsupported = [n.TYPE for n in getattr(net, "nodes", ()) if n.TYPE not in SUPPORTED]
    if unsupported or getattr(net, "FORMAT", "snnir") != "snnir":
        from nbcore.errors import UserError

        raise UserError(f"the torch backend runs float snnir networks; got "
                        f"{unsupported[0] if unsupported else getattr(net, 'FORMAT', '?')}")
    return TorchController(net, device=device, dtype=torch_dtype(dtype or "float64"))


def evaluate_population(layout: Any, genomes: Any, scenario: Any, *, per_episode: bool = False,
                        **options: Any) -> np.ndarray:
    """`snnir.episode.evaluate_population` on torch (the `torch` evolution engine; training
    extras included); `options`: `device`, `dtype`, `chunk` of `backends.torch.episode`."""
    _torch()
    from backends.torch.episode import evaluate_population as ev

    return ev(layout, genomes, scenario, per_episode=per_episode, **options)


__all__ = ["SUPPORTED", "compile", "evaluate_population"]
