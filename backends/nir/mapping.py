"""snnir <-> NIR: the definitions both directions share (snnir/SPEC.md, section 11).

NIR nodes are continuous-time; this mapping reads every node as its forward-Euler step of one
graph step `dt` (the graph's `metadata["dt"]`, chosen with `compile --nir-dt`):

    LIF  v += dt/tau ((v_leak - v) + r I);  z = v > v_threshold;  v = v_reset where z
    LI   v += dt/tau ((v_leak - v) + r I)
    IF   v += dt r I;  z = v > v_threshold;  v = v_reset where z
    I    v += dt r I

so a node of decay `d` and input gain `g` is `v = d v + g I` with `d = 1 - dt/tau` (1 for IF, I)
and `g = dt r / tau` (`dt r` for IF, I). What the peers were measured to do with these nodes
(docs/NIR_PEERS.md) fixes the choices below:

- **r = 1, the gain folded into the weights** (default): Norse 1.1 ignores `r` (it steps
  `v += dt/tau (I - v)`), so the synaptic weights carry `alpha_v W / g` and `r` is 1.
  `--nir-r tau/dt` writes `r = tau/dt` (g = 1) instead: snnTorch 1.0 divides the threshold by
  `r dt/tau` and needs it equal for the whole layer.
- **Decay 1**: `finite` (default) keeps one LIF/LI per layer with `tau = dt * 2^60`
  (`1 - 2^-60` rounds to 1.0 in float64 and float32); `split` writes the neurons of decay 1 as
  `IF` / `I` nodes with `r = 1/dt` (so `dt r = 1`, which is what Norse's IAFCell steps), one
  branch per decay class. Measured: Norse 1.1 and snnTorch 1.0 run only the finite form
  (Norse's executor keeps one input of a node with two; snnTorch asserts IF's r == 1), nirtorch
  with `backends.nir.torch_nodes.node_map` both.
- **alpha_t** is folded into the readout weights (`w_out alpha_t / g_t`): no peer maps `Scale`.
  Norse 1.1 and snnTorch 1.0 map no LI either: `--nir-core` writes the graph up to the LIF.
- **Thresholds**: NIR spikes on `>`, snnir on `>=`. `v_threshold` is the largest float32 below
  theta, so `v > v_threshold` is `v >= theta` for every float32 v (every torch peer's default);
  for a float64 v the two differ in the one-float32-ulp band `(v_threshold, theta)`. The
  float64-exact `nextafter(theta, -inf)` is the node's `neuroblimp_v_threshold_f64`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

#: Graph metadata keys and the format of this mapping.
FORMAT_KEY = "neuroblimp_format"
VERSION_KEY = "neuroblimp_version"
FORMAT = "snnir-nir"
VERSION = 2
#: tau / dt for a decay of exactly 1 written in finite form: 1 - 2^-60 rounds to 1.0.
NO_LEAK = float(2.0**60)
R_MODES = ("1", "tau/dt")
DECAY_ONE = ("finite", "split")


@dataclass(frozen=True)
class ExportOptions:
    """How `compile --target nir` writes a graph (the `compile` options of the same names)."""

    nir_dt: float | None = None          # graph step [s]; None: the network's dt
    nir_r: str = "1"                     # "1" (gain in the weights) or "tau/dt" (gain 1)
    decay_one: str = "finite"            # "finite" or "split"
    normalize_thresholds: bool = False   # W_i / theta_i and threshold 1
    with_encoder: bool = False           # the v1 chain from e: Threshold bank + one-hot Affine
    core: bool = False                   # Input -> Linear -> LIF -> Output(H): hidden spikes
    ann_affine_metadata: bool = False    # write an ANN (its tanh only in metadata)

    def record(self, control_dt: float) -> dict[str, Any]:
        """The options as graph metadata (`neuroblimp_export`), with the network's own dt."""
        d = asdict(self)
        d["nir_dt"] = float(control_dt if self.nir_dt is None else self.nir_dt)
        d["control_dt"] = float(control_dt)
        return d

    @classmethod
    def from_record(cls, d: dict[str, Any]) -> ExportOptions:
        return cls(nir_dt=float(d["nir_dt"]), nir_r=as_str(d["nir_r"]),
                   decay_one=as_str(d["decay_one"]),
                   normalize_thresholds=bool(d["normalize_thresholds"]),
                   with_encoder=bool(d["with_encoder"]), core=bool(d["core"]),
                   ann_affine_metadata=bool(d.get("ann_affine_metadata", False)))


def leaky_node(decay: np.ndarray, dt: float, r_mode: str) -> tuple[np.ndarray, np.ndarray,
                                                                   np.ndarray]:
    """(tau, r, gain) of LIF/LI neurons that decay by `decay` per step of `dt`."""
    decay = np.asarray(decay, dtype=np.float64)
    leak = 1.0 - decay
    ratio = np.where(leak > 0, 1.0 / np.where(leak > 0, leak, 1.0), NO_LEAK)
    tau = dt * ratio
    r = tau / dt if r_mode == "tau/dt" else np.ones_like(tau)
    return tau, r, dt * r / tau


def integrator_node(h: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(r, gain) of IF/I neurons: r = 1/dt, gain = dt r (1 up to rounding)."""
    r = np.full(h, 1.0 / dt)
    return r, dt * r


def tau_to_decay(tau: np.ndarray, r: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(decay, gain) of the Euler step of `dt`: decay = 1 - dt/tau, gain = dt r / tau."""
    tau = np.asarray(tau, dtype=np.float64)
    r = np.asarray(r, dtype=np.float64)
    return 1.0 - dt / tau, dt * r / tau


def onehot_code(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(W, b) of the version-1 encoder's Affine: s_j = c_{j-1} - c_j from N-1 comparators."""
    w = np.zeros((n, n - 1))
    w[np.arange(1, n), np.arange(n - 1)] = 1.0
    w[np.arange(n - 1), np.arange(n - 1)] = -1.0
    bias = np.zeros(n)
    bias[0] = 1.0
    return w, bias


def below_f32(x: Any) -> np.ndarray:
    """The largest float32 strictly below x (as float64): `v > t` is `v >= x` for float32 v."""
    x = np.asarray(x, dtype=np.float64)
    f = x.astype(np.float32)
    f = np.where(f.astype(np.float64) >= x, np.nextafter(f, np.float32(-np.inf)), f)
    return np.asarray(f, dtype=np.float64)


def input_spikes(errors: Any, edges: Any, *, dtype: Any = np.float32) -> np.ndarray:
    """The graph's input: one row per error, a 1 at `j = #{i : edges[i] <= e}` (SPEC section 1).

    `edges` is the graph's `metadata["encoder_edges"]` (or the graph itself). The same in plain
    numpy: `np.eye(len(edges) + 1)[np.searchsorted(edges, errors, side="right")]`.
    """
    if hasattr(edges, "metadata"):
        edges = edges.metadata["encoder_edges"]
    edges = np.asarray(edges, dtype=np.float64)
    e = np.atleast_1d(np.asarray(errors, dtype=np.float64))
    if not np.all(np.isfinite(e)):
        raise ValueError("errors must be finite")
    out = np.zeros((e.shape[0], edges.shape[0] + 1), dtype=dtype)
    out[np.arange(e.shape[0]), np.searchsorted(edges, e, side="right")] = 1
    return out


def as_str(x: Any) -> str:
    """A metadata string as read back by `nir.read` (bytes or a 0-d array) as `str`."""
    if isinstance(x, bytes):
        return x.decode("utf-8")
    if isinstance(x, np.ndarray) and x.shape == ():
        return as_str(x[()])
    return str(x)
