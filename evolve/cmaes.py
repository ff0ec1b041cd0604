"""CMA-ES with IPOP/BIPOP restarts, a boundary transform and pickle-free, bit-exact checkpoints.

Why not pycma's object: its `CMAEvolutionStrategy` carries about 60 attributes (samplers,
archives, loggers, lambdas, timers); restoring one without pickle is not possible bit for bit.
So the update is written here, with pycma's (4.5.0) defaults for the strategy constants, and
`tests/evolve/test_cmaes.py` checks the constants against `cma.CMAEvolutionStrategy(...).sp`
and the convergence against pycma on sphere and Rosenbrock. The whole state is a handful of
arrays, so a checkpoint (`save` / `load`, JSON + npz) resumes bit for bit.

One iteration (Hansen, "The CMA Evolution Strategy: A Tutorial", 2016; non-active, as pycma
with CMA_active=False), with C = B D^2 B^T:

    z_i ~ N(0, I) from the run's numpy Generator (the sampler pycma calls `randn`)
    y_i = B D z_i,  x_i = m + sigma y_i,  i = 1 .. lambda
    m'  = m + sum_{i<=mu} w_i (x_{i:lambda} - m),       y_w = (m' - m) / sigma
    p_s = (1 - c_s) p_s + sqrt(c_s (2 - c_s) mu_eff) B D^-1 B^T y_w
    h_s = |p_s| / sqrt(1 - (1 - c_s)^(2 (g + 1))) < (1.4 + 2 / (n + 1)) E|N(0, I)|
    p_c = (1 - c_c) p_c + h_s sqrt(c_c (2 - c_c) mu_eff) y_w
    C   = (1 - c_1 - c_mu + (1 - h_s) c_1 c_c (2 - c_c)) C + c_1 p_c p_c^T
          + c_mu sum_i w_i y_{i:lambda} y_{i:lambda}^T
    sigma = sigma exp(min(1, (c_s / d_s) (|p_s| / E|N(0, I)| - 1)))

with lambda = 4 + floor(3 ln n), mu = lambda // 2, w_i ~ ln((lambda + 1) / 2) - ln i,
c_s = min(1/2, (mu_eff + 2) / (n + mu_eff + 3)),
d_s = 1 + c_s + 2 max(0, sqrt((mu_eff - 1) / (n + 1)) - 1),
c_c = (4 + mu_eff / n) / (n + 4 + 2 mu_eff / n), c_1 = 2 / ((n + 1.3)^2 + mu_eff),
c_mu = min(1 - c_1, 2 (mu_eff - 1.75 + 1 / mu_eff) / ((n + 2)^2 + mu_eff)).

Search space: CMA-ES works on normalized coordinates s in R^n; a genome is
`low + (high - low) * tri(s)` with the period-2 triangle wave tri(s) = t if t <= 1 else 2 - t,
t = s mod 2: the identity on [0, 1] and a reflection outside (`to_domain`), so every sample is
inside the SPEC search domains and the metric inside is untouched.

Restarts (`Restarts`): a run stops when sigma * max(sqrt(diag C)) < tolx, when the condition
number of C exceeds 1e14, when the best fitness of the last `flat` iterations spans less than
tolfun, or when its median over the last `stagnation` iterations is not better than over the
`stagnation` before (the criterion that fires with dead genes: a silent neuron's genes keep
their variance, so tolx never does); IPOP then doubles lambda; BIPOP alternates with small
runs of lambda_s = floor(lambda_d (0.5 U^2)) .. with sigma0 * 10^(-2 U) when the small runs have
used less budget than the large ones (Hansen 2009).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

FORMAT = "neuroblimp-cmaes-checkpoint"
VERSION = 1


def to_domain(s: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Genomes of normalized points: low + (high - low) tri(s), tri the period-2 reflection."""
    t = np.mod(s, 2.0)
    return low + (high - low) * np.where(t <= 1.0, t, 2.0 - t)


def from_domain(x: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Normalized coordinates of genomes inside the domain (the inverse of `to_domain` there)."""
    span = np.where(high > low, high - low, 1.0)
    return np.clip((np.asarray(x, dtype=np.float64) - low) / span, 0.0, 1.0)


@dataclass(frozen=True)
class Constants:
    """The strategy constants of dimension n and population lambda (pycma 4.5.0's defaults)."""

    n: int
    lam: int
    mu: int
    weights: tuple[float, ...]
    mueff: float
    cc: float
    cs: float
    c1: float
    cmu: float
    damps: float
    chin: float

    @classmethod
    def of(cls, n: int, lam: int | None = None) -> Constants:
        lam = int(lam) if lam is not None else 4 + int(3 * math.log(n))
        mu = lam // 2
        w = np.log((lam + 1) / 2.0) - np.log(np.arange(1, mu + 1))
        w = w / w.sum()
        mueff = float(1.0 / np.sum(w ** 2))
        cs = min(0.5, (mueff + 2) / (n + mueff + 3))
        damps = 1 + cs + 2 * max(0.0, math.sqrt((mueff - 1) / (n + 1)) - 1)
        cc = (4 + mueff / n) / (n + 4 + 2 * mueff / n)
        c1 = 2 / ((n + 1.3) ** 2 + mueff)
        cmu = min(1 - c1, 2 * (mueff - 1.75 + 1 / mueff) / ((n + 2) ** 2 + mueff))
        chin = math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n))
        return cls(n, lam, mu, tuple(float(x) for x in w), mueff, cc, cs, c1, cmu, damps, chin)


@dataclass
class CMAState:
    """One CMA-ES run: everything its next iteration depends on (plain arrays and numbers)."""

    mean: np.ndarray
    sigma: float
    lam: int
    C: np.ndarray = field(default=None)  # type: ignore[assignment]
    B: np.ndarray = field(default=None)  # type: ignore[assignment]
    D: np.ndarray = field(default=None)  # type: ignore[assignment]
    pc: np.ndarray = field(default=None)  # type: ignore[assignment]
    ps: np.ndarray = field(default=None)  # type: ignore[assignment]
    iteration: int = 0
    evals: int = 0
    best_history: list[float] = field(default_factory=list)   # best fitness per iteration

    def __post_init__(self) -> None:
        n = self.mean.shape[0]
        self.mean = np.asarray(self.mean, dtype=np.float64).copy()
        for name, default in (("C", np.eye(n)), ("B", np.eye(n)), ("D", np.ones(n)),
                              ("pc", np.zeros(n)), ("ps", np.zeros(n))):
            if getattr(self, name) is None:
                setattr(self, name, default)

    @property
    def n(self) -> int:
        return int(self.mean.shape[0])

    def constants(self) -> Constants:
        return Constants.of(self.n, self.lam)

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        """lambda normalized candidates (lambda, n)."""
        z = rng.standard_normal((self.lam, self.n))
        return self.mean + self.sigma * (z * self.D) @ self.B.T

    def tell(self, x: np.ndarray, f: np.ndarray) -> None:
        """The update from the candidates `x` and their fitness `f` (lower is better; ties
        keep the candidates' order)."""
        c = self.constants()
        n = self.n
        f = np.where(np.isnan(f), np.inf, np.asarray(f, dtype=np.float64))
        order = np.argsort(f, kind="stable")
        w = np.asarray(c.weights)
        y = (x[order[: c.mu]] - self.mean) / self.sigma
        yw = w @ y
        self.mean = self.mean + self.sigma * yw
        inv_sqrt = (self.B / self.D) @ self.B.T
        self.ps = (1 - c.cs) * self.ps + math.sqrt(c.cs * (2 - c.cs) * c.mueff) * (inv_sqrt @ yw)
        g = self.iteration
        ps_norm = float(np.linalg.norm(self.ps))
        hsig = ps_norm / math.sqrt(1 - (1 - c.cs) ** (2 * (g + 1))) < (1.4 + 2 / (n + 1)) * c.chin
        self.pc = (1 - c.cc) * self.pc + (math.sqrt(c.cc * (2 - c.cc) * c.mueff) * yw
                                          if hsig else 0.0)
        dh = 0.0 if hsig else c.c1 * c.cc * (2 - c.cc)
        rank_mu = (y.T * w) @ y
        self.C = ((1 - c.c1 - c.cmu * w.sum() + dh) * self.C + c.c1 * np.outer(self.pc, self.pc)
                  + c.cmu * rank_mu)
        self.C = (self.C + self.C.T) / 2
        self.sigma = float(self.sigma * math.exp(min(1.0, (c.cs / c.damps) *
                                                     (ps_norm / c.chin - 1))))
        d2, self.B = np.linalg.eigh(self.C)
        self.D = np.sqrt(np.maximum(d2, 1e-300))
        self.iteration += 1
        self.evals += x.shape[0]
        self.best_history.append(float(f[order[0]]))

    def stop(self, tolx: float, tolfun: float, flat: int, stagnation: int) -> str | None:
        """Why this run should stop now, or None."""
        if self.sigma * float(np.sqrt(np.max(np.diag(self.C)))) < tolx:
            return "tolx"
        if self.D.max() ** 2 > 1e14 * self.D.min() ** 2:
            return "condition"
        h = self.best_history
        if len(h) >= flat and max(h[-flat:]) - min(h[-flat:]) < tolfun:
            return "tolfun"
        if stagnation and len(h) >= 2 * stagnation:
            if np.median(h[-stagnation:]) >= np.median(h[-2 * stagnation:-stagnation]):
                return "stagnation"
        return None


@dataclass(frozen=True)
class CMAConfig:
    """Settings of a CMA-ES search (normalized coordinates: sigma0 is a share of the domain)."""

    sigma0: float = 0.2
    lam: int | None = None            # lambda of the first run (None: 4 + floor(3 ln n))
    budget: int = 20_000              # evaluations over all runs
    restarts: str = "ipop"            # none | ipop | bipop
    max_restarts: int = 9
    inc_popsize: int = 2
    tolx: float = 1e-6
    tolfun: float = 1e-6
    flat: int = 30                    # iterations for tolfun
    stagnation: int = 40              # iterations of each median window (0: off)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.restarts not in ("none", "ipop", "bipop"):
            raise ValueError(f"restarts must be none, ipop or bipop, got {self.restarts!r}")
        if not self.sigma0 > 0 or self.budget < 1:
            raise ValueError("sigma0 must be > 0 and the budget >= 1")


@dataclass
class Restarts:
    """The IPOP/BIPOP loop: runs of `CMAState`, the best ever, the generator's state."""

    config: CMAConfig
    x0: np.ndarray                       # normalized start (the mean of every large run)
    run: CMAState
    restart: int = 0
    large_evals: int = 0                 # BIPOP bookkeeping: budget of the large / small runs
    small_evals: int = 0
    large_lam: int = 0                   # lambda of the last large run
    regime: str = "large"
    best_x: np.ndarray | None = None
    best_f: float = math.inf
    evals: int = 0
    log: list[dict[str, Any]] = field(default_factory=list)
    rng_state: dict[str, Any] = field(default_factory=dict)
    stopped: str | None = None

    @classmethod
    def start(cls, config: CMAConfig, x0: np.ndarray) -> Restarts:
        x0 = np.asarray(x0, dtype=np.float64).copy()
        rng = np.random.Generator(np.random.PCG64(config.seed))
        lam = config.lam or Constants.of(x0.shape[0]).lam
        return cls(config, x0, CMAState(x0, config.sigma0, lam), large_lam=lam,
                   rng_state=rng.bit_generator.state)

    def generator(self) -> np.random.Generator:
        rng = np.random.Generator(np.random.PCG64())
        rng.bit_generator.state = self.rng_state
        return rng

    def step(self, evaluate: Callable[[np.ndarray, int], np.ndarray]) -> bool:
        """One iteration: ask, evaluate(candidates, iteration_index) -> fitness, tell, then a
        restart if the run stopped. False when the budget or the restarts are used up."""
        if self.stopped:
            return False
        cfg = self.config
        rng = self.generator()
        x = self.run.ask(rng)
        f = np.asarray(evaluate(x, self.evals), dtype=np.float64)
        self.run.tell(x, f)
        self.evals += x.shape[0]
        i = int(np.argmin(np.where(np.isnan(f), np.inf, f)))
        if f[i] < self.best_f:
            self.best_f, self.best_x = float(f[i]), x[i].copy()
        why = self.run.stop(cfg.tolx, cfg.tolfun, cfg.flat, cfg.stagnation)
        if self.evals >= cfg.budget:
            self.stopped = "budget"
        elif why is not None:
            self._log(why)
            if cfg.restarts == "none" or self.restart >= cfg.max_restarts:
                self.stopped = why
            else:
                self._restart(rng)
        self.rng_state = rng.bit_generator.state
        return self.stopped is None

    def _log(self, why: str) -> None:
        self.log.append({"restart": self.restart, "regime": self.regime, "lam": self.run.lam,
                         "iterations": self.run.iteration, "evals": self.run.evals,
                         "best": min(self.run.best_history), "stop": why})

    def _restart(self, rng: np.random.Generator) -> None:
        cfg = self.config
        if self.regime == "large":
            self.large_evals += self.run.evals
        else:
            self.small_evals += self.run.evals
        self.restart += 1
        n = self.x0.shape[0]
        if cfg.restarts == "bipop" and self.restart > 1 and self.small_evals < self.large_evals:
            u = float(rng.random())
            lam0 = cfg.lam or Constants.of(n).lam
            lam = max(lam0, int(lam0 * (0.5 * self.large_lam / lam0) ** (u * u)))
            sigma = cfg.sigma0 * 10 ** (-2 * float(rng.random()))
            self.regime = "small"
        else:
            self.large_lam *= cfg.inc_popsize
            lam, sigma = self.large_lam, cfg.sigma0
            self.regime = "large"
        self.run = CMAState(self.x0, sigma, lam)

    # -- checkpoints ------------------------------------------------------------------------

    def save(self, path: str | Path) -> None:
        """PATH.json (config, counters, generator state, log) and PATH.npz (arrays)."""
        import io

        from nbcore.fileio import write_bytes, write_json

        p = Path(path)
        arrays = {"x0": self.x0, "mean": self.run.mean, "C": self.run.C, "B": self.run.B,
                  "D": self.run.D, "pc": self.run.pc, "ps": self.run.ps,
                  "best_history": np.asarray(self.run.best_history, dtype=np.float64),
                  "best_x": (self.best_x if self.best_x is not None else np.zeros(0))}
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        write_bytes(p.with_suffix(".npz"), buf.getvalue())
        write_json(p.with_suffix(".json"), {
            "format": FORMAT, "version": VERSION, "config": asdict(self.config),
            "restart": self.restart, "large_evals": self.large_evals,
            "small_evals": self.small_evals, "large_lam": self.large_lam, "regime": self.regime,
            "best_f": self.best_f if math.isfinite(self.best_f) else None, "evals": self.evals,
            "log": self.log, "rng_state": self.rng_state, "stopped": self.stopped,
            "run": {"sigma": self.run.sigma, "lam": self.run.lam,
                    "iteration": self.run.iteration, "evals": self.run.evals}})

    @classmethod
    def load(cls, path: str | Path) -> Restarts:
        p = Path(path)
        meta = json.loads(p.with_suffix(".json").read_text())
        if meta.get("format") != FORMAT or meta.get("version") != VERSION:
            raise ValueError(f"{p}: not a {FORMAT} version {VERSION}")
        with np.load(p.with_suffix(".npz"), allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
        r = meta["run"]
        run = CMAState(a["mean"], float(r["sigma"]), int(r["lam"]), a["C"], a["B"], a["D"],
                       a["pc"], a["ps"], int(r["iteration"]), int(r["evals"]),
                       [float(v) for v in a["best_history"]])
        return cls(CMAConfig(**meta["config"]), a["x0"], run, int(meta["restart"]),
                   int(meta["large_evals"]), int(meta["small_evals"]), int(meta["large_lam"]),
                   meta["regime"], a["best_x"] if a["best_x"].size else None,
                   math.inf if meta["best_f"] is None else float(meta["best_f"]),
                   int(meta["evals"]), list(meta["log"]), meta["rng_state"], meta["stopped"])


def minimize(evaluate: Callable[[np.ndarray, int], np.ndarray], x0: np.ndarray,
             config: CMAConfig, *, checkpoint: str | Path | None = None,
             checkpoint_every: int = 50) -> Restarts:
    """Run the restart loop to its end; with `checkpoint`, resume from it when it exists and
    save it every `checkpoint_every` iterations and at the end."""
    if checkpoint is not None and Path(checkpoint).with_suffix(".json").exists():
        opt = Restarts.load(checkpoint)
    else:
        opt = Restarts.start(config, x0)
    i = 0
    while opt.step(evaluate):
        i += 1
        if checkpoint is not None and i % checkpoint_every == 0:
            opt.save(checkpoint)
    if checkpoint is not None:
        opt.save(checkpoint)
    return opt
