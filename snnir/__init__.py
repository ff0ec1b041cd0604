"""snnir: a small, versioned intermediate representation of evolved controllers.

One file kind holds the paper's SNN (position-coded input, LIF hidden layer, spike traces,
tanh readout), the ANN baseline and the PID baseline. `SPEC.md` beside this file is the exact
step semantics; `snnir.reference` executes it.

>>> import snnir
>>> net = snnir.from_genome("pid", [1.0, 0.1, 2.0])
>>> snnir.loads(snnir.dumps(net)) == net
True
"""

from typing import Any

# Names resolved on first use (PEP 562), so that `neuroblimp --help` does not import numpy:
# it matters on a Pi Zero.
_LAZY = {
    "IRError": "snnir.errors",
    **dict.fromkeys(("from_genome", "layout", "layout_of", "to_genome"), "snnir.genome"),
    **dict.fromkeys(("FORMAT", "KINDS", "VERSION", "Network", "ann", "dumps", "from_dict",
                     "loads", "pid", "save", "snn", "validate"), "snnir.network"),
    "load": "snnir.loader",
    **dict.fromkeys(("LIF", "PAPER_EDGES", "PID", "REGISTRY", "DenseTanh", "LinearClamp",
                     "PositionEncoder", "TanhReadout", "Trace"), "snnir.nodes"),
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'snnir' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
