"""snnir: a small, versioned intermediate representation of evolved controllers.

One file kind holds the paper's SNN (position-coded input, LIF hidden layer, spike traces,
tanh readout), the ANN baseline and the PID baseline. `SPEC.md` beside this file is the exact
step semantics; `snnir.reference` executes it.

>>> import snnir
>>> net = snnir.from_genome("pid", [1.0, 0.1, 2.0])
>>> snnir.loads(snnir.dumps(net)) == net
True
"""

from snnir.errors import IRError
from snnir.genome import from_genome, layout, layout_of, to_genome
from snnir.network import (
    FORMAT,
    KINDS,
    VERSION,
    Network,
    ann,
    dumps,
    from_dict,
    load,
    loads,
    pid,
    save,
    snn,
    validate,
)
from snnir.nodes import (
    LIF,
    PAPER_EDGES,
    PID,
    REGISTRY,
    DenseTanh,
    LinearClamp,
    PositionEncoder,
    TanhReadout,
    Trace,
)

__all__ = [
    "FORMAT", "KINDS", "VERSION", "IRError", "Network", "ann", "dumps", "from_dict", "load",
    "loads", "pid", "save", "snn", "validate", "from_genome", "layout", "layout_of", "to_genome",
    "LIF", "PAPER_EDGES", "PID", "REGISTRY", "DenseTanh", "LinearClamp", "PositionEncoder",
    "TanhReadout", "Trace",
]
