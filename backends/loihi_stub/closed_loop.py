r"""The closed loop inside Lava: the blimp plant as a Lava process in the loop.

    plant --e--> encoder --spike--> Dense --> LIF --spike--> Dense --> trace LIF
      ^                                                                  | RefPort (v)
      +------------------------------ u ------------------------------ readout

One Lava step is one control step (dt). In each spike phase the plant receives the u the
readout computed in the previous step's management phase, advances the altitude and sends the
new error; the encoder spikes in the same phase. The error of step k therefore reaches the
traces (and the readout) at step k + L, L = `plan.latency` = 2 (one step per Dense), and its u
first moves the plant at step k + L + 1. Compared with SPEC's episode, where `u_k` drives
`h_{k+1}`, the Lava loop applies `u_{k-L}` instead:

    h_{k+1} = -d1 h_k - d2 h_{k-1} + n1 u_{k-L} + n2 u_{k-L-1}     (u_j = 0 for j < 0)

`reference_episode(..., delay=L)` runs exactly that loop on the numpy reference (or any
controller of the protocol); the Lava loop equals it (float: to 1e-9, here bit for bit;
fixed: bit for bit), which shows that the difference from the CPU closed loop (delay 0) is the
pipeline latency and nothing else.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from backends.loihi_stub.graph import build
from backends.loihi_stub.plan import GraphPlan


def _linear(plant: Any) -> Any:
    return plant.linear() if hasattr(plant, "linear") else plant


def episode_noise_row(seed: int, n_steps: int, std: float, episode: int = 0) -> np.ndarray:
    """SPEC's measurement noise of one episode."""
    from snnir.noise import episode_noise

    return episode_noise(seed, episode + 1, n_steps, std)[episode]


def lava_episode(plan: GraphPlan, plant: Any, references: Any, *, noise_std: float = 0.0,
                 seed: int = 0, episode: int = 0) -> dict[str, Any]:
    """One closed-loop episode of the (B-network) graph with the plant in Lava. Returns
    `h`, `altitude`, `u` (the u applied at each step) as (B, T) and `rmsae` (B,)."""
    plant = _linear(plant)
    refs = np.asarray(references, dtype=np.float64).ravel()
    n_t = refs.shape[0]
    noise = episode_noise_row(seed, n_t, noise_std, episode)
    g = build(plan, n_t, source="plant", plant=plant, references=refs, noise=noise)
    try:
        g.run(1)
        if n_t > 1:
            g.run(n_t - 1)
        rec = g.record()
    finally:
        g.stop()
    if int(rec["plant_bad"][0]):
        raise ValueError("the closed loop diverged (a non-finite error reached the encoder)")
    h = rec["h"].T
    d = refs[None, :] - h
    rmsae = np.sqrt(np.sum(d * d, axis=1) / n_t)
    return {"h": h, "altitude": rec["altitude"].T, "u": rec["u_applied"].T, "rmsae": rmsae,
            "latency": plan.latency,
            "timing": {"build_s": g.build_s, "compile_s": float(g.compile_s or 0.0),
                       "run_s": g.run_s, "steps": n_t, "processes": len(g.procs)}}


def reference_episode(controller: Any, plant: Any, references: Any, *, noise_std: float = 0.0,
                      seed: int = 0, episode: int = 0, delay: int = 0) -> dict[str, Any]:
    """SPEC's closed-loop episode with a controller of the protocol whose outputs reach the
    plant `delay` steps late (delay 0 is `snnir.episode.run_episodes` exactly)."""
    plant = _linear(plant)
    refs = np.asarray(references, dtype=np.float64).ravel()
    n_t = refs.shape[0]
    noise = episode_noise_row(seed, n_t, noise_std, episode)
    controller.reset()
    line: deque[float] = deque([0.0] * delay)
    h = h_prev = u_prev = 0.0
    sq = 0.0
    hs, meas, us = np.empty(n_t), np.empty(n_t), np.empty(n_t)
    for k in range(n_t):
        measured = h + noise[k]
        e = refs[k] - measured
        line.append(float(controller.step(e)))
        u = line.popleft()
        dd = refs[k] - h
        sq = sq + dd * dd
        hs[k], meas[k], us[k] = h, measured, u
        h, h_prev = plant.step(h, h_prev, u, u_prev), h
        u_prev = u
    return {"h": hs, "altitude": meas, "u": us, "rmsae": float(np.sqrt(sq / n_t))}


def compare_closed_loop(net: Any, plant: Any, references: Any, *, mode: str = "float",
                        noise_std: float = 0.0, seed: int = 0) -> dict[str, Any]:
    """RMSAE of one schedule: Lava loop, CPU loop (no delay) and the reference loop with the
    Lava pipeline's delay; the max |h| difference between Lava and the delayed loop."""
    from backends.loihi_stub import lower

    plan = lower(net, mode)
    lava = lava_episode(plan, plant, references, noise_std=noise_std, seed=seed)
    ctrl = _cpu_controller(net, mode)
    cpu = reference_episode(ctrl["controller"], plant, references, noise_std=noise_std,
                            seed=seed)
    delayed = reference_episode(_cpu_controller(net, mode)["controller"], plant, references,
                                noise_std=noise_std, seed=seed, delay=plan.latency)
    return {
        "mode": mode, "steps": int(np.asarray(references).size), "latency": plan.latency,
        "cpu_backend": ctrl["backend"],
        "rmsae_lava": float(lava["rmsae"][0]), "rmsae_cpu": cpu["rmsae"],
        "rmsae_cpu_delayed": delayed["rmsae"],
        "max_abs_h_lava_vs_delayed": float(np.max(np.abs(lava["h"][0] - delayed["h"]))),
        "max_abs_h_lava_vs_cpu": float(np.max(np.abs(lava["h"][0] - cpu["h"]))),
        "timing": lava["timing"],
    }


def _cpu_controller(net: Any, mode: str) -> dict[str, Any]:
    """The CPU kernel in the matching mode, or the numpy reference without the extension."""
    try:
        import backends.cpu as cpu

        if cpu.AVAILABLE:
            return {"controller": cpu.compile(net, "f64" if mode == "float" else "fixed"),
                    "backend": "cpu" if mode == "float" else "cpu-fixed"}
    except ImportError:  # pragma: no cover - no cpu package at all
        pass
    if mode == "float":
        from snnir.reference import compile as ref_compile

        return {"controller": ref_compile(net), "backend": "reference"}
    from snnir.fixed import compile as fixed_compile

    return {"controller": fixed_compile(net), "backend": "reference-fixed"}
