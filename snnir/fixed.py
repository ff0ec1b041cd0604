"""The numpy fixed-point reference: a quantized SNN (`snnir.quantize`) stepped in Lava's
integers, literally as SPEC.md's "Fixed point" section writes it. The `reference-fixed`
backend, and the oracle that `cpu-fixed` (and the Lava and C executors) match bit for bit.

    compile(net_or_qnet) -> FixedController     (a float SNN is quantized first)

The controller has the protocol of `snnir.reference` (reset, step, run, run_record, counters,
step_counters, latency = 0); `u` is float64 (`LUT value * u_max / 32767`), all state int64.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from snnir.protocol import StepController, check_error
from snnir.quantize import (
    ACT_SHIFT,
    DECAY_UNITY,
    MAX_UV,
    VTH_SHIFT,
    QuantizedNetwork,
    quantize,
)
from snnir.reference import encode

# ---------------------------------------------------------------------------- Lava's rules


def decay(x: np.ndarray, d: np.ndarray) -> np.ndarray:
    """`PyLifModelBitAcc`: `sign(x (4096 - d)) * (|x (4096 - d)| >> 12)` (toward zero)."""
    p = x.astype(np.int64) * (DECAY_UNITY - d)
    return np.sign(p) * np.right_shift(np.abs(p), 12)


def wrap_u(x: np.ndarray) -> np.ndarray:
    """Lava's 24-bit wrap of the current, including its use of the unwrapped x."""
    w = np.where(x > MAX_UV, x - 2 * MAX_UV, x)
    return np.where(w <= -MAX_UV, x + 2 * MAX_UV, w)


def clip_v(x: np.ndarray) -> np.ndarray:
    return np.clip(x, -MAX_UV + 1, MAX_UV - 1)


def weight_shift(a: np.ndarray, e: np.ndarray) -> np.ndarray:
    """`PyDenseModelBitAcc`: `a << e` if e > 0 else `a >> -e` (arithmetic)."""
    return np.where(e > 0, np.left_shift(a, np.maximum(e, 0)), np.right_shift(a, np.maximum(-e, 0)))


def compartment(u: np.ndarray, v: np.ndarray, a_in: np.ndarray, g: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One Lava LIF step for Dense output `a_in`; `g` rows (du, dv, vth, bias, weight_exp).
    Returns (u, v, spikes)."""
    u = wrap_u(decay(u, g[:, 0] + 1) + np.left_shift(a_in, ACT_SHIFT))
    v = clip_v(decay(v, g[:, 1]) + u + g[:, 3])
    z = v > np.left_shift(g[:, 2], VTH_SHIFT)
    return u, np.where(z, 0, v), z


def fixed_counts(n_edges: int, h: int, spikes: int) -> dict[str, int]:
    """SPEC's op counts of one fixed-point SNN step ("Op counters in fixed point")."""
    return {
        "steps": 1, "input_spikes": 1, "synaptic_events": h + spikes, "neuron_updates": 2 * h,
        "spikes": spikes, "float_add": 0, "float_mul": 1,
        "int_add": 3 * 2 * h + (h - 1) + 1, "int_mul": 2 * 2 * h + h,
        "int_shift": 2 * 2 * h + 2 * (h + spikes) + 1,
        "compare": n_edges + 5 * 2 * h + 2, "transcendental": 0,
        "mem_reads": n_edges + (h + spikes) + 5 * 2 * h + h + 2,
    }


# ---------------------------------------------------------------------------- controller


class FixedController(StepController):
    """A quantized SNN behind the controller protocol (the `reference-fixed` backend)."""

    backend = "reference-fixed"
    latency = 0

    def __init__(self, qnet: QuantizedNetwork) -> None:
        self.qnet = qnet
        f = qnet.flat()
        self.edges = f.edges
        self.w_q = f.w_q
        self.g_h = f.hidden
        self.a_q = f.a_q
        self.g_t = f.traces
        self.w_out = f.w_out_q
        self.shift = f.shift
        self.lut = f.lut
        self.u_scale = f.u_max / 32767.0
        self.reset()

    def reset(self) -> None:
        h = self.w_out.shape[0]
        self.u = np.zeros(h, dtype=np.int64)
        self.v = np.zeros(h, dtype=np.int64)
        self.u_trace = np.zeros(h, dtype=np.int64)
        self.x = np.zeros(h, dtype=np.int64)
        self.reset_counters()

    def readout(self, x: np.ndarray) -> float:
        acc = 0
        for w, xi in zip(self.w_out.tolist(), x.tolist()):   # int64 sum, left to right
            acc += w * xi
        k = self.shift
        idx = (acc + (1 << (k - 1))) >> k if k > 0 else acc
        m = self.lut.shape[0] - 1
        idx = max(-m, min(m, idx))
        t = int(self.lut[abs(idx)]) * (1 if idx >= 0 else -1)
        return float(t) * self.u_scale

    def step(self, error: float) -> float:
        e = check_error(error)
        j = int(encode(self.edges, np.array([e]))[0])
        a = weight_shift(self.w_q[:, j], self.g_h[:, 4])
        self.u, self.v, z = compartment(self.u, self.v, a, self.g_h)
        a_t = np.where(z, weight_shift(self.a_q, self.g_t[:, 4]), 0)
        self.u_trace, self.x, _ = compartment(self.u_trace, self.x, a_t, self.g_t)
        self.last_spikes = z
        self.count(fixed_counts(self.edges.shape[0], z.shape[0], int(z.sum())))
        return self.readout(self.x)

    def get_state(self) -> dict[str, np.ndarray]:
        return {"u": self.u.copy(), "v": self.v.copy(), "u_trace": self.u_trace.copy(),
                "x": self.x.copy()}


def compile(net: Any, **_: Any) -> FixedController:  # noqa: A001 - backend entry point
    """The fixed-point reference executor of a quantized network (or of a float SNN, quantized
    first)."""
    from nbcore.errors import UserError

    if not isinstance(net, QuantizedNetwork):
        if getattr(net, "kind", None) != "snn":
            raise UserError(f"fixed point is defined for SNNs only, not "
                            f"{getattr(net, 'kind', net)!r} networks")
        net = quantize(net)
    return FixedController(net)
