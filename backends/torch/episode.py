"""SPEC's closed-loop episode (section 5) for a whole population as tensor operations.

B genomes x R episodes step together, one (B, R) tensor per signal:

    h_0 = h_{-1} = 0,  u_{-1} = 0,  controllers reset
    e_k     = h_ref[k] - (h_k + n_k)                    n_k = std * gauss(seed, episode, k)
    u_k     = controller(e_k)
    h_{k+1} = -d1 h_k - d2 h_{k-1} + n1 u_k + n2 u_{k-1}
    RMSAE   = sqrt(mean_k (h_ref[k] - h_k)^2)

The noise is SPEC's counter-based Gaussian (section 6), computed once per episode set by
`snnir.noise.episode_noise` and moved to the device: it is shared by every individual (common
random numbers), so it is R x T numbers however large the population, and it is the same
values the numpy and Rust evaluators draw. Everything is differentiable (plant included)
when the population carries a `Surrogate`; `backends.torch.train` backpropagates through it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor

from backends.torch.modules import Population, check_valid, from_genomes, sqrt


def default_device() -> torch.device:
    """CUDA when present, else the CPU."""
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def plant_coefficients(plant: Any) -> tuple[float, float, float, float, float]:
    """(d1, d2, n1, n2, dt) of a `snnir.episode.LinearPlant` or a `blimp.model.Plant`."""
    return (float(plant.d1), float(plant.d2), float(plant.n1), float(plant.n2),
            float(plant.dt))


def closed_loop(pop: Population, plant: Any, references: Any, noise: Any, *,
                record: bool = False, truncate: int = 0, delay: int = 0,
                dropout: Any = None) -> dict[str, Tensor]:
    """Episodes of every genome of `pop`: `rmsae` (B, R); with `record` also `h`, `altitude`
    and `u` (B, R, T), and for an SNN `spikes` (B, R, T, H) as booleans.

    `references` and `noise` are (R, T) arrays or tensors (noise already scaled by its std).
    Differentiable when `pop` has a surrogate (call it inside `torch.enable_grad()`);
    `truncate` > 0 cuts the gradient every `truncate` steps (truncated BPTT: the plant and
    controller state are detached; forward values are unchanged).

    Training extras of `evolve.engines` (its numpy engine's definition): `delay` (radar
    delay in steps, m_k = h_{k-delay} + n_k with h_j = 0 for j < 0) and `dropout` (an (R, T)
    boolean mask: where set, the last reading is held; never at k = 0)."""
    d1, d2, n1, n2, _ = plant_coefficients(plant)
    kw = {"dtype": pop.genome.dtype, "device": pop.genome.device}
    refs, nz = _on(references, kw), _on(noise, kw)
    n_ep, n_steps = refs.shape
    refs_t = refs.t().contiguous()          # (T, R): one contiguous row per step
    nz_t = nz.t().contiguous()
    b = pop.size
    params = pop.prepare()
    state = pop.initial_state(n_ep)
    h = pop.genome.new_zeros((b, n_ep))
    h_prev = torch.zeros_like(h)
    u_prev = torch.zeros_like(h)
    sq = torch.zeros_like(h)
    rec: dict[str, list[Tensor]] = {"h": [], "altitude": [], "u": [], "spikes": []}
    delay = int(delay)
    if delay < 0:
        raise ValueError(f"delay must be >= 0 steps, got {delay}")
    hist: list[Tensor] = []
    drop = None
    if dropout is not None:
        drop = _on(dropout, {"dtype": torch.bool, "device": h.device})
        if tuple(drop.shape) != (n_ep, n_steps):
            raise ValueError(f"dropout mask shape {tuple(drop.shape)} != references "
                             f"{(n_ep, n_steps)}")
        drop = drop.t().contiguous()
    measured = h
    for k in range(n_steps):
        if truncate and k and k % truncate == 0:
            h, h_prev, u_prev = h.detach(), h_prev.detach(), u_prev.detach()
            measured = measured.detach()
            hist = [x.detach() for x in hist]
            state = _detach(state)
        if delay:
            hist.append(h)
            seen = hist.pop(0) + nz_t[k] if k >= delay else 0.0 + nz_t[k].expand_as(h)
        else:
            seen = h + nz_t[k]
        if drop is not None and k > 0:
            seen = torch.where(drop[k], measured, seen)
        measured = seen
        e = refs_t[k] - measured
        u, state = pop.step(params, state, e)
        d = refs_t[k] - h
        sq = sq + d * d
        if record:
            rec["h"].append(h)
            rec["altitude"].append(measured)
            rec["u"].append(u)
            spikes = getattr(pop, "last_spikes", None)
            if spikes is not None:
                rec["spikes"].append(spikes)
        h, h_prev = -d1 * h - d2 * h_prev + n1 * u + n2 * u_prev, h
        u_prev = u
    out = {"rmsae": sqrt(sq / n_steps)}
    if record:
        for key, vals in rec.items():
            if vals:
                out[key] = torch.stack(vals, dim=2)
    return out


def _on(x: Any, kw: dict[str, Any]) -> Tensor:
    """An array or tensor as a tensor of the given dtype on the given device."""
    if isinstance(x, Tensor):
        return x.to(**kw)
    return torch.as_tensor(np.asarray(x), **kw)


def _detach(state: Any) -> Any:
    if state is None:
        return None
    return type(state)(*(t.detach() if isinstance(t, Tensor) else t for t in state))


def evaluate_population(layout: Any, genomes: Any, scenario: Any, *, per_episode: bool = False,
                        device: Any = None, dtype: Any = None, chunk: int | None = None
                        ) -> np.ndarray:
    """Fitness of each genome: mean RMSAE over the episodes (or (N, R) with `per_episode`);
    +inf where an episode diverged (SPEC section 5).

    Same arguments and values as `snnir.episode.evaluate_population` (float64 on the CPU
    agrees to 1e-9; the scenario's training extras included), plus `device` (default: CUDA
    when present, else the CPU), `dtype` (torch.float64 by default; torch.float32 is faster
    and approximate) and `chunk` (genomes per batch; default: about 2^21 genome-episodes per
    batch). Returns float64 numpy."""
    from snnir.episode import check_dt

    check_dt(layout.dt, scenario)
    if scenario.extras - {"delay", "dropout"}:
        raise ValueError(f"the torch evaluator runs SPEC's episode with delay and dropout only, "
                         f"not {', '.join(sorted(scenario.extras - {'delay', 'dropout'}))}")
    dev = torch.device(device) if device is not None else default_device()
    dt_ = torch.float64 if dtype is None else torch_dtype(dtype)
    g = np.atleast_2d(np.asarray(genomes, dtype=np.float64))
    n_ep = scenario.n_episodes
    size = chunk or max(1, (1 << 21) // n_ep)
    out = np.empty((g.shape[0], n_ep))
    with torch.no_grad():
        refs_d = torch.as_tensor(scenario.references, dtype=dt_, device=dev)
        noise_d = torch.as_tensor(scenario.noise(), dtype=dt_, device=dev)
        for start in range(0, g.shape[0], size):
            pop = from_genomes(layout, g[start:start + size], dtype=dt_, device=dev)
            check_valid(layout.kind, pop)
            rmsae = closed_loop(pop, scenario.plant, refs_d, noise_d, delay=scenario.delay,
                                dropout=scenario.dropout)["rmsae"]
            out[start:start + size] = rmsae.to("cpu", torch.float64).numpy()
    out = np.where(np.isfinite(out), out, np.inf)
    return out if per_episode else out.mean(axis=1)


def torch_dtype(d: Any) -> torch.dtype:
    if isinstance(d, torch.dtype):
        return d
    names = {"float64": torch.float64, "f64": torch.float64, "float32": torch.float32,
             "f32": torch.float32}
    if str(d) not in names:
        raise ValueError(f"unknown dtype {d!r} (expected float64 or float32)")
    return names[str(d)]
