"""The ablation of issue 14: the paper's GA, each lever, the default recipe, and SNN / ANN / PID
under the same recipe, scored the same way (`bench/control_research.py`'s `score`).

    .venv/bin/python bench/control.py --seeds 0 1 2 3 4 --out bench/results/control.json
    .venv/bin/python bench/control.py --table bench/results/control.json   (markdown)

Every row is one `evolve.run` of an `EvolveConfig` (`ROWS`: the paper preset, then levers
from `evolve.config.RECIPE`), so it is what `neuroblimp evolve` does with those flags. The
flight world trains on the engine "flight-jit" registered here: the compiled numba twin of
`snnir.flight` (`bench/flight_jit.py`, equal to the numpy model to 1e-9) for flight scenarios
and the Rust evaluator for SPEC's; with the Rust engine's own "flight" feature `--engine auto`
takes that instead.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

if sys.path and os.path.abspath(sys.path[0]) == os.path.dirname(os.path.abspath(__file__)):
    sys.path.pop(0)
sys.path.append(os.path.dirname(os.path.abspath(__file__)))   # flight_jit, control_research

import numpy as np  # noqa: E402

ENGINE = "flight-jit"


def jit_evaluate(layout: Any, genomes: Any, scenario: Any) -> np.ndarray:
    """The engine "flight-jit": flight scenarios on the numba twin, SPEC's on Rust."""
    if scenario.flight is None:
        from backends.cpu import evaluate_population

        return evaluate_population(layout, genomes, scenario)
    import flight_jit

    opts: dict[str, Any] = {}
    if layout.kind == "snn":
        opts = {"edges": layout.edges, "hidden": layout.hidden[0]}
    elif layout.kind == "ann":
        opts = {"hidden": layout.hidden}
    return flight_jit.evaluate(layout.kind, genomes, scenario.flight, scenario.references,
                               scenario.seed, effort=scenario.effort, **opts)


def register() -> None:
    from evolve.engines import register_engine

    register_engine(ENGINE, jit_evaluate, ("flight", "effort"))
