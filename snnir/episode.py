"""SPEC's closed-loop episode, executed by the reference: controller, linear plant, noise.

    h_0 = h_{-1} = 0,  u_{-1} = u_{-2} = 0
    m_k     = h_{k-delay} + n_k                         n_k = std * gauss(seed, episode, k)
    m_k     = m_{k-1}  where dropout[r, k] (k > 0)      (the last reading is held)
    e_k     = h_ref[k] - m_k
    u_k     = controller(e_k)
    h_{k+1} = -d1 h_k - d2 h_{k-1} + n1 u_k + n2 u_{k-1}
    RMSAE   = sqrt(mean_k (h_ref[k] - h_k)^2),  k = 0 .. T-1;  +inf if some h_k is not finite

A `Scenario` is what the episodes are (plant, references, noise, and the training extras
delay and dropout, off by default); `references[R, T]` is R separate episodes (controllers
reset between them), and the fitness of a network is its mean RMSAE over them. Every
population evaluator (this one, `backends.cpu`, `backends.torch`) takes a genome `Layout`,
the genomes and a `Scenario`, and gives the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from snnir.genome import Layout
from snnir.network import Network
from snnir.noise import episode_noise
from snnir.paper import (
    DT,
    PAPER_HOLD_S,
    PAPER_WAYPOINTS,
    SETPOINT_RANGE,
    TRAIN_HOLD_S,
    TRAIN_SETPOINTS,
)
from snnir.reference import Batch

if TYPE_CHECKING:
    from snnir.flight import FlightModel


@dataclass(frozen=True)
class LinearPlant:
    """h_k = -d1 h_{k-1} - d2 h_{k-2} + n1 u_{k-1} + n2 u_{k-2}, one step per dt seconds."""

    d1: float
    d2: float
    n1: float
    n2: float
    dt: float = DT

    def step(self, h: Any, h_prev: Any, u: Any, u_prev: Any) -> Any:
        """h_{k+1} from (h_k, h_{k-1}, u_k, u_{k-1}), in SPEC's order of operations."""
        return -self.d1 * h - self.d2 * h_prev + self.n1 * u + self.n2 * u_prev

    @property
    def coefficients(self) -> tuple[float, float, float, float]:
        return (float(self.d1), float(self.d2), float(self.n1), float(self.n2))

    @classmethod
    def double_integrator(cls, a1: float, a2: float, dt: float = DT) -> LinearPlant:
        """The paper's eq. (8): h = (a1 z^-1 + a2 z^-2) / (1 - 2 z^-1 + z^-2) u."""
        return cls(-2.0, 1.0, a1, a2, dt)


def as_references(references: Any) -> np.ndarray:
    r = np.asarray(references, dtype=np.float64)
    if r.ndim == 1:
        r = r[None, :]
    if r.ndim != 2 or r.shape[1] == 0:
        raise ValueError(f"references must be (episodes, steps), got shape {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ValueError("references must be finite")
    return r


@dataclass(frozen=True)
class Scenario:
    """The episodes a population is scored on.

    SPEC section 5's episode: `plant`, `references` (R, T) and the measurement noise
    (`noise_std` times SPEC section 6's Gaussian for `seed`); the training extras `delay`
    (radar delay in steps) and `dropout` (an (R, T) mask of lost readings, the last one held)
    are off by default. Or the flight model's episode (SPEC section 5b, `Scenario.of_flight`):
    `flight` is the world of `fly --sim` (fine plant, radar frames, filter, supervisor,
    actuator; it carries its own noise and start altitude), `references` (R, K) are the
    set-points at the ticks 1 .. K, and `plant` is None. In both, `effort` > 0 adds
    `effort * TV(u) / T` (the mean absolute change of u per step, V) to each episode's
    RMSAE. An evaluator that lacks a feature in use refuses the scenario (`extras`)."""

    plant: LinearPlant | None
    references: np.ndarray
    noise_std: float = 0.0
    seed: int = 0
    delay: int = 0
    dropout: np.ndarray | None = field(default=None, repr=False)
    flight: FlightModel | None = None
    effort: float = 0.0

    @classmethod
    def of_flight(cls, model: FlightModel, references: Any, seed: int = 0, *,
                  effort: float = 0.0) -> Scenario:
        """The flight model's episodes (SPEC section 5b) on `references` (R, K)."""
        return cls(None, references, 0.0, seed, flight=model, effort=effort)

    def __post_init__(self) -> None:
        refs = as_references(self.references)
        object.__setattr__(self, "references", refs)
        if (self.plant is None) == (self.flight is None):
            raise ValueError("a scenario has a plant (SPEC's episode) or a flight model, "
                             "not both or neither")
        if self.flight is not None and (self.noise_std or self.delay or
                                        self.dropout is not None):
            raise ValueError("a flight scenario carries its noise and dropouts in its "
                             "FlightModel; noise_std, delay and dropout are for SPEC's episode")
        if not (np.isfinite(self.effort) and self.effort >= 0):
            raise ValueError(f"effort must be finite and >= 0, got {self.effort!r}")
        if not (np.isfinite(self.noise_std) and self.noise_std >= 0):
            raise ValueError(f"noise_std must be finite and >= 0, got {self.noise_std!r}")
        if int(self.delay) != self.delay or self.delay < 0:
            raise ValueError(f"delay must be a whole number of steps >= 0, got {self.delay!r}")
        object.__setattr__(self, "delay", int(self.delay))
        if self.dropout is not None:
            mask = np.asarray(self.dropout, dtype=bool)
            if mask.shape != refs.shape:
                raise ValueError(f"dropout mask shape {mask.shape} != references {refs.shape}")
            object.__setattr__(self, "dropout", mask if mask.any() else None)

    @property
    def n_episodes(self) -> int:
        return int(self.references.shape[0])

    @property
    def n_steps(self) -> int:
        return int(self.references.shape[1])

    @property
    def dt(self) -> float:
        """The control step of the episodes [s]."""
        return float(self.flight.dt if self.flight is not None else self.plant.dt)  # type: ignore[union-attr]

    @property
    def extras(self) -> frozenset[str]:
        """The features in use beyond SPEC's plain episode: a subset of {"delay", "dropout",
        "flight", "effort"}."""
        return frozenset(name for name, on in (("delay", self.delay > 0),
                                               ("dropout", self.dropout is not None),
                                               ("flight", self.flight is not None),
                                               ("effort", self.effort > 0)) if on)

    def noise(self) -> np.ndarray:
        """n_k of every episode: (R, T)."""
        return episode_noise(self.seed, self.n_episodes, self.n_steps, self.noise_std)

    def with_plant(self, plant: LinearPlant) -> Scenario:
        """This scenario on another plant (SPEC's episode only)."""
        if self.flight is not None:
            raise ValueError("a flight scenario's plant is in its FlightModel")
        return Scenario(plant, self.references, self.noise_std, self.seed, self.delay,
                        self.dropout, effort=self.effort)


def run_batch(batch: Batch, scenario: Scenario, *, record: bool = False
              ) -> dict[str, np.ndarray]:
    """Closed-loop episodes of a batch of B networks: `rmsae` (B, R), `tv` (B, R) (total
    variation of u, sum_k |u_k - u_{k-1}| with u_{-1} = 0), and with `record` `h` (B, R, T)
    true altitude, `altitude` (B, R, T) measured, `u` (B, R, T)."""
    if scenario.flight is not None:
        raise ValueError("a flight scenario runs in snnir.flight.run_flight")
    return _run_batch(batch, scenario, record)


def _run_batch(batch: Batch, scenario: Scenario, record: bool) -> dict[str, np.ndarray]:
    """`run_batch` for SPEC's episode.

    A network whose episode diverges (a non-finite h_k) scores +inf on it; it is not stepped
    on a non-finite error, and its recorded values after that step are NaN."""
    refs = scenario.references
    n_ep, n_steps = refs.shape
    noise = scenario.noise()
    plant, delay, dropout = scenario.plant, scenario.delay, scenario.dropout
    b = batch.size
    before = np.zeros(b)                    # h_j = 0 for j < 0
    rmsae = np.empty((b, n_ep))
    out: dict[str, np.ndarray] = {"tv": np.empty((b, n_ep))}
    if record:
        out.update({k: np.empty((b, n_ep, n_steps)) for k in ("h", "altitude", "u")})
    with np.errstate(over="ignore", invalid="ignore"):   # a diverging episode is scored, not
        for r in range(n_ep):                            # warned about
            _episode(batch, plant, refs[r], noise[r], delay,   # type: ignore[arg-type]
                     None if dropout is None else dropout[r], before, r, rmsae, out, record)
    out["rmsae"] = rmsae
    return out


def _episode(batch: Batch, plant: LinearPlant, ref: np.ndarray, noise: np.ndarray, delay: int,
             dropout: np.ndarray | None, before: np.ndarray, r: int, rmsae: np.ndarray,
             out: dict[str, np.ndarray], record: bool) -> None:
    """Episode r of `run_batch`, the whole batch at once; writes rmsae[:, r] (and `out`)."""
    n_steps, b = ref.shape[0], batch.size
    batch.reset()
    hist = np.zeros((n_steps + 1, b))   # hist[k] = h_k
    h_prev = np.zeros(b)
    u_prev = np.zeros(b)
    sq = np.zeros(b)
    tv = np.zeros(b)
    measured = np.zeros(b)
    diverged = np.zeros(b, dtype=bool)
    for k in range(n_steps):
        h = hist[k]
        diverged |= ~np.isfinite(h)
        if not (dropout is not None and k > 0 and dropout[k]):
            measured = (hist[k - delay] if k >= delay else before) + noise[k]
        e = ref[k] - measured
        u = batch.step(np.where(diverged, 0.0, e) if diverged.any() else e)
        d = ref[k] - h
        sq = sq + d * d
        tv = tv + np.abs(u - u_prev)
        if record:
            out["h"][:, r, k] = h
            out["altitude"][:, r, k] = np.where(diverged, np.nan, measured)
            out["u"][:, r, k] = np.where(diverged, np.nan, u)
        hist[k + 1] = plant.step(h, h_prev, u, u_prev)
        h_prev = h
        u_prev = u
    rmsae[:, r] = np.where(np.isfinite(sq), np.sqrt(sq / n_steps), np.inf)
    out["tv"][:, r] = tv


def run_episodes(net: Network, plant: LinearPlant, references: Any, noise_std: float = 0.0,
                 seed: int = 0, *, record: bool = True) -> dict[str, np.ndarray]:
    """Closed-loop episodes of one network: `rmsae` (R,), `tv` (R,), and `h`, `altitude`, `u`
    (R, T)."""
    check_dt(net.dt, plant)
    res = run_batch(Batch([net]), Scenario(plant, references, noise_std, seed), record=record)
    return {k: v[0] for k, v in res.items()}


def run_controller(controller: Any, scenario: Scenario) -> np.ndarray:
    """SPEC's episodes with any controller of the protocol (`reset`, `step`): RMSAE (R,).

    The same loop as `run_batch` for one controller, stepped through its own `step` (a
    compiled kernel, a Lava graph, a torch module); the training extras are not used."""
    if scenario.extras - {"effort"}:
        raise ValueError(f"run_controller takes no training extras, got "
                         f"{', '.join(sorted(scenario.extras))}")
    noise = scenario.noise()
    plant = scenario.plant
    assert plant is not None
    out = np.empty(scenario.n_episodes)
    for r, ref in enumerate(scenario.references):
        controller.reset()
        h = h_prev = u_prev = sq = 0.0
        diverged = False
        for k in range(ref.shape[0]):
            if not np.isfinite(h):
                diverged = True
                break
            u = float(controller.step(ref[k] - (h + noise[r, k])))
            d = ref[k] - h
            sq += d * d
            h, h_prev = plant.step(h, h_prev, u, u_prev), h
            u_prev = u
        out[r] = np.inf if diverged else np.sqrt(sq / ref.shape[0])
    return out


def evaluate_population(layout: Layout, genomes: Any, scenario: Scenario, *,
                        per_episode: bool = False) -> np.ndarray:
    """Fitness of each genome: mean over the episodes (or (N, R) with `per_episode`) of its
    RMSAE, plus `effort * TV(u) / T` when the scenario asks for it; +inf for a genome whose
    episode diverged. SPEC's episode, or the flight model's (`Scenario.of_flight`).

    The reference population evaluator (engine `numpy`); the Rust and torch evaluators must
    equal it to 1e-9."""
    check_dt(layout.dt, scenario)
    g = np.atleast_2d(np.asarray(genomes, dtype=np.float64))
    batch = Batch([layout.network(row) for row in g])
    if scenario.flight is not None:
        from snnir.flight import run_flight

        res = run_flight(batch, scenario.flight, scenario.references, scenario.seed)
    else:
        res = _run_batch(batch, scenario, False)
    f = res["rmsae"]
    if scenario.effort:
        f = f + scenario.effort * res["tv"] / scenario.n_steps
    return f if per_episode else f.mean(axis=1)


def check_dt(dt: float, other: Any) -> None:
    """A network (or layout) of step `dt` runs only against a plant (or scenario) of the same
    step."""
    if abs(dt - other.dt) > 1e-12:
        raise ValueError(f"the network's dt ({dt} s) differs from the plant's ({other.dt} s)")


def training_references(seed: int, *, n_setpoints: int = TRAIN_SETPOINTS,
                        hold_s: float = TRAIN_HOLD_S, dt: float = DT,
                        low: float = SETPOINT_RANGE[0], high: float = SETPOINT_RANGE[1],
                        n_episodes: int = 1) -> np.ndarray:
    """The paper's training schedule: `n_setpoints` uniform set-points in [low, high], each held
    `hold_s` seconds, as one continuous episode (750 steps at 5 Hz); (n_episodes, T)."""
    rng = np.random.Generator(np.random.PCG64(seed))
    steps = int(round(hold_s / dt))
    pts = rng.uniform(low, high, size=(n_episodes, n_setpoints))
    return np.repeat(pts, steps, axis=1)


def waypoint_references(waypoints: Any = PAPER_WAYPOINTS, hold_s: float = PAPER_HOLD_S,
                        dt: float = DT) -> np.ndarray:
    """The paper's evaluation schedule: each waypoint held `hold_s` seconds; (1, T)."""
    steps = int(round(hold_s / dt))
    return np.repeat(np.asarray(waypoints, dtype=np.float64), steps)[None, :]
