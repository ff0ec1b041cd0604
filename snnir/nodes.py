r"""The primitives of the IR: one frozen dataclass each, parameters only, no stepping code.

What a node *means* is in its docstring; how a step is computed exactly is in `SPEC.md` and
executed by `snnir.reference`. Arrays are float64 numpy arrays; `TYPE` is the tag written to
JSON, and `REGISTRY` maps tags to classes (one place, for loading and for the backends' lists).
Shapes are checked in `__post_init__`; values (theta > 0, finite, ...) in `validate()`, which
reports the field so that `snnir.network` can add the JSON path.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, ClassVar, Union

import numpy as np

from snnir.paper import PAPER_EDGES as PAPER_EDGES  # re-exported: snnir.PAPER_EDGES


class NodeValueError(ValueError):
    """A bad value in a node: `field` (with an optional index suffix) names where."""

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        super().__init__(message)


def _arr(x: Any, ndim: int, name: str) -> np.ndarray:
    a = np.array(x, dtype=np.float64)
    if a.ndim != ndim:
        raise NodeValueError(name, f"expected a {ndim}-d array, got shape {a.shape}")
    a.setflags(write=False)
    return a


def _finite(name: str, a: np.ndarray) -> None:
    bad = np.flatnonzero(~np.isfinite(np.ravel(a)))
    if bad.size:
        idx = np.unravel_index(bad[0], a.shape) if a.ndim else ()
        raise NodeValueError(name + "".join(f"[{i}]" for i in idx),
                             f"must be finite, got {np.ravel(a)[bad[0]]!r}")


def _check(name: str, a: np.ndarray, ok: np.ndarray, what: str) -> None:
    bad = np.flatnonzero(~np.ravel(ok))
    if bad.size:
        idx = np.unravel_index(bad[0], a.shape) if a.ndim else ()
        raise NodeValueError(name + "".join(f"[{i}]" for i in idx),
                             f"{what}, got {float(np.ravel(a)[bad[0]])!r}")


class Node:
    """Base of all IR nodes: JSON conversion driven by the dataclass fields."""

    TYPE: ClassVar[str]

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": self.TYPE}
        for f in fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out

    def validate(self) -> None:  # pragma: no cover - every node overrides
        raise NotImplementedError

    def __eq__(self, other: object) -> bool:
        if type(self) is not type(other):
            return NotImplemented
        return all(
            np.array_equal(getattr(self, f.name), getattr(other, f.name))
            for f in fields(self)  # type: ignore[arg-type]
        )

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class PositionEncoder(Node):
    r"""Position coding of the error: one input neuron per interval, one spike per step.

    With edges :math:`b_0 < \dots < b_{N-2}`, input neuron :math:`j = \#\{i: b_i \le e\}`
    spikes: intervals are closed on the left (SPEC.md, Encoder).
    """

    edges: np.ndarray  # (N-1,) strictly increasing error values [m]

    TYPE: ClassVar[str] = "PositionEncoder"

    def __post_init__(self) -> None:
        object.__setattr__(self, "edges", _arr(self.edges, 1, "edges"))

    @property
    def n_out(self) -> int:
        return int(self.edges.shape[0]) + 1

    def validate(self) -> None:
        if self.edges.shape[0] < 1:
            raise NodeValueError("edges", "needs at least one edge (two input neurons)")
        _finite("edges", self.edges)
        d = np.diff(self.edges)
        bad = np.flatnonzero(d <= 0)
        if bad.size:
            raise NodeValueError(f"edges[{bad[0] + 1}]", "edges must be strictly increasing, "
                                 f"got {self.edges[bad[0]]!r} then {self.edges[bad[0] + 1]!r}")


@dataclass(frozen=True, eq=False)
class LIF(Node):
    r"""Leaky integrate-and-fire layer, discrete time, reset to zero.

    .. math:: v_i[t] = \tau_{v,i} v_i[t-1] + \alpha_{v,i} \sum_j w_{ij} s_j[t];\quad
              z_i[t] = [v_i[t] \ge \theta_i];\quad v_i[t] \leftarrow 0 \text{ where } z_i[t]
    """

    weights: np.ndarray  # (H, N) synaptic weights, hidden i x input j
    theta: np.ndarray    # (H,) firing thresholds, > 0
    tau_v: np.ndarray    # (H,) voltage decay per step, in [0, 1]
    alpha_v: np.ndarray  # (H,) input scaling, >= 0

    TYPE: ClassVar[str] = "LIF"

    def __post_init__(self) -> None:
        object.__setattr__(self, "weights", _arr(self.weights, 2, "weights"))
        h = self.weights.shape[0]
        for name in ("theta", "tau_v", "alpha_v"):
            a = _arr(getattr(self, name), 1, name)
            if a.shape[0] != h:
                raise NodeValueError(name, f"expected {h} values (one per hidden neuron), "
                                     f"got {a.shape[0]}")
            object.__setattr__(self, name, a)

    @property
    def n_in(self) -> int:
        return int(self.weights.shape[1])

    @property
    def n_out(self) -> int:
        return int(self.weights.shape[0])

    def validate(self) -> None:
        if self.weights.size == 0:
            raise NodeValueError("weights", "must have at least one hidden neuron and input")
        for name in ("weights", "theta", "tau_v", "alpha_v"):
            _finite(name, getattr(self, name))
        _check("theta", self.theta, self.theta > 0, "threshold must be > 0")
        _check("tau_v", self.tau_v, (self.tau_v >= 0) & (self.tau_v <= 1),
               "decay must be in [0, 1]")
        _check("alpha_v", self.alpha_v, self.alpha_v >= 0, "alpha must be >= 0")


@dataclass(frozen=True, eq=False)
class Trace(Node):
    r"""Spike traces of the hidden layer: non-spiking leaky integrators.

    .. math:: X_i[t] = \tau_{t,i} X_i[t-1] + \alpha_{t,i} z_i[t]
    """

    tau_t: np.ndarray    # (H,) trace decay per step, in [0, 1]
    alpha_t: np.ndarray  # (H,) trace increment per spike, >= 0

    TYPE: ClassVar[str] = "Trace"

    def __post_init__(self) -> None:
        object.__setattr__(self, "tau_t", _arr(self.tau_t, 1, "tau_t"))
        a = _arr(self.alpha_t, 1, "alpha_t")
        if a.shape != self.tau_t.shape:
            raise NodeValueError("alpha_t", f"expected {self.tau_t.shape[0]} values like tau_t, "
                                 f"got {a.shape[0]}")
        object.__setattr__(self, "alpha_t", a)

    @property
    def n_in(self) -> int:
        return int(self.tau_t.shape[0])

    n_out = n_in

    def validate(self) -> None:
        _finite("tau_t", self.tau_t)
        _finite("alpha_t", self.alpha_t)
        _check("tau_t", self.tau_t, (self.tau_t >= 0) & (self.tau_t <= 1),
               "decay must be in [0, 1]")
        _check("alpha_t", self.alpha_t, self.alpha_t >= 0, "alpha must be >= 0")


@dataclass(frozen=True, eq=False)
class TanhReadout(Node):
    r"""Non-spiking output neuron: :math:`u = u_{max} \tanh(\sum_i w_i X_i)`."""

    weights: np.ndarray  # (H,) readout weights
    u_max: float = 3.3   # output limit [V]

    TYPE: ClassVar[str] = "TanhReadout"

    def __post_init__(self) -> None:
        object.__setattr__(self, "weights", _arr(self.weights, 1, "weights"))
        object.__setattr__(self, "u_max", _scalar(self.u_max, "u_max"))

    @property
    def n_in(self) -> int:
        return int(self.weights.shape[0])

    def validate(self) -> None:
        _finite("weights", self.weights)
        _positive("u_max", self.u_max)


class _Affine(Node):
    """What DenseTanh and LinearClamp share: `y = W x + b` with `weights` (m, n), `bias` (m)."""

    weights: np.ndarray
    bias: np.ndarray

    def __post_init__(self) -> None:
        _dense_init(self)

    @property
    def n_in(self) -> int:
        return int(self.weights.shape[1])

    @property
    def n_out(self) -> int:
        return int(self.weights.shape[0])

    def validate(self) -> None:
        _finite("weights", self.weights)
        _finite("bias", self.bias)


@dataclass(frozen=True, eq=False)
class DenseTanh(_Affine):
    r"""Dense layer with tanh activation (ANN): :math:`y = \tanh(W x + b)`."""

    weights: np.ndarray  # (m, n)
    bias: np.ndarray     # (m,)

    TYPE: ClassVar[str] = "DenseTanh"


@dataclass(frozen=True, eq=False)
class LinearClamp(_Affine):
    r"""Linear output clamped to the actuator range.

    .. math:: u = \mathrm{clip}(W x + b, \pm u_{max})
    """

    weights: np.ndarray  # (1, n)
    bias: np.ndarray     # (1,)
    u_max: float = 3.3   # output limit [V]

    TYPE: ClassVar[str] = "LinearClamp"

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "u_max", _scalar(self.u_max, "u_max"))
        if self.weights.shape[0] != 1:
            raise NodeValueError("weights", f"the output layer has one output, got "
                                 f"{self.weights.shape[0]} rows")

    def validate(self) -> None:
        super().validate()
        _positive("u_max", self.u_max)


@dataclass(frozen=True, eq=False)
class PID(Node):
    r"""Discrete PID with trapezoidal integral and anti-windup (SPEC.md, PID).

    .. math:: u = K_p e + K_d \dot e + K_i \int e \, dt, \quad |u| \le u_{max}
    """

    kp: float            # proportional gain [V/m]
    ki: float            # integral gain [V/(m s)]
    kd: float            # derivative gain [V s/m]
    u_max: float = 3.3   # output limit [V]

    TYPE: ClassVar[str] = "PID"

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd", "u_max"):
            object.__setattr__(self, name, _scalar(getattr(self, name), name))

    def validate(self) -> None:
        for name in ("kp", "ki", "kd"):
            if not np.isfinite(getattr(self, name)):
                raise NodeValueError(name, f"must be finite, got {getattr(self, name)!r}")
        _positive("u_max", self.u_max)


def _scalar(x: Any, name: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float, np.floating, np.integer)):
        raise NodeValueError(name, f"expected a number, got {type(x).__name__}")
    return float(x)


def _positive(name: str, x: float) -> None:
    if not (np.isfinite(x) and x > 0):
        raise NodeValueError(name, f"must be a finite number > 0, got {x!r}")


def _dense_init(node: Any) -> None:
    object.__setattr__(node, "weights", _arr(node.weights, 2, "weights"))
    b = _arr(node.bias, 1, "bias")
    if b.shape[0] != node.weights.shape[0]:
        raise NodeValueError("bias", f"expected {node.weights.shape[0]} values (one per row of "
                             f"weights), got {b.shape[0]}")
    object.__setattr__(node, "bias", b)


AnyNode = Union[PositionEncoder, LIF, Trace, TanhReadout, DenseTanh, LinearClamp, PID]

#: The one type registry: JSON tag -> class.
REGISTRY: dict[str, type[Node]] = {
    cls.TYPE: cls for cls in (PositionEncoder, LIF, Trace, TanhReadout, DenseTanh, LinearClamp, PID)
}
