"""The CPU backend: SPEC's networks compiled into the Rust kernel (`backends.cpu._native`).

    compile(net, mode="f64" | "f32" | "fixed") -> Kernel
    compile_f64 / compile_f32 / compile_fixed(net, **opts)     (the BACKENDS registry)
    evaluate_population(kind, genomes, plant, references, noise_std, seed, ...) -> rmsae

A `Kernel` has the controller protocol of `snnir.reference` (`reset`, `step`, `run`,
`run_record`, `counters`, `step_counters`, `latency = 0`, `backend`) plus `get_state` /
`set_state`. Modes: `f64` equals the numpy reference to 1e-9; `f32` runs neurons, traces and
readout in float32 (the encoder compares in float64); `fixed` runs the quantized IR of
`snnir.quantize` in Lava's integer arithmetic, bit for bit equal to `snnir.fixed`.

Without the extension (a Pi where it was not built) this module still imports; `AVAILABLE`
is False and `compile()` raises a one-line `UserError` naming the numpy fallback.
"""

from __future__ import annotations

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

__all__ = ["AVAILABLE", "MODES", "NOT_BUILT", "SUPPORTED", "Kernel", "compile", "compile_f32",
           "compile_f64", "compile_fixed", "evaluate_population"]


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
        return compile_fixed(net)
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


def compile_f64(net: Any, **opts: Any) -> Any:
    """`--backend cpu`: float64, equal to the reference to 1e-9."""
    return compile(net, "f64", **opts)


def compile_f32(net: Any, **opts: Any) -> Any:
    """`--backend cpu-f32`: float32 neurons, traces and readout."""
    return compile(net, "f32", **opts)


def compile_fixed(net: Any, **_: Any) -> Any:
    """`--backend cpu-fixed`: a quantized network (`snnir-fixed`), or a float SNN quantized
    first with `snnir.quantize.quantize`."""
    native = _require()
    from snnir import quantize as q

    if not isinstance(net, q.QuantizedNetwork):
        if getattr(net, "kind", None) != "snn":
            kind = getattr(net, "kind", net)
            raise UserError(f"fixed point is defined for SNNs only, not {kind!r} networks; "
                            "use --backend cpu or cpu-f32")
        net = q.quantize(net)
    f = net.flat()
    return native.Kernel.snn_fixed(f["edges"], f["w_q"], f["hidden"], f["a_q"], f["traces"],
                                   f["w_out_q"], f["shift"], f["lut"], f["u_max"])


def evaluate_population(kind: str, genomes: Any, plant: Any, references: Any, noise_std: float,
                        seed: int, *, per_episode: bool = False, parallel: bool = True,
                        u_max: float = 3.3, edges: Any = None, hidden: Any = None,
                        dt: float | None = None) -> np.ndarray:
    """Fitness of each genome, as `snnir.episode.evaluate_population` computes it (to 1e-9):
    mean RMSAE over the episodes (N,), or (N, R) with `per_episode`.

    `plant` is a `snnir.episode.LinearPlant` or a (d1, d2, n1, n2) tuple (then `dt` defaults
    to 0.2 s); `references` (R, T) or (T,); the noise is SPEC's generator for `seed`, computed
    once per episode. Runs on all cores (rayon, `RAYON_NUM_THREADS`) without the GIL, single
    threaded with `parallel=False` or in a forked child; the result does not depend on it.
    """
    native = _require()
    from snnir.episode import as_references
    from snnir.nodes import PAPER_EDGES

    if hasattr(plant, "d1"):
        coeffs = (float(plant.d1), float(plant.d2), float(plant.n1), float(plant.n2))
        pdt = float(plant.dt)
    else:
        coeffs = tuple(float(c) for c in plant)  # type: ignore[assignment]
        if len(coeffs) != 4:
            raise ValueError("plant must be a LinearPlant or (d1, d2, n1, n2)")
        pdt = 0.2 if dt is None else float(dt)
    if dt is not None and abs(dt - pdt) > 1e-12:
        raise ValueError(f"the network's dt ({dt} s) differs from the plant's ({pdt} s)")
    g = np.atleast_2d(np.asarray(genomes, dtype=np.float64))
    if g.ndim != 2:
        raise ValueError(f"genomes must be (N, P), got shape {g.shape}")
    refs = np.ascontiguousarray(as_references(references))
    if kind == "snn":
        hid = [5 if hidden is None else int(hidden)]
    elif kind == "ann":
        hid = [3, 2] if hidden is None else [int(h) for h in hidden]
    else:
        hid = []
    e = [float(x) for x in (PAPER_EDGES if edges is None else edges)]
    if not (np.isfinite(noise_std) and noise_std >= 0):
        raise ValueError(f"noise_std must be finite and >= 0, got {noise_std!r}")
    res = native.evaluate_population(kind, np.ascontiguousarray(g), coeffs, refs,
                                     float(noise_std), int(seed) % 2**64, e, hid, float(u_max),
                                     pdt, bool(parallel))
    return res if per_episode else res.mean(axis=1)
