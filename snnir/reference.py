"""The numpy reference: SPEC.md executed literally, in float64. Every backend's oracle.

The math is in pure, batched step functions `(params, state, error) -> (u, state, ...)`
whose arrays carry a leading batch axis B (one row per network), so the same code runs one
controller on the Pi and a whole population in the fallback evaluator. `compile(net)` wraps
them in the controller protocol shared by every backend:

    reset()                 state back to zero
    step(error) -> u        one control step (NaN or Inf error raises ValueError)
    run(errors) -> u[T]     many steps
    counters() -> dict      SPEC's op counters, summed since the last reset
    step_counters() -> dict the op counters of the last step
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from snnir.network import Network
from snnir.protocol import COUNTERS as COUNTERS  # re-exported: SPEC's counter names
from snnir.protocol import StepController, check_error

# ---------------------------------------------------------------------------- SNN


class SNNParams(NamedTuple):
    edges: np.ndarray     # (N-1,) encoder edges, shared by the batch
    w: np.ndarray         # (B, H, N)
    theta: np.ndarray     # (B, H)
    tau_v: np.ndarray     # (B, H)
    alpha_v: np.ndarray   # (B, H)
    tau_t: np.ndarray     # (B, H)
    alpha_t: np.ndarray   # (B, H)
    w_out: np.ndarray     # (B, H)
    u_max: float


class SNNState(NamedTuple):
    v: np.ndarray         # (B, H) membrane voltages
    x: np.ndarray         # (B, H) spike traces


def encode(edges: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Index of the input neuron that spikes: the number of edges <= e (SPEC, Encoder)."""
    return np.searchsorted(edges, e, side="right")


def snn_step(p: SNNParams, s: SNNState, e: np.ndarray) -> tuple[np.ndarray, SNNState, np.ndarray]:
    """One SNN step for errors e (B,): returns u (B,), the new state and the spikes (B, H)."""
    j = encode(p.edges, e)
    w_j = np.take_along_axis(p.w, j[:, None, None], axis=2)[:, :, 0]     # (B, H): column j
    v = p.tau_v * s.v + p.alpha_v * w_j
    z = v >= p.theta
    v = np.where(z, 0.0, v)
    x = p.tau_t * s.x + p.alpha_t * z
    u = p.u_max * np.tanh(_dot(p.w_out, x))
    return u, SNNState(v, x), z


def _dot(w: np.ndarray, x: np.ndarray) -> np.ndarray:
    """sum_i w_i x_i, accumulated left to right (the order SPEC fixes)."""
    acc = w[..., 0] * x[..., 0]
    for i in range(1, w.shape[-1]):
        acc = acc + w[..., i] * x[..., i]
    return acc


def snn_params(nets: list[Network]) -> SNNParams:
    encs = [n.nodes[0] for n in nets]
    if any(not np.array_equal(encs[0].edges, e.edges) for e in encs):
        raise ValueError("a batch of SNNs must share the encoder edges")
    lifs = [n.nodes[1] for n in nets]
    trs = [n.nodes[2] for n in nets]
    outs = [n.nodes[3] for n in nets]
    u_max = {o.u_max for o in outs}
    if len(u_max) != 1:
        raise ValueError("a batch of SNNs must share u_max")
    return SNNParams(
        encs[0].edges, np.stack([lf.weights for lf in lifs]), np.stack([lf.theta for lf in lifs]),
        np.stack([lf.tau_v for lf in lifs]), np.stack([lf.alpha_v for lf in lifs]),
        np.stack([t.tau_t for t in trs]), np.stack([t.alpha_t for t in trs]),
        np.stack([o.weights for o in outs]), u_max.pop())


def snn_counts(n_edges: int, h: int, spikes: int) -> dict[str, int]:
    """SPEC's op counts of one SNN step with `spikes` hidden spikes (SPEC, Op counters)."""
    return {
        "steps": 1, "input_spikes": 1, "synaptic_events": h + spikes,
        "neuron_updates": 2 * h, "spikes": spikes,
        "float_add": h + spikes + (h - 1), "float_mul": h + h + h + 1,
        "int_add": 0, "int_mul": 0, "int_shift": 0,
        "compare": n_edges + h, "transcendental": 1,
        "mem_reads": n_edges + h + 3 * h + 2 * h + spikes + h + 1,
    }


# ---------------------------------------------------------------------------- ANN


class ANNParams(NamedTuple):
    layers: tuple[tuple[np.ndarray, np.ndarray], ...]  # ((B, m, n), (B, m)) per layer
    u_max: float


def ann_step(p: ANNParams, e: np.ndarray) -> np.ndarray:
    """u (B,) for errors e (B,): tanh layers, then a linear output clamped to +-u_max."""
    hidden = ann_hidden(p, e)
    x = hidden[-1] if hidden else e[:, None]
    w, b = p.layers[-1]
    return np.clip(_matvec(w, x) + b, -p.u_max, p.u_max)[:, 0]


def ann_hidden(p: ANNParams, e: np.ndarray) -> list[np.ndarray]:
    """The tanh layers' activations, (B, m) each from the input side, for errors e (B,)."""
    x = e[:, None]
    out = []
    for wh, bh in p.layers[:-1]:
        x = np.tanh(_matvec(wh, x) + bh)
        out.append(x)
    return out


def _matvec(w: np.ndarray, x: np.ndarray) -> np.ndarray:
    return _dot(w, x[:, None, :])


def ann_params(nets: list[Network]) -> ANNParams:
    n_layers = {len(n.nodes) for n in nets}
    if len(n_layers) != 1:
        raise ValueError("a batch of ANNs must share their layer sizes")
    layers = tuple(
        (np.stack([n.nodes[i].weights for n in nets]), np.stack([n.nodes[i].bias for n in nets]))
        for i in range(n_layers.pop())
    )
    return ANNParams(layers, nets[0].u_max)


def ann_counts(net: Network) -> dict[str, int]:
    macs = sum(layer.weights.size for layer in net.nodes)
    units = sum(layer.weights.shape[0] for layer in net.nodes)
    tanh_units = sum(layer.weights.shape[0] for layer in net.nodes[:-1])
    return {
        "steps": 1, "input_spikes": 0, "synaptic_events": macs, "neuron_updates": units,
        "spikes": 0, "float_add": macs, "float_mul": macs, "int_add": 0, "int_mul": 0,
        "int_shift": 0, "compare": 2, "transcendental": tanh_units, "mem_reads": macs + units,
    }


# ---------------------------------------------------------------------------- PID


class PIDParams(NamedTuple):
    kp: np.ndarray   # (B,)
    ki: np.ndarray   # (B,)
    kd: np.ndarray   # (B,)
    dt: float
    u_max: float


class PIDState(NamedTuple):
    integral: np.ndarray   # (B,) I_{k-1}
    e_prev: np.ndarray     # (B,) e_{k-1}
    started: bool          # False before the first step: e_{-1} = e_0


def pid_step(p: PIDParams, s: PIDState, e: np.ndarray) -> tuple[np.ndarray, PIDState]:
    """SPEC, PID: trapezoidal integral, clamp, and anti-windup (keep I_{k-1} when clamped)."""
    e_prev = s.e_prev if s.started else e
    i_new = s.integral + p.ki * p.dt * (e + e_prev) / 2.0
    u_star = p.kp * e + p.kd * (e - e_prev) / p.dt + i_new
    u = np.clip(u_star, -p.u_max, p.u_max)
    integral = np.where(u != u_star, s.integral, i_new)
    return u, PIDState(integral, e, True)


def pid_params(nets: list[Network]) -> PIDParams:
    pids = [n.nodes[0] for n in nets]
    return PIDParams(np.array([q.kp for q in pids]), np.array([q.ki for q in pids]),
                     np.array([q.kd for q in pids]), nets[0].dt, nets[0].u_max)


PID_COUNTS: dict[str, int] = {
    "steps": 1, "input_spikes": 0, "synaptic_events": 0, "neuron_updates": 0, "spikes": 0,
    "float_add": 5, "float_mul": 3, "int_add": 0, "int_mul": 0, "int_shift": 0,
    "compare": 2, "transcendental": 0, "mem_reads": 6,
}


# ---------------------------------------------------------------------------- batch + protocol


class Batch:
    """B networks of one kind stepped together (the reference population evaluator)."""

    def __init__(self, nets: list[Network]) -> None:
        if not nets:
            raise ValueError("a batch needs at least one network")
        kinds = {n.kind for n in nets}
        if len(kinds) != 1:
            raise ValueError(f"a batch must hold one kind, got {sorted(kinds)}")
        self.kind = kinds.pop()
        self.size = len(nets)
        self.dt = nets[0].dt
        if self.kind == "snn":
            self.params: Any = snn_params(nets)
        elif self.kind == "ann":
            self.params = ann_params(nets)
        else:
            self.params = pid_params(nets)
        self.reset()

    def reset(self) -> None:
        b = self.size
        if self.kind == "snn":
            h = self.params.theta.shape[1]
            self.state: Any = SNNState(np.zeros((b, h)), np.zeros((b, h)))
        elif self.kind == "pid":
            self.state = PIDState(np.zeros(b), np.zeros(b), False)
        else:
            self.state = None
        self.spikes: np.ndarray | None = None

    def step(self, e: np.ndarray) -> np.ndarray:
        e = np.asarray(e, dtype=np.float64)
        if not np.all(np.isfinite(e)):
            raise ValueError(f"error must be finite, got {e[~np.isfinite(e)][0]!r}")
        if self.kind == "snn":
            u, self.state, self.spikes = snn_step(self.params, self.state, e)
        elif self.kind == "ann":
            u = ann_step(self.params, e)
        else:
            u, self.state = pid_step(self.params, self.state, e)
        return u


class ReferenceController(StepController):
    """One network behind the controller protocol, executed by the reference."""

    backend = "reference"

    def __init__(self, net: Network) -> None:
        self.net = net
        self._batch = Batch([net])
        if net.kind == "snn":
            self._n_edges = net.nodes[0].edges.shape[0]
            self._h = net.nodes[1].n_out
        self._fixed_counts = (ann_counts(net) if net.kind == "ann" else
                              PID_COUNTS if net.kind == "pid" else None)
        self.reset()

    def reset(self) -> None:
        self._batch.reset()
        self.reset_counters()

    def step(self, error: float) -> float:
        u = float(self._batch.step(np.array([check_error(error)]))[0])
        if self.net.kind == "snn":
            self.last_spikes = self._batch.spikes[0].copy()
            self.count(snn_counts(self._n_edges, self._h, int(self.last_spikes.sum())))
        else:
            self.count(dict(self._fixed_counts))  # type: ignore[arg-type]
        return u

    def get_state(self) -> dict[str, Any]:
        """The state as the CPU kernel's `get_state` gives it (copies): SNN `v`, `x` (H,);
        PID `integral`, `e_prev` (1,) and `started`; ANN none."""
        s = self._batch.state
        if self.net.kind == "snn":
            return {"v": s.v[0].copy(), "x": s.x[0].copy()}
        if self.net.kind == "pid":
            return {"integral": s.integral.copy(), "e_prev": s.e_prev.copy(),
                    "started": bool(s.started)}
        return {}


def compile(net: Network, **_: Any) -> ReferenceController:  # noqa: A001 - backend entry point
    """The reference executor of `net` (the `reference` backend)."""
    return ReferenceController(net)


@dataclass(frozen=True)
class OpCounts:
    """Per-step op counts of a network as SPEC defines them (spikes taken as a parameter)."""

    net: Network

    def per_step(self, spikes: int = 0) -> dict[str, int]:
        if self.net.kind == "snn":
            return snn_counts(self.net.nodes[0].edges.shape[0], self.net.nodes[1].n_out, spikes)
        if self.net.kind == "ann":
            return ann_counts(self.net)
        return dict(PID_COUNTS)
