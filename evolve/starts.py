"""Where a search starts (`--init`): random, a template (snn, `--template`) or a network file.

A start is a genome of the run's layout; a file whose network has another layout (kind,
encoder edges, hidden sizes) is refused in one line, since its genes would mean something
else. The GA starts from it plus mutants, CMA-ES takes it as the mean (`--sigma0`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nbcore.errors import UserError


def start_network(config: Any, layout: Any) -> Any:
    """The network `config.init` names, or None for a random start."""
    if config.init == "random":
        return None
    if config.init == "template":
        from snnir.templates import from_gains

        return from_gains(config.template, layout.edges, layout.hidden[0], {},
                          u_max=layout.u_max, dt=layout.dt)
    import snnir

    try:
        return snnir.load(config.init)
    except FileNotFoundError:
        raise UserError("no such network file (--init random|template|FILE)",
                        where=str(config.init)) from None


def start_genome(config: Any, layout: Any) -> np.ndarray | None:
    """The start's genome in `layout` (clipped to the search domains), or None (random)."""
    net = start_network(config, layout)
    if net is None:
        return None
    from snnir.genome import layout_of, to_genome

    have = layout_of(net)
    if (have.kind, tuple(have.edges), tuple(have.hidden)) != (layout.kind, tuple(layout.edges),
                                                              tuple(layout.hidden)):
        def show(lay: Any) -> str:
            if lay.kind == "snn":
                return f"snn edges {list(lay.edges)} H {lay.hidden[0]}"
            return f"{lay.kind} hidden {list(lay.hidden)}"

        raise UserError(f"--init network does not match the run's layout: it is "
                        f"{show(have)}, the run {show(layout)} (set --edges/--hidden)",
                        where=str(config.init))
    return np.clip(to_genome(net), layout.low, layout.high)
