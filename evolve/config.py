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
OPTIMIZERS = ("ga", "cmaes")
WORLDS = ("spec", "flight")
PRESETS = ("paper", "recipe")

#: Named encoder edge sets (`--edges NAME`) [m]
EDGE_SETS: dict[str, tuple[float, ...]] = {
    "paper": (-0.4, -0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3, 0.4),
    "wide": (-1.6, -0.8, -0.4, -0.2, 0.0, 0.2, 0.4, 0.8, 1.6),
    "fine": (-1.6, -0.8, -0.4, -0.2, -0.1, -0.05, 0.0, 0.05, 0.1, 0.2, 0.4, 0.8, 1.6),
    # 2.5 cm steps at the set-point, 0.4 m at 1.6 m: the recipe's (one threshold per level)
    "dense": (-1.6, -1.2, -0.8, -0.6, -0.4, -0.3, -0.2, -0.15, -0.1, -0.05, -0.025, 0.0,
              0.025, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.6, 0.8, 1.2, 1.6),
}

#: The settings added after 0.1 and their paper values: a checkpoint or run.json without them
#: is the paper preset (`upgrade_settings`)
ADDED_SETTINGS: dict[str, Any] = {
    "preset": "paper", "optimizer": "ga", "init": "random", "sigma0": 0.2,
    "setpoint_range": [0.0, 3.0], "edges": None, "effort": 0.0, "world": "spec",
    "train_episodes": 1, "template": "pd", "space": "genome",
}

#: The default preset `recipe`: the PID-template SNN (PD trace pairs and integrators on the
#: dense encoder) whose gains CMA-ES tunes in the flight world (`fly --sim`'s), with a guarded
#: final choice; for ann/pid CMA-ES over the genome from a random start. Every field not
#: named here is the paper's.
RECIPE: dict[str, Any] = {
    "optimizer": "cmaes", "init": "template", "template": "pid", "space": "gains",
    "world": "flight", "populations": 1, "population": 16, "generations": 40, "hold_s": 60.0,
    "n_setpoints": 5, "setpoint_range": (0.5, 3.0), "edges": "dense", "hidden": 50,
    "train_episodes": 4, "sigma0": 0.2, "final_episodes": 8,
}


def preset_config(preset: str, controller: str = "snn", **given: Any) -> EvolveConfig:
    """The config of `preset` for `controller`, single settings in `given` overriding it."""
    if preset not in PRESETS:
        raise UserError(f"unknown preset {preset!r} (expected {', '.join(PRESETS)})")
    kw: dict[str, Any] = {}
    if preset == "recipe":
        kw = dict(RECIPE)
        if controller != "snn":      # the template, its gains and its encoder are the SNN's
            kw.update(init="random", sigma0=0.2, edges=None, hidden=None, template="pd",
                      space="genome", population=24, generations=60)
    kw.update(given)
    if "space" not in given and (kw.get("optimizer") != "cmaes" or kw.get("init") != "template"):
        kw["space"] = "genome"       # another start or the GA: the genome is what is searched
    if kw.get("optimizer") == "cmaes" and "populations" not in given:
        kw["populations"] = 1        # one search per seed
    return EvolveConfig(preset=preset, controller=controller, **kw)


def upgrade_settings(saved: dict[str, Any]) -> dict[str, Any]:
    """A checkpoint's settings with the keys added after 0.1 filled in as the paper's."""
    out = {**ADDED_SETTINGS, **saved}
    if out.get("edges") is None and out.get("controller", "snn") == "snn":
        out["edges"] = list(EDGE_SETS["paper"])
    return out


def resolve_edges(edges: Any) -> tuple[float, ...] | None:
    """None, a name of `EDGE_SETS`, or a sequence / comma-separated string of edges [m]."""
    if edges is None:
        return None
    if isinstance(edges, str):
        if edges in EDGE_SETS:
            return EDGE_SETS[edges]
        try:
            edges = [float(x) for x in edges.split(",") if x.strip()]
        except ValueError:
            raise UserError(f"edges must be paper, wide, fine, dense or numbers separated by "
                            f"commas, got {edges!r}") from None
    try:
        e = tuple(float(x) for x in edges)
    except (TypeError, ValueError):
        raise UserError(f"edges must be numbers, got {edges!r}") from None
    if len(e) < 1 or any(b <= a for a, b in zip(e, e[1:])) or not all(map(_finite, e)):
        raise UserError(f"edges must be finite and strictly increasing, got {list(e)}")
    return e


def _finite(x: float) -> bool:
    return x == x and abs(x) != float("inf")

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
    preset: str = "paper"            # the preset these settings came from (a label)
    optimizer: str = "ga"            # ga (the paper's) | cmaes (evolve.cmaes)
    init: str = "random"             # random | template (snn: --template) | a network file
    sigma0: float = 0.2              # cmaes: initial step, a share of each gene's domain
    setpoint_range: Any = (0.0, 3.0)  # training set-points uniform in [low, high] m
    edges: Any = None                # encoder edges (None: the paper's), a name or a list
    effort: float = 0.0              # fitness + effort * TV(u) / T (RMSAE reported alone too)
    world: str = "spec"              # spec (SPEC's episode) | flight (snnir.flight)
    train_episodes: int = 1          # training episodes per generation (fresh each one)
    template: str = "pd"             # --init template's law (snnir.templates.KINDS)
    space: str = "genome"            # cmaes: what it searches (evolve.space.SPACES)
    extra: dict[str, Any] = field(default_factory=dict)  # free-form, recorded in run.json

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        for name, allowed in (("optimizer", OPTIMIZERS), ("world", WORLDS),
                              ("preset", PRESETS)):
            if getattr(self, name) not in allowed:
                raise UserError(f"unknown {name} {getattr(self, name)!r} "
                                f"(expected {', '.join(allowed)})")
        if self.controller != "snn" and self.edges is not None:
            raise UserError(f"a {self.controller} has no encoder edges (--edges is for snn)")
        object.__setattr__(self, "edges", resolve_edges(self.edges))
        if self.init == "template" and self.controller != "snn":
            raise UserError(f"--init template is for snn only, not {self.controller}")
        from evolve.space import SPACES
        from snnir.templates import KINDS, min_hidden

        if self.template not in KINDS:
            raise UserError(f"unknown template {self.template!r} (expected {', '.join(KINDS)})")
        if self.space not in SPACES:
            raise UserError(f"unknown space {self.space!r} (expected {', '.join(SPACES)})")
        if self.space == "gains" and (self.optimizer != "cmaes" or self.init != "template"):
            raise UserError("--space gains searches the template's gains: it needs "
                            "--optimizer cmaes and --init template")
        h = self.hidden if self.hidden is not None else 5
        if (self.init == "template" and isinstance(h, numbers.Integral)
                and h < min_hidden(self.template)):
            raise UserError(f"a {self.template} template needs --hidden >= "
                            f"{min_hidden(self.template)}, got {h}")
        try:
            lo, hi = (float(v) for v in self.setpoint_range)
        except (TypeError, ValueError):
            raise UserError(f"setpoint-range must be two numbers LOW HIGH, got "
                            f"{self.setpoint_range!r}") from None
        if not (_finite(lo) and _finite(hi) and lo <= hi):
            raise UserError(f"setpoint-range needs LOW <= HIGH, got {lo} {hi}")
        object.__setattr__(self, "setpoint_range", (lo, hi))
        if not (_finite(float(self.effort)) and float(self.effort) >= 0):
            raise UserError(f"effort must be >= 0, got {self.effort!r}")
        if not (_finite(float(self.sigma0)) and float(self.sigma0) > 0):
            raise UserError(f"sigma0 must be > 0, got {self.sigma0!r}")
        if self.world == "flight" and (self.sensor_delay or self.dropout):
            raise UserError("--sensor-delay and --dropout are SPEC-episode options; the flight "
                            "world has its own radar timing and dropouts")
        if self.controller not in CONTROLLERS:
            raise UserError(f"unknown controller {self.controller!r} "
                            f"(expected {', '.join(CONTROLLERS)})")
        for name, low in (("populations", 1), ("population", 2), ("generations", 0),
                          ("tournament", 1), ("hof_size", 1), ("final_episodes", 1),
                          ("n_setpoints", 1), ("sensor_delay", 0), ("checkpoint_every", 0),
                          ("robustness", 0), ("train_episodes", 1)):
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

    @property
    def needs(self) -> frozenset[str]:
        """The engine features this run uses (`evolve.engines.Engine.features`)."""
        return frozenset(k for k, on in (("delay", self.sensor_delay > 0),
                                         ("dropout", self.dropout > 0),
                                         ("flight", self.world == "flight"),
                                         ("effort", self.effort > 0)) if on)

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
            elif f.name == "edges":
                v = list(v) if v is not None else (list(EDGE_SETS["paper"])
                                                    if self.controller == "snn" else None)
            elif f.name == "setpoint_range":
                v = [float(x) for x in v]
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
        kw = upgrade_settings(settings)
        if isinstance(kw.get("hidden"), list):
            kw["hidden"] = tuple(kw["hidden"])
        kw.update(execution)
        return cls(**kw)


def diff_settings(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """Names of the settings whose values differ (for a one-line resume error)."""
    keys = sorted(set(old) | set(new))
    return [k for k in keys if old.get(k) != new.get(k)]
