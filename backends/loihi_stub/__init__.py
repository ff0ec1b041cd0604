"""The Lava backend: an SNN compiled into a lava-nc 0.10 process graph, simulated on CPU in
floating point (`lava`) or bit-accurate fixed point (`lava-fixed`); Loihi 2 hardware when
Intel's lava-loihi extension is installed (otherwise one clear error: this is the stub).

    compile(net, mode="float" | "fixed", hardware=False) -> LavaController
                                                      (executors lava, lava-fixed)
    lower(net_or_nets, mode) -> GraphPlan             (the passes: no Lava import)
    backends.loihi_stub.export.write_target(net, out) (`neuroblimp compile --target lava`)

Importing this package does not import Lava; building or running a graph does, through
`nbcore.errors.require("lava", "lava")`. See README.md beside this file for the graph,
its latency and which parts sit on Loihi's neuro-cores and which on its embedded CPU.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from nbcore.errors import UserError

MODES = ("float", "fixed")

#: IR node types this backend compiles.
SUPPORTED: frozenset[str] = frozenset(("PositionEncoder", "LIF", "Trace", "TanhReadout"))

__all__ = ["MODES", "SUPPORTED", "compile", "lower", "quantized"]


def quantized(net: Any) -> Any:
    """The quantized IR of `net` (itself when it already is one)."""
    from snnir.quantize import QuantizedNetwork, quantize

    if isinstance(net, QuantizedNetwork):
        return net
    _check_snn(net)
    return quantize(net)


def _check_snn(net: Any) -> None:
    kind = getattr(net, "kind", None)
    if kind != "snn":
        raise UserError(f"the Lava backend compiles SNNs only, not {kind!r} networks "
                        f"(the ANN and PID baselines have no spiking form)")


def lower(nets: Any, mode: str = "float") -> Any:
    """The `GraphPlan` of one network or of several side by side (no Lava import)."""
    from backends.loihi_stub.passes import lower_fixed, lower_float

    if mode not in MODES:
        raise UserError(f"unknown mode {mode!r} (expected float or fixed)")
    group = list(nets) if isinstance(nets, Sequence) else [nets]
    if mode == "fixed":
        return lower_fixed([quantized(n) for n in group])
    for n in group:
        if getattr(n, "FORMAT", "snnir") != "snnir":
            raise UserError("a quantized (snnir-fixed) network runs only in fixed mode "
                            "(--backend lava-fixed)")
        _check_snn(n)
    return lower_float(group)


def compile(net: Any, mode: str = "float", *, hardware: bool = False,  # noqa: A001
            **_: Any) -> Any:
    """The Lava controller of `net` (a float SNN; fixed mode also takes a quantized one).

    `hardware=True` builds for `Loihi2HwCfg`: it needs lava-loihi and raises a one-line
    `UserError` without it."""
    from backends.loihi_stub.lava_import import require_lava

    require_lava()
    plan = lower(net, mode)
    if hardware:
        from backends.loihi_stub.graph import LOIHI_NOT_INSTALLED, lava_loihi_available

        if not lava_loihi_available():
            raise UserError(LOIHI_NOT_INSTALLED)
    from backends.loihi_stub.controller import LavaController

    return LavaController(plan, net, mode, hardware=hardware)
