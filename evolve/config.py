"""The settings of one evolution run, and what of them defines its result.

`EvolveConfig` holds every knob of the paper's protocol (defaults: the paper's) and of the
"beyond the paper" options. `settings()` is the JSON dict that defines the result: a
checkpoint stores it and `--resume` refuses to continue with a different one. Execution
choices that cannot change the result (dask, progress display, checkpoint cadence) are kept out
of it.
"""

from __future__ import annotations

import dataclasses
import numbers
from dataclasses import dataclass, field
from typing import Any

from nbcore.errors import UserError

CONTROLLERS = ("snn", "ann", "pid")

#: Fields of `EvolveConfig` that do not change the result (not compared on resume).
EXECUTION_FIELDS = frozenset({"checkpoint_every", "robustness"})


@dataclass(frozen=True)
class EvolveConfig:
    """One run of the paper's evolutionary protocol (defaults: the paper's)."""

    controller: str = "snn"          # snn | ann | pid
    populations: int = 5             # independent populations
    population: int = 100            # N
    generations: int = 300           # selection + mutation rounds after generation 0
    tournament: int = 4              # M aspirants per tournament
    p_individual: float = 0.4        # probability that an individual is mutated
    p_gene: float = 0.6              # probability that a gene of a mutated individual is
    hof_size: int = 5                # hall of fame per population, across generations
    final_episodes: int = 5          # re-evaluation episodes after the last generation
    noise: float = 0.1               # std of the Gaussian radar noise [m]
    n_setpoints: int = 10            # set-points per training episode
    hold_s: float = 15.0             # seconds each set-point is held
    seed: int = 0
    engine: str = "auto"             # evaluator (evolve.engines.ENGINES), resolved on run
    plant: Any = None                # None (blimp.model default), a plant.json path, a
                                     # blimp.model.Plant, a LinearPlant or its dict
    randomize_plant: float = 0.0     # +-% on the continuous plant parameters, per generation
    sensor_delay: int = 0            # radar delay in control steps during training
    dropout: float = 0.0             # probability that a radar reading is lost (held)
    checkpoint_every: int = 25       # K generations between checkpoints (0: none)
    robustness: int = 0              # report RMSAE on this many randomized plants (0: no)
    hidden: Any = None               # network sizes (None: the paper's 10-5-1 / 1-3-2-1)
    extra: dict[str, Any] = field(default_factory=dict)  # free-form, recorded in run.json

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        if self.controller not in CONTROLLERS:
            raise UserError(f"unknown controller {self.controller!r} "
                            f"(expected {', '.join(CONTROLLERS)})")
        for name, low in (("populations", 1), ("population", 2), ("generations", 0),
                          ("tournament", 1), ("hof_size", 1), ("final_episodes", 1),
                          ("n_setpoints", 1), ("sensor_delay", 0), ("checkpoint_every", 0),
                          ("robustness", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < low:
                raise UserError(f"{name.replace('_', '-')} must be an integer >= {low}, "
                                f"got {v!r}")
            object.__setattr__(self, name, int(v))
        for name in ("p_individual", "p_gene", "dropout"):
            v = getattr(self, name)
            if not 0.0 <= float(v) <= 1.0:
                raise UserError(f"{name.replace('_', '-')} must be in [0, 1], got {v!r}")
        if self.dropout >= 1.0:
            raise UserError("dropout must be below 1 (every reading lost)")
        if not float(self.noise) >= 0.0:
            raise UserError(f"noise must be >= 0 m, got {self.noise!r}")
        if not float(self.hold_s) > 0.0:
            raise UserError(f"hold must be > 0 s, got {self.hold_s!r}")
        if not 0.0 <= float(self.randomize_plant) < 100.0:
            raise UserError(f"randomize-plant must be in [0, 100) %, got {self.randomize_plant}")
        if (not isinstance(self.seed, numbers.Integral) or isinstance(self.seed, bool)
                or self.seed < 0):
            raise UserError(f"seed must be a non-negative integer, got {self.seed!r}")
        object.__setattr__(self, "seed", int(self.seed))

    def replace(self, **changes: Any) -> EvolveConfig:
        return dataclasses.replace(self, **changes)

    def settings(self, *, engine: str | None = None, plant: Any = None) -> dict[str, Any]:
        """The JSON dict that defines the result (what `--resume` compares)."""
        from evolve.plants import plant_dict, resolve_plant

        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            if f.name in EXECUTION_FIELDS or f.name == "extra":
                continue
            v = getattr(self, f.name)
            if f.name == "plant":
                v = plant_dict(plant if plant is not None else resolve_plant(v))
            elif f.name == "engine":
                v = engine if engine is not None else v
            elif f.name == "hidden" and v is not None:
                v = list(v) if isinstance(v, (list, tuple)) else int(v)
            elif isinstance(v, float):
                v = float(v)
            out[f.name] = v
        return out

    @classmethod
    def from_settings(cls, settings: dict[str, Any], **execution: Any) -> EvolveConfig:
        """The config a checkpoint's settings describe (plus execution-only fields)."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(settings) - names)
        if unknown:
            raise UserError(f"unknown setting(s) {', '.join(unknown)}")
        kw = dict(settings)
        if isinstance(kw.get("hidden"), list):
            kw["hidden"] = tuple(kw["hidden"])
        kw.update(execution)
        return cls(**kw)


def diff_settings(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """Names of the settings whose values differ (for a one-line resume error)."""
    keys = sorted(set(old) | set(new))
    return [k for k in keys if old.get(k) != new.get(k)]
