"""Evolutionary training of the controllers with DEAP (the paper's protocol).

    >>> from evolve import EvolveConfig, run
    >>> res = run(EvolveConfig(controller="pid", populations=1, population=8,
    ...                        generations=2, engine="numpy"))
    >>> res.best_net.kind, res.fitness > 0
    ('pid', True)

`run(config, out_dir)` evolves and writes a run folder (FORMATS.md); `sweep(config, seeds,
out_dir)` does the same for several seeds; `--dask` / `dask=` spreads populations over a
cluster. Modules: `config` (settings), `toolbox` (DEAP toolbox and vectorized operators),
`ga` (the generation loop), `engines` (evaluator registry), `checkpoint`, `distributed`,
`runner`, `cli`.
"""

from __future__ import annotations

from typing import Any

__all__ = ["EvolveConfig", "Result", "run", "sweep", "robustness"]


def __getattr__(name: str) -> Any:   # lazy: `neuroblimp --help` must not import numpy
    if name == "EvolveConfig":
        from evolve.config import EvolveConfig

        return EvolveConfig
    if name in ("Result", "run", "sweep", "robustness"):
        from evolve import runner

        return getattr(runner, name)
    raise AttributeError(f"module 'evolve' has no attribute {name!r}")
