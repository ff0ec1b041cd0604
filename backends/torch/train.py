"""Surrogate-gradient training by backpropagation through time through the closed loop.

The loss is evolution's fitness, differentiated: the mean RMSAE of the controller flying the
plant over a batch of training episodes (SPEC section 5, radar noise included), with the
spike and position-encoder surrogates of `backends.torch.modules` and the plant in the graph.

    epoch t:  episodes = training_references(derived_seed(S, 1, t), n_episodes=E)
              loss_k   = mean_r RMSAE_k,r                    (K restarts trained side by side)
              g_k      = d loss_k / d genome_k,  clipped to norm `grad_clip` (in domain units)
              genome_k = clamp(Adam(genome_k, lr * domain width), snnir.genome domain)
              fitness_k = mean RMSAE on the final episodes (evolution's re-evaluation set)
    result:   the genome of lowest fitness over all epochs and restarts

Seeds follow `evolve.ga` (`derived_seed`, streams 1 = episodes, 5 = final episodes,
6 = waypoint noise), so a training run and an evolution run with the same seed are scored on
exactly the same final episodes and waypoint schedule. `--init NET.json` fine-tunes a network
(restart 0 starts exactly at it, further restarts at perturbed copies).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from backends.torch.episode import closed_loop, plant_coefficients
from backends.torch.modules import Surrogate, from_genomes
from snnir.episode import Scenario, training_references, waypoint_references
from snnir.genome import random_genomes
from snnir.noise import episode_noise

EPISODE, POPULATION, FINAL, ROBUST = 1, 2, 5, 6
LOG_COLUMNS = ("epoch", "nevals", "loss_mean", "loss_min", "fitness_mean", "fitness_min",
               "best", "grad_norm", "wall_s")


def derived_seed(seed: int, *key: int) -> int:
    """`evolve.ga.derived_seed`: a 63-bit seed for the stream `key` of run seed `seed`."""
    ss = np.random.SeedSequence(seed, spawn_key=tuple(int(k) for k in key))
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


@dataclass
class TrainConfig:
    """Settings of a training run (recorded in run.json)."""

    controller: str = "snn"          # snn | ann | pid
    epochs: int = 200                # optimizer steps
    lr: float = 0.02                 # Adam step, as a fraction of each gene's domain width
    seed: int = 0
    episodes: int = 8                # training episodes per epoch
    restarts: int = 8                # independent initialisations trained side by side
    noise: float = 0.1               # radar noise std [m], as evolution
    final_episodes: int = 5          # evaluation episodes (evolution's re-evaluation set)
    n_setpoints: int = 10            # per episode, as evolution
    hold_s: float = 15.0             # seconds per set-point
    surrogate: str = "fast-sigmoid"  # spike surrogate: fast-sigmoid | straight-through
    slope: float = 5.0               # fast-sigmoid slope k [1/V]
    encoder_width: float = 0.05      # encoder surrogate bin-edge width [m]
    grad_clip: float = 1.0           # max gradient norm per restart (domain units)
    truncate: int = 50               # truncated BPTT window in steps (0: full BPTT)
    hidden: Any = None               # sizes (None: 10-5-1 SNN / 1-3-2-1 ANN)
    init: str | None = None          # NET.json to fine-tune
    init_spread: float = 0.05        # restarts > 0 of --init: N(0, spread * domain width)
    eval_every: int = 1              # epochs between evaluations on the final episodes
    device: str | None = None        # None: CUDA when present, else CPU
    dtype: str = "float64"
    plant: Any = None                # plant.json path (None: blimp.model's default)
    extra: dict[str, Any] = field(default_factory=dict)

    def check(self) -> None:
        from nbcore.errors import UserError

        if self.controller not in ("snn", "ann", "pid"):
            raise UserError(f"controller must be snn, ann or pid, got {self.controller!r}")
        if isinstance(self.truncate, bool) or not isinstance(self.truncate, int) or \
                self.truncate < 0:
            raise UserError(f"truncate must be an integer >= 0, got {self.truncate!r}")
        for name in ("epochs", "episodes", "restarts", "final_episodes", "n_setpoints",
                     "eval_every"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < (0 if name == "epochs"
                                                                     else 1):
                raise UserError(f"{name} must be an integer >= "
                                f"{0 if name == 'epochs' else 1}, got {v!r}")
        for name in ("lr", "noise", "slope", "encoder_width", "grad_clip", "hold_s",
                     "init_spread"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v < 0 or (v == 0 and name not in ("noise",
                                                                        "init_spread")):
                raise UserError(f"{name.replace('_', '-')} must be a finite number > 0"
                                f"{' (or 0)' if name in ('noise', 'init_spread') else ''}, "
                                f"got {v!r}")
        if self.dtype not in ("float64", "float32"):
            raise UserError(f"dtype must be float64 or float32, got {self.dtype!r}")
        Surrogate(self.surrogate, self.slope, self.encoder_width)


@dataclass
class TrainResult:
    best_net: Any                  # snnir.Network with fitness etc. in meta
    fitness: float                 # mean RMSAE over the final episodes [m]
    genome: np.ndarray
    epoch: int                     # epoch of the best genome (0: before any step)
    restart: int
    initial_fitness: float         # before training: --init's fitness, else the best restart's
    waypoint_rmsae: float
    logbook: list[dict[str, Any]]
    settings: dict[str, Any]
    wall_s: float
    device: str


def _load_init(cfg: TrainConfig) -> Any:
    import snnir
    from nbcore.errors import UserError

    net = snnir.load(cfg.init)  # type: ignore[arg-type]
    if net.kind != cfg.controller:
        raise UserError(f"--init is a {net.kind} network but --controller is "
                        f"{cfg.controller}", where=str(cfg.init))
    return net


def _layout(cfg: TrainConfig, net: Any, dt: float) -> Any:
    """The genome layout of the run: `--init`'s network's, else the config's sizes."""
    from snnir.genome import layout, layout_of

    if net is not None:
        return layout_of(net)
    hidden = None if cfg.controller == "pid" else cfg.hidden
    return layout(cfg.controller, hidden=hidden, dt=dt)


def _initial_genomes(cfg: TrainConfig, lay: Any, net: Any) -> tuple[np.ndarray, bool]:
    """(K, G) starting genomes; True where --init had genes outside the search domain."""
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(
        cfg.seed, spawn_key=(POPULATION, 0))))
    if net is None:
        return random_genomes(lay, cfg.restarts, rng), False
    from snnir.genome import to_genome

    g0 = to_genome(net)
    clipped = bool(np.any((g0 < lay.low) | (g0 > lay.high)))
    g0 = np.clip(g0, lay.low, lay.high)
    span = lay.high - lay.low
    out = np.repeat(g0[None, :], cfg.restarts, axis=0)
    if cfg.restarts > 1:
        out[1:] += rng.normal(0.0, 1.0, out[1:].shape) * cfg.init_spread * span
        out = np.clip(out, lay.low, lay.high)
    return out, clipped


class _Adam:
    """Adam with a per-gene step size (lr x domain width), per-restart state."""

    def __init__(self, shape: torch.Size, step: torch.Tensor, b1: float = 0.9,
                 b2: float = 0.999, eps: float = 1e-8) -> None:
        self.m = torch.zeros(shape, dtype=step.dtype, device=step.device)
        self.v = torch.zeros_like(self.m)
        self.step, self.b1, self.b2, self.eps, self.t = step, b1, b2, eps, 0

    def update(self, param: torch.Tensor, grad: torch.Tensor) -> None:
        self.t += 1
        self.m.mul_(self.b1).add_(grad, alpha=1 - self.b1)
        self.v.mul_(self.b2).addcmul_(grad, grad, value=1 - self.b2)
        m_hat = self.m / (1 - self.b1 ** self.t)
        v_hat = self.v / (1 - self.b2 ** self.t)
        param.sub_(self.step * m_hat / (v_hat.sqrt() + self.eps))


def train(cfg: TrainConfig, *, plant: Any,
          on_epoch: Callable[[dict[str, Any]], None] | None = None) -> TrainResult:
    """Train `cfg.controller` by BPTT through the closed loop; see the module docstring.

    `plant`: the `snnir.episode.LinearPlant` to train on (the caller resolves `cfg.plant`:
    the backend knows no blimp). `on_epoch(record)` gets each logbook record."""
    from backends.torch.episode import default_device

    cfg.check()
    t0 = time.perf_counter()
    d1, d2, n1, n2, dt = plant_coefficients(plant)
    device = torch.device(cfg.device) if cfg.device else default_device()
    dtype = torch.float64 if cfg.dtype == "float64" else torch.float32
    net0 = _load_init(cfg) if cfg.init else None
    if net0 is not None and abs(net0.dt - dt) > 1e-12:
        from nbcore.errors import UserError

        raise UserError(f"the network's dt ({net0.dt} s) differs from the plant's ({dt} s)",
                        where=str(cfg.init))
    lay = _layout(cfg, net0, dt)
    genomes, clipped = _initial_genomes(cfg, lay, net0)
    sg = Surrogate(cfg.surrogate, cfg.slope, cfg.encoder_width)
    pop = from_genomes(lay, genomes, dtype=dtype, device=device, surrogate=sg)
    low, high = pop.low_high()
    span = high - low
    adam = _Adam(pop.genome.shape, cfg.lr * span)

    fin = derived_seed(cfg.seed, FINAL)
    final_refs = training_references(fin, n_setpoints=cfg.n_setpoints, hold_s=cfg.hold_s,
                                     dt=dt, n_episodes=cfg.final_episodes)
    final_noise = episode_noise(derived_seed(fin, 0), cfg.final_episodes,
                                final_refs.shape[1], cfg.noise)

    def fitness() -> np.ndarray:
        with torch.no_grad():
            r = closed_loop(pop, plant, final_refs, final_noise)["rmsae"]
        f = r.mean(dim=1).to("cpu", torch.float64).numpy()
        return np.where(np.isfinite(f), f, np.inf)

    logbook: list[dict[str, Any]] = []
    f0 = fitness()
    best = (float(f0.min()), 0, int(np.argmin(f0)), pop.genome.detach()[int(np.argmin(f0))]
            .to("cpu", torch.float64).numpy().copy())
    initial = float(f0[0]) if net0 is not None else best[0]

    def log(epoch: int, loss: np.ndarray | None, f: np.ndarray | None, gnorm: float) -> None:
        rec = {"epoch": epoch, "nevals": cfg.restarts * (cfg.episodes if epoch else 0),
               "loss_mean": float(np.mean(loss)) if loss is not None else float("nan"),
               "loss_min": float(np.min(loss)) if loss is not None else float("nan"),
               "fitness_mean": float(np.mean(f[np.isfinite(f)])) if f is not None and
               np.isfinite(f).any() else float("nan"),
               "fitness_min": float(np.min(f)) if f is not None else float("nan"),
               "best": best[0], "grad_norm": gnorm,
               "wall_s": round(time.perf_counter() - t0, 3)}
        logbook.append(rec)
        if on_epoch is not None:
            on_epoch(rec)

    log(0, None, f0, float("nan"))
    for epoch in range(1, cfg.epochs + 1):
        s = derived_seed(cfg.seed, EPISODE, epoch)
        refs = training_references(s, n_setpoints=cfg.n_setpoints, hold_s=cfg.hold_s, dt=dt,
                                   n_episodes=cfg.episodes)
        noise = episode_noise(derived_seed(s, 0), cfg.episodes, refs.shape[1], cfg.noise)
        with torch.enable_grad():
            rmsae = closed_loop(pop, plant, refs, noise, truncate=cfg.truncate)["rmsae"]
            loss_k = rmsae.mean(dim=1)
            ok = torch.isfinite(loss_k)
            torch.where(ok, loss_k, torch.zeros_like(loss_k)).sum().backward()
        with torch.no_grad():
            grad = pop.genome.grad
            if grad is None:  # pragma: no cover - every kind depends on its genome
                grad = torch.zeros_like(pop.genome)
            grad = torch.nan_to_num(grad, nan=0.0, posinf=0.0, neginf=0.0) * span
            grad[~ok] = 0.0
            norm = grad.norm(dim=1, keepdim=True)
            grad = grad * torch.clamp(cfg.grad_clip / (norm + 1e-12), max=1.0)
            adam.update(pop.genome, grad / span.clamp(min=1e-12))
            pop.genome.copy_(torch.maximum(torch.minimum(pop.genome, high), low))
            pop.genome.grad = None
        loss = loss_k.detach().to("cpu", torch.float64).numpy()
        f = None
        if epoch % cfg.eval_every == 0 or epoch == cfg.epochs:
            f = fitness()
            i = int(np.argmin(f))
            if f[i] < best[0]:
                best = (float(f[i]), epoch, i,
                        pop.genome.detach()[i].to("cpu", torch.float64).numpy().copy())
        log(epoch, loss, f, float(norm.mean()))

    fit, best_epoch, restart, genome = best
    from backends.torch.episode import evaluate_population

    wp = Scenario(plant, waypoint_references(dt=dt), cfg.noise,
                  derived_seed(cfg.seed, ROBUST, 0))
    wp_rmsae = float(evaluate_population(lay, genome[None, :], wp, device=device)[0])
    meta = {"name": f"trained-{cfg.controller}", "fitness": fit,
            "fitness_kind": f"mean RMSAE [m] over {cfg.final_episodes} final episodes",
            "epoch": best_epoch, "restart": restart, "seed": cfg.seed, "epochs": cfg.epochs,
            "waypoint_rmsae": wp_rmsae, "trained_by": "backends.torch.train (BPTT, "
            f"{cfg.surrogate} surrogate)" if cfg.controller == "snn" else
            "backends.torch.train (BPTT)"}
    if cfg.init:
        meta["init"] = str(cfg.init)
        meta["init_clipped_to_domain"] = clipped
    net = lay.network(genome, meta=meta)
    settings = asdict(cfg)
    settings["plant_coefficients"] = {"d1": d1, "d2": d2, "n1": n1, "n2": n2, "dt": dt}
    return TrainResult(net, fit, genome, best_epoch, restart, initial, wp_rmsae, logbook,
                       settings, time.perf_counter() - t0, str(device))


def versions() -> dict[str, Any]:
    import importlib.metadata as md

    out: dict[str, Any] = {"torch": torch.__version__, "cuda": torch.version.cuda,
                           "threads": torch.get_num_threads()}
    for pkg in ("numpy", "matplotlib"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    if torch.cuda.is_available():
        out["gpu"] = torch.cuda.get_device_name(0)
    return out


def write_run(res: TrainResult, out_dir: str | Path, cfg: TrainConfig) -> None:
    """RUN_DIR: best.json, logbook.csv, loss.png, run.json (FORMATS.md, training run)."""
    import snnir
    from nbcore.fileio import write_csv, write_json
    from nbcore.outputs import make_folder
    from nbcore.provenance import provenance

    d = make_folder(out_dir)
    snnir.save(res.best_net, d / "best.json", provenance=provenance(seed=cfg.seed))
    write_csv(d / "logbook.csv", LOG_COLUMNS,
              ([r[c] for c in LOG_COLUMNS] for r in res.logbook), seed=cfg.seed)
    plot(d / "loss.png", res, cfg)
    write_json(d / "run.json", {
        "format": "neuroblimp-train-run", "version": 1,
        "provenance": provenance(seed=cfg.seed),
        "settings": _jsonable(res.settings),
        "execution": {"wall_s": res.wall_s, "device": res.device, "argv": sys.argv[1:]},
        "versions": versions(),
        "result": {"fitness": res.fitness, "initial_fitness": res.initial_fitness,
                   "epoch": res.epoch, "restart": res.restart,
                   "waypoint_rmsae": res.waypoint_rmsae},
    })


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, Path):
        return str(x)
    return x


def plot(path: Path, res: TrainResult, cfg: TrainConfig) -> None:
    from nbcore.errors import require

    require("matplotlib", "sim")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nbcore.fileio import savefig

    ep = [r["epoch"] for r in res.logbook]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(ep[1:], [r["loss_mean"] for r in res.logbook[1:]], lw=0.8, label="training loss "
            "(mean over restarts)")
    ax.plot(ep[1:], [r["loss_min"] for r in res.logbook[1:]], lw=0.8, ls=":",
            label="training loss (best restart)")
    fe = [(r["epoch"], r["fitness_min"]) for r in res.logbook if math.isfinite(r["fitness_min"])]
    ax.plot([e for e, _ in fe], [f for _, f in fe], lw=1.2, label="final-episode RMSAE "
            "(best restart)")
    ax.plot(ep, [r["best"] for r in res.logbook], lw=1.2, ls="--", label="best so far")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("RMSAE [m]")
    ax.set_title(f"{cfg.controller.upper()} BPTT, {cfg.restarts} restarts x {cfg.episodes} "
                 f"episodes, seed {cfg.seed}; best {res.fitness:.3f} m")
    ax.legend(fontsize=7)
    fig.tight_layout()
    savefig(fig, path, dpi=110)
    plt.close(fig)
