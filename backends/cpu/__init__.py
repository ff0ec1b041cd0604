"""The CPU backend: SPEC's networks compiled into the Rust kernel (`backends.cpu._native`).

    compile(net, mode="f64" | "f32" | "fixed") -> Kernel   (executors cpu, cpu-f32, cpu-fixed)
    evaluate_population(layout, genomes, scenario) -> rmsae    (the `rust` evolution engine)
    evaluate_population_f32(layout, genomes, scenario)         (`rust-f32`: float32 lanes)

A `Kernel` has the controller protocol of `snnir.reference` (`reset`, `step`, `run`,
`run_record`, `counters`, `step_counters`, `latency = 0`, `backend`) plus `get_state` /
`set_state`. Modes: `f64` equals the numpy reference to 1e-9; `f32` runs neurons, traces and
readout in float32 (the encoder compares in float64); `fixed` runs the quantized IR of
`snnir.quantize` in Lava's integer arithmetic, bit for bit equal to `snnir.fixed`.

Without the extension (a Pi where it was not built) this module still imports; `AVAILABLE`
is False and `compile()` raises a one-line `UserError` naming the numpy fallback.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from nbcore.errors import UserError

try:
    from backends.cpu import _native
    from backends.cpu._native import Kernel
except ImportError:  # pragma: no cover - exercised by a subprocess test
    _native = None  # type: ignore[assignment]
    Kernel = None  # type: ignore[assignment,misc]

AVAILABLE: bool = _native is not None

NOT_BUILT = ("the CPU kernel extension (backends.cpu._native) is not built; build it with "
             "`make native`, or use the numpy reference (--backend reference)")

MODES = ("f64", "f32", "fixed")

#: IR node types this backend compiles (equal to the kernel's own list).
SUPPORTED: frozenset[str] = frozenset(
    ("PositionEncoder", "LIF", "Trace", "TanhReadout", "DenseTanh", "LinearClamp", "PID"))

#: The extension's version (None when it is not built).
KERNEL_VERSION: str | None = getattr(_native, "__version__", None)

__all__ = ["AVAILABLE", "KERNEL_VERSION", "MODES", "NOT_BUILT", "PRECISIONS", "SUPPORTED",
           "Kernel", "compile", "evaluate_population", "evaluate_population_f32", "flight_args"]

#: Precisions of the population evaluator's controllers.
PRECISIONS = ("f64", "f32")


def _require() -> Any:
    if _native is None:
        raise UserError(NOT_BUILT)
    return _native


def compile(net: Any, mode: str = "f64", **_: Any) -> Any:  # noqa: A001 - backend entry point
    """The CPU kernel of `net` (a `snnir.Network`; for `mode="fixed"` also a quantized one)."""
    native = _require()
    if mode not in MODES:
        raise UserError(f"unknown mode {mode!r} (expected one of {', '.join(MODES)})")
    if mode == "fixed":
        return _compile_fixed(native, net)
    from snnir.network import Network

    if not isinstance(net, Network):
        raise UserError(f"mode {mode!r} needs a float network (snnir), got {type(net).__name__}")
    if net.kind == "snn":
        enc, lif, tr, out = net.nodes
        return native.Kernel.snn(enc.edges, lif.weights, lif.theta, lif.tau_v, lif.alpha_v,
                                 tr.tau_t, tr.alpha_t, out.weights, out.u_max, mode)
    if net.kind == "ann":
        return native.Kernel.ann([(n.weights, n.bias) for n in net.nodes], net.u_max, mode)
    (p,) = net.nodes
    return native.Kernel.pid(p.kp, p.ki, p.kd, net.dt, p.u_max, mode)


def _compile_fixed(native: Any, net: Any) -> Any:
    """A quantized network (`snnir-fixed`), or a float SNN quantized first with
    `snnir.quantize.quantize`."""
    from snnir import quantize

    if not isinstance(net, quantize.QuantizedNetwork):
        if getattr(net, "kind", None) != "snn":
            kind = getattr(net, "kind", net)
            raise UserError(f"fixed point is defined for SNNs only, not {kind!r} networks; "
                            "use --backend cpu or cpu-f32")
        net = quantize.quantize(net)
    f = net.flat()
    return native.Kernel.snn_fixed(f.edges, f.w_q, f.hidden, f.a_q, f.traces, f.w_out_q,
                                   f.shift, f.lut, f.u_max)


def evaluate_population(layout: Any, genomes: Any, scenario: Any, *, per_episode: bool = False,
                        parallel: bool = True, precision: str = "f64") -> np.ndarray:
    """Fitness of each genome, as `snnir.episode.evaluate_population` computes it (to 1e-9):
    mean RMSAE over the scenario's episodes (N,), or (N, R) with `per_episode`; +inf where an
    episode diverged.

    `layout` is a `snnir.genome.Layout` (its offsets and sizes go to the kernel), `scenario` a
    `snnir.episode.Scenario`: SPEC's episode (`episode::spec`: lane groups of 32 controllers;
    the plain episode bit for bit the evaluator before issue 19, kept as
    `_native.evaluate_population_baseline` for the benchmark), or the flight model's
    (`Scenario.of_flight`, SPEC section 5b: `episode::flight`), with the effort term
    `effort * TV(u) / T` added as numpy adds it. `precision="f32"` (SPEC's episodes only)
    runs the controllers in float32 on 64-lane groups, for search: not equal to numpy to
    1e-9 (BENCHMARKS.md measures how it ranks evolved populations); the plant, the errors and
    the scores stay float64. The noise and the flight model's draws are
    SPEC section 6's generator for the scenario's seed, computed once per episode. Runs on
    all cores (rayon, `RAYON_NUM_THREADS`) without the GIL, single threaded with
    `parallel=False` or in a forked child; the result does not depend on it.
    """
    native = _require()
    from snnir.episode import check_dt

    check_dt(layout.dt, scenario)
    g = np.atleast_2d(np.asarray(genomes, dtype=np.float64))
    if g.ndim != 2:
        raise ValueError(f"genomes must be (N, P), got shape {g.shape}")
    if precision not in PRECISIONS:
        raise UserError(f"unknown precision {precision!r} (expected f64 or f32)")
    extras = scenario.extras - {"effort"}
    if scenario.flight is not None and precision != "f64":
        raise UserError("precision f32 is for SPEC's episodes; the flight model runs in f64")
    if scenario.flight is not None:
        rmsae, tv = native.evaluate_flight(
            layout.native(), np.ascontiguousarray(g),
            flight_args(scenario.flight, scenario.n_episodes, scenario.n_steps, scenario.seed),
            np.ascontiguousarray(scenario.references), int(scenario.seed) % 2**64,
            bool(parallel))
    elif extras or scenario.effort:
        rmsae, tv = native.evaluate_episodes(
            layout.native(), np.ascontiguousarray(g), scenario.plant.coefficients,
            np.ascontiguousarray(scenario.references), float(scenario.noise_std),
            int(scenario.seed) % 2**64, int(scenario.delay),
            None if scenario.dropout is None else np.ascontiguousarray(scenario.dropout,
                                                                       dtype=np.bool_),
            bool(parallel), precision)
    else:
        # SPEC's plain episode: bit for bit the evaluator before issue 19 (the paper preset's
        # digests), without the total variation
        rmsae = native.evaluate_population(layout.native(), np.ascontiguousarray(g),
                                           scenario.plant.coefficients,
                                           np.ascontiguousarray(scenario.references),
                                           float(scenario.noise_std),
                                           int(scenario.seed) % 2**64, bool(parallel), precision)
        tv = None
    f = rmsae
    if scenario.effort:
        f = f + scenario.effort * tv / scenario.n_steps
    return f if per_episode else f.mean(axis=1)


def evaluate_population_f32(layout: Any, genomes: Any, scenario: Any, *,
                            per_episode: bool = False, parallel: bool = True) -> np.ndarray:
    """`evaluate_population(..., precision="f32")`: the `rust-f32` evolution engine
    (`evolve --precision f32`)."""
    return evaluate_population(layout, genomes, scenario, per_episode=per_episode,
                               parallel=parallel, precision="f32")


def flight_args(model: Any, n_episodes: int, n_ticks: int, seed: int) -> dict[str, Any]:
    """`snnir.flight.FlightModel` resolved for the kernel: the fine plant and start altitude of
    each episode, the frame timeline of `n_ticks` ticks, the radar table and the specs (one
    definition: `snnir.flight` computes the timeline and the plants)."""
    args = dict(_model_args(model, n_ticks))
    args["plants"] = [tuple(float(c) for c in p) for p in model.fine_plants(seed, n_episodes)]
    args["h0"] = [float(model.h0)] * n_episodes
    return args


@functools.lru_cache(maxsize=16)
def _model_args(model: Any, n_ticks: int) -> tuple[tuple[str, Any], ...]:
    """The parts of `flight_args` that depend on the model and the ticks only (the timeline's
    exact rationals cost more than a generation's evaluation: computed once per model)."""
    from snnir import flight

    tl = flight.timeline(model, n_ticks)
    frames = [(k, float(t), int(j)) for k, fr in enumerate(tl.ticks) for (_, t, j) in fr]
    radar = model.radar_model()
    f, a, s = model.filter, model.actuator, model.supervisor
    return tuple({
        "dt": float(model.dt), "fine_steps": int(model.fine_steps),
        "floor": float(model.floor), "frames": frames,
        "radar": tuple([float(v) for v in col] for col in
                       (radar.altitude, radar.p_valid, radar.bias, radar.sd)),
        "noise_std": float(model.noise_std), "dropout": float(model.dropout),
        "filter_method": f.method,
        "filter": (int(f.window), int(f.keep), int(f.min_readings), float(f.max_climb_rate),
                   float(f.margin), float(f.stale_timeout), int(f.reacquire),
                   (float(f.gate[0]), float(f.gate[1]))),
        "actuator": (float(a.u_max), float(a.speed_max), float(a.dead_zone),
                     float(a.hysteresis), int(a.duty_levels or 0), float(a.servo_flip_s),
                     float(a.up_deg), float(a.down_deg), float(a.substep)),
        "supervisor": (float(s.stale_timeout), float(s.zero_s), float(s.descent_u),
                       float(s.descent_s), int(s.resume_valid),
                       (float(s.envelope[0]), float(s.envelope[1])), float(s.envelope_u)),
    }.items())
