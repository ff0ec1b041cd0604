"""The plant evolution trains on: `blimp.model`'s default or plant.json, and its randomization.

Everything evolve knows about the blimp goes through these functions, so that the plant model
can change in one place. Evaluators take a `snnir.episode.LinearPlant` (input in volts).
"""

from __future__ import annotations

import os
from typing import Any

from nbcore.errors import UserError
from snnir.episode import LinearPlant

#: Fallback when `blimp.model` is not importable: its default 5 Hz plant, in volts.
_FALLBACK = LinearPlant(-1.942617, 0.943260, -0.014989, 0.020243, 0.2)


def resolve_plant(spec: Any = None) -> LinearPlant:
    """The plant of a config: None (default), a plant.json path, a `blimp.model.Plant`, a
    `LinearPlant` or a dict of its fields."""
    if isinstance(spec, LinearPlant):
        return spec
    if isinstance(spec, dict):
        try:
            return LinearPlant(**{k: float(spec[k]) for k in ("d1", "d2", "n1", "n2", "dt")})
        except (KeyError, TypeError, ValueError):
            raise UserError("a plant setting needs numbers d1, d2, n1, n2, dt") from None
    if spec is None or isinstance(spec, (str, os.PathLike)):
        try:
            from blimp import model
        except ImportError:
            if spec is None:
                return _FALLBACK
            raise UserError("--plant needs blimp.model, which is not installed") from None
        return model.load_plant(spec).linear()
    if hasattr(spec, "linear"):
        return spec.linear()
    raise UserError(f"cannot use {type(spec).__name__} as a plant")


def plant_dict(plant: LinearPlant) -> dict[str, float]:
    return {"d1": plant.d1, "d2": plant.d2, "n1": plant.n1, "n2": plant.n2, "dt": plant.dt}


def randomized(plant: LinearPlant, pct: float, seed: int, n: int = 1) -> list[LinearPlant]:
    """`n` plants whose continuous parameters (gain, time constants, zero) are perturbed by
    +-pct % around `plant` (blimp.model's domain randomization), discretized at plant.dt."""
    if pct == 0:
        return [plant] * n
    from blimp import model

    base = model.ContinuousModel.from_plant(
        model.Plant(plant.d1, plant.d2, plant.n1, plant.n2, plant.dt, input_unit="V"))
    return [p.linear() for p in model.randomized_plants(n, pct, seed, base=base, dt=plant.dt,
                                                        unit="V")]
