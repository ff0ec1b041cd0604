r"""The quantization pass: a float SNN -> the quantized IR (`snnir-fixed`), in Lava's integers.

One quantized network is read by three executors (CPU `fixed` mode, the Lava backend, the C
export); `snnir/SPEC.md` ("Fixed point") defines its step and FORMATS.md ("Quantized
networks") its JSON. The pass, in order:

1. Threshold normalization: `w'[i, j] = alpha_v[i] * W[i, j] / theta[i]` (alpha_v folded,
   theta folded into the incoming weights; valid because reset is to zero and the dynamics are
   linear), so every hidden threshold is 1.
2. Hidden neurons are grouped by equal 12-bit voltage decay
   `dv = clip(rint((1 - tau_v) * 4096), 0, 4095)` and, within a decay, by equal weight scale
   (one Lava LIF process and Dense per group, since Lava has one du, dv, vth per process and
   one weight_exp per Dense). Per neuron: the weight exponent `weight_exp` in [0, 7]
   is the largest that keeps the float voltage bound `max|w'| / (1 - tau_v)` inside the 24-bit
   state and the threshold inside 17 bits; `vth = clip(rint(M * 2^weight_exp / max|w'|), 1,
   2^17 - 1)` (max over the neuron's weights) with `M = 254` (mixed signs) or 255;
   mantissas `rint(w' * vth / 2^weight_exp)`,
   on Lava's grid (even in mixed sign mode, so that Lava's truncation of the low bit changes
   nothing), then Lava's `clip_weights` and `truncate_weights` (ported below) as a check.
   `du = 4095` (effective 4096: the current is forgotten each step, so `v` integrates the
   synaptic input of the step directly, as SPEC's LIF does).
3. Traces are non-spiking Lava LIF compartments (`vth = 2^17 - 1`), grouped by equal decay
   `dv = clip(rint((1 - tau_t) * 4096), 1, 4095)` (a decay of 1 becomes 4095/4096 so that the
   trace stays bounded), fed through a diagonal Dense of 8-bit `alpha_t` mantissas. The
   mantissa and exponent are the largest whose reachable trace `bound` (a spike every step:
   `floor(4096 (A - 1) / dv) + 1` with `A = (a_q << weight_exp) << 6`) stays below
   `vth << 6`, so a trace never spikes; each trace's float scale `s_i = alpha_t[i] / A`
   goes into the readout weights.
4. Readout: `w_out_q[i] = rint(w_out[i] * s_i * 2^10 * 2^shift)`, 16-bit, with the largest
   `shift` in [0, 62] that fits; `u = sign(idx) * LUT[|idx|] * (u_max / 32767)` with
   `idx = clip((acc + 2^(shift-1)) >> shift, +-6144)` and snnir's table `tanh_lut16.txt`.

Rounding of the pass (float -> int) is numpy's `rint` (half to even); rounding inside a step is
Lava's (decay toward zero, weight exponent arithmetic shift) and the readout's (half up).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from snnir.errors import IRError

FORMAT = "snnir-fixed"
VERSION = 1
SUPPORTED_VERSIONS = (1,)

W_BITS = 8                    # Dense weight mantissas (Lava num_weight_bits)
DECAY_UNITY = 4096            # 12-bit decays: tau = (4096 - d) / 4096
VTH_MAX = 2**17 - 1           # 17-bit thresholds
VTH_SHIFT = 6                 # thresholds compared after << 6
ACT_SHIFT = 6                 # synaptic input << 6
MAX_UV = 2**23                # 24-bit state: |v| <= 2^23 - 1
WEXP_MIN, WEXP_MAX = -8, 7    # Loihi's weight exponent range (the pass uses 0..7)
READOUT_MAX = 2**15 - 1       # 16-bit readout weights
TANH_FRAC_BITS = 10           # table argument step 2^-10
TANH_LUT_ID = "tanh16-q10"
DU_NO_CURRENT = 4095          # du + 1 = 4096: the current decays to zero each step

SIGN_MODES = ("excitatory", "inhibitory", "mixed")

#: The largest u_max [V] the format takes: below it every u (<= u_max), every difference of
#: two u and the squared error of the pass's 5000-step check stay finite in float64
#: (5000 (2 u_max)^2 < 1.8e308 needs u_max < 9.5e151). Real actuators are volts.
FIXED_U_MAX = 1e150


# ---------------------------------------------------------------------------- Lava's rules


def determine_sign_mode(w: np.ndarray) -> str:
    """`lava.utils.weightutils.determine_sign_mode`."""
    if np.min(w) >= 0:
        return "excitatory"
    if np.max(w) <= 0:
        return "inhibitory"
    return "mixed"


def clip_weights(w: np.ndarray, sign_mode: str, num_bits: int = W_BITS) -> np.ndarray:
    """`lava.utils.weightutils.clip_weights` (learning_simulation=False)."""
    w = np.array(w).astype(np.int32)
    mixed = int(sign_mode == "mixed")
    inhibitory = sign_mode == "inhibitory"
    if inhibitory:
        w = -w
    w = np.clip(w, (-(2**num_bits)) * mixed, 2**num_bits - 1)
    if inhibitory:
        w = -w
    return w


def truncate_weights(w: np.ndarray, sign_mode: str, num_weight_bits: int = W_BITS,
                     max_num_weight_bits: int = W_BITS) -> np.ndarray:
    """`lava.utils.weightutils.truncate_weights`: drops the low bits (one more if mixed)."""
    w = np.array(w).astype(np.int32)
    if sign_mode == "inhibitory":
        w = -w
    n = max_num_weight_bits - num_weight_bits + int(sign_mode == "mixed")
    w = (w >> n) << n
    if sign_mode == "inhibitory":
        w = -w
    return w


def lava_dense_weights(w: np.ndarray) -> np.ndarray:
    """What `PyDenseModelBitAcc` makes of integer weights on its first step."""
    mode = determine_sign_mode(w)
    return truncate_weights(clip_weights(w, mode, num_bits=8), mode, W_BITS).astype(np.int64)


# ---------------------------------------------------------------------------- the table


@lru_cache(maxsize=1)
def tanh_lut() -> np.ndarray:
    """snnir's 16-bit tanh table: `LUT[i] = round(32767 tanh(i / 1024))`, i = 0 .. 6144."""
    path = Path(__file__).with_name("tanh_lut16.txt")
    vals = [int(s) for s in path.read_text().split("\n") if s and not s.startswith("#")]
    lut = np.array(vals, dtype=np.int64)
    lut.setflags(write=False)
    return lut


# ---------------------------------------------------------------------------- the quantized IR


@dataclass(frozen=True, eq=False)
class Group:
    """One Lava LIF process (and the Dense that feeds it): neurons sharing du, dv, vth."""

    neurons: tuple[int, ...]   # indices of the network's hidden neurons, ascending
    du: int                    # 12-bit current decay (effective du + 1)
    dv: int                    # 12-bit voltage decay
    vth: int                   # 17-bit threshold (compared as vth << 6)
    weight_exp: int            # Dense weight exponent, in [-8, 7]
    weights: np.ndarray        # int64: hidden (n_g, N) mantissas; trace (n_g,) diagonal
    bias_mant: int = 0
    bias_exp: int = 0
    bound: int | None = None   # traces: the largest reachable state (< vth << 6)

    @property
    def sign_mode(self) -> str:
        return determine_sign_mode(self.weights) if self.weights.size else "excitatory"

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"neurons": list(self.neurons), "du": self.du, "dv": self.dv,
                             "vth": self.vth, "bias_mant": self.bias_mant,
                             "bias_exp": self.bias_exp, "weight_exp": self.weight_exp,
                             "sign_mode": self.sign_mode, "weights": self.weights.tolist()}
        if self.bound is not None:
            d["bound"] = self.bound
        return d



@dataclass(frozen=True)
class FlatFixed:
    """A quantized SNN as per-neuron integer arrays: what every fixed-point executor steps
    (SPEC section 12). Group constants are spread to their neurons; compartment rows are
    `(du, dv, vth, bias_mant << bias_exp, weight_exp)`."""

    edges: np.ndarray       # (E,) float64 encoder edges
    w_q: np.ndarray         # (H, N) int64 input weights (mantissas)
    hidden: np.ndarray      # (H, 5) int64 rows of the hidden compartments
    a_q: np.ndarray         # (H,) int64 trace input weights
    traces: np.ndarray      # (H, 5) int64 rows of the trace compartments
    w_out_q: np.ndarray     # (H,) int64 readout weights
    shift: int              # readout right shift k
    lut: np.ndarray         # the 16-bit tanh table (6145 entries)
    u_max: float            # output scale [V]


@dataclass(frozen=True, eq=False)
class QuantizedNetwork:
    """A quantized SNN (`snnir-fixed`): see the module docstring and SPEC.md, "Fixed point"."""

    dt: float
    edges: np.ndarray                 # float64 encoder edges (compared with the float error)
    hidden: tuple[Group, ...]
    traces: tuple[Group, ...]
    w_out: np.ndarray                 # int64 (H,) readout mantissas
    shift: int                        # readout index shift
    u_max: float
    x_scale: np.ndarray               # float (H,): trace value per integer unit (informative)
    meta: dict[str, Any] = field(default_factory=dict)

    FORMAT = FORMAT
    kind = "snn"

    @property
    def n_hidden(self) -> int:
        return int(self.w_out.shape[0])

    @property
    def sizes(self) -> dict[str, int]:
        return {"inputs": int(self.edges.shape[0]) + 1, "hidden": self.n_hidden, "outputs": 1}

    def flat(self) -> FlatFixed:
        """Per-neuron arrays for the executors (`FlatFixed`)."""
        h, n = self.n_hidden, self.edges.shape[0] + 1
        w_q = np.zeros((h, n), dtype=np.int64)
        hid = np.zeros((h, 5), dtype=np.int64)
        a_q = np.zeros(h, dtype=np.int64)
        tr = np.zeros((h, 5), dtype=np.int64)
        for g in self.hidden:
            for r, i in enumerate(g.neurons):
                w_q[i] = g.weights[r]
                hid[i] = (g.du, g.dv, g.vth, _bias(g.bias_mant, g.bias_exp), g.weight_exp)
        for g in self.traces:
            for r, i in enumerate(g.neurons):
                a_q[i] = g.weights[r]
                tr[i] = (g.du, g.dv, g.vth, _bias(g.bias_mant, g.bias_exp), g.weight_exp)
        return FlatFixed(edges=np.asarray(self.edges, dtype=np.float64), w_q=w_q, hidden=hid,
                         a_q=a_q, traces=tr, w_out_q=np.asarray(self.w_out, dtype=np.int64),
                         shift=int(self.shift), lut=tanh_lut(), u_max=float(self.u_max))

    def to_dict(self, provenance: dict[str, Any] | None = None) -> dict[str, Any]:
        d: dict[str, Any] = {
            "format": FORMAT, "version": VERSION, "kind": "snn", "dt": self.dt,
            "encoder": {"edges": self.edges.tolist()},
            "hidden": [g.to_dict() for g in self.hidden],
            "trace": [g.to_dict() for g in self.traces],
            "readout": {"weights": self.w_out.tolist(), "shift": self.shift,
                        "u_max": self.u_max, "tanh_lut": TANH_LUT_ID},
            "scales": {"x": self.x_scale.tolist()},
        }
        if self.meta:
            d["meta"] = self.meta
        if provenance:
            d["provenance"] = provenance
        return d

    def summary(self) -> dict[str, Any]:
        """What `neuroblimp ir show` prints for a quantized network."""
        return {"format": FORMAT, "kind": "snn", "dt": self.dt, "u_max": self.u_max,
                "sizes": self.sizes,
                "hidden_groups": [{"neurons": list(g.neurons), "dv": g.dv, "vth": g.vth,
                                   "weight_exp": g.weight_exp, "sign_mode": g.sign_mode}
                                  for g in self.hidden],
                "trace_groups": [{"neurons": list(g.neurons), "dv": g.dv,
                                  "weight_exp": g.weight_exp, "bound": g.bound}
                                 for g in self.traces],
                "readout_shift": self.shift, "meta": self.meta}

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, QuantizedNetwork):
            return NotImplemented
        return json.dumps(self.to_dict(), sort_keys=True) == json.dumps(other.to_dict(),
                                                                        sort_keys=True)

    __hash__ = None  # type: ignore[assignment]


def _bias(mant: int, exp: int) -> int:
    return mant << exp if exp >= 0 else mant >> -exp


# ---------------------------------------------------------------------------- the pass


def _floor_log2(x: float) -> int:
    return math.floor(math.log2(x)) if x > 0 else -(10**9)


def _groups_by(d: np.ndarray) -> list[tuple[int, np.ndarray]]:
    seen: dict[int, list[int]] = {}
    for i, v in enumerate(d.tolist()):
        seen.setdefault(int(v), []).append(i)
    return [(v, np.array(idx)) for v, idx in seen.items()]


def trace_bound(a_in: int, dv: int) -> int:
    """Largest state a trace compartment reaches with input `a_in` (after `<< 6`) every step:
    the least fixpoint of `X = decay(X, dv) + a_in` from 0, `floor(4096 (a_in - 1) / dv) + 1`."""
    if a_in <= 0:
        return 0
    return (DECAY_UNITY * (a_in - 1)) // dv + 1


def _hidden_scale(w: np.ndarray, dv: int) -> tuple[int, int, np.ndarray]:
    """(weight_exp, vth, mantissas) of one hidden neuron from its normalized weights `w`."""
    wmax = float(np.max(np.abs(w)))
    if wmax == 0.0:
        return 0, VTH_MAX, np.zeros(w.shape, dtype=np.int64)
    mixed = bool(np.any(w > 0) and np.any(w < 0))
    wexp, vth, m = _mantissas(w, wmax, dv, mixed)
    if mixed and not (np.any(m > 0) and np.any(m < 0)):
        # The weights of one sign are below the resolution and rounded to zero: the row is
        # single-signed, and Lava's rules (sign mode from the integer weights) need the
        # single-sign grid. Those weights stay zero on it.
        wexp, vth, m = _mantissas(w, wmax, dv, False)
        m = np.maximum(m, 0) if w.flat[np.argmax(np.abs(w))] > 0 else np.minimum(m, 0)
    return wexp, vth, m


def _mantissas(w: np.ndarray, wmax: float, dv: int, mixed: bool
               ) -> tuple[int, int, np.ndarray]:
    m_top = 254 if mixed else 255
    # Headroom: the float bound max|w'| / (1 - tau_v) of v, in integer units
    # 64 * m_top * 2^e / (dv / 4096), must stay below 2^23 - 1.
    e_head = _floor_log2((MAX_UV - 1) * dv / (DECAY_UNITY * 2**ACT_SHIFT * m_top)) if dv else 0
    e_vth = _floor_log2(VTH_MAX * wmax / m_top)
    wexp = int(min(max(min(e_head, e_vth), 0), WEXP_MAX))
    vth = int(min(max(np.rint(m_top * 2.0**wexp / wmax), 1), VTH_MAX))
    step = 2 if mixed else 1
    m = np.rint(w * (vth / 2.0**wexp) / step) * step
    return wexp, vth, np.clip(m, -256 if mixed else -255, m_top).astype(np.int64)


def _hidden_groups(wn: np.ndarray, dv: np.ndarray) -> tuple[Group, ...]:
    """Neurons with equal (dv, weight_exp, vth, sign mode) share a group (one Lava process)."""
    per = [_hidden_scale(wn[i], int(dv[i])) for i in range(wn.shape[0])]
    keys: dict[tuple[int, int, int, str], list[int]] = {}
    for i, (e, vth, m) in enumerate(per):
        mode = determine_sign_mode(m)
        keys.setdefault((int(dv[i]), e, vth, mode), []).append(i)
    groups = []
    for (d, e, vth, _), idx in keys.items():
        m = np.stack([per[i][2] for i in idx])
        if not np.array_equal(lava_dense_weights(m), m):  # pragma: no cover - Lava's grid
            raise AssertionError("quantized weights are not a fixpoint of Lava's weight rules")
        groups.append(Group(tuple(idx), DU_NO_CURRENT, d, vth, e, m))
    return tuple(groups)


def _trace_group(neurons: np.ndarray, dv: int, alpha: np.ndarray) -> tuple[Group, np.ndarray]:
    limit = (VTH_MAX << VTH_SHIFT) - 1                   # the bound must stay below vth << 6
    # Largest A = (a_q << e) << 6 with trace_bound(A, dv) <= limit.
    a_max = (limit - 1) * dv // DECAY_UNITY + 1
    units = a_max >> ACT_SHIFT                           # a_q << e must be <= units
    e = 0
    while e < WEXP_MAX and (units >> e) > 255:
        e += 1
    a_q = min(255, units >> e)
    a_in = (a_q << e) << ACT_SHIFT
    bound = trace_bound(a_in, dv)
    if not (0 < bound <= limit and bound < MAX_UV):  # pragma: no cover - by construction
        raise AssertionError("trace bound exceeds the threshold")
    a = alpha[neurons]
    w = np.where(a > 0, a_q, 0).astype(np.int64)
    scale = np.where(a > 0, a / a_in, 0.0)               # float trace per integer unit
    return Group(tuple(int(i) for i in neurons), DU_NO_CURRENT, dv, VTH_MAX, e, w,
                 bound=bound), scale


def quantize(net: Any) -> QuantizedNetwork:
    """The quantized IR of a float SNN (`snnir.Network` of kind "snn")."""
    from snnir import nodes
    from snnir.network import Network

    if not isinstance(net, Network):
        raise IRError(f"quantize needs a float network, got {type(net).__name__}")
    if net.kind != "snn":
        raise IRError(f"fixed point is defined for SNNs only, got a {net.kind} network", "$.kind")
    enc, lif, tr, out = net.nodes
    assert isinstance(lif, nodes.LIF) and isinstance(tr, nodes.Trace)
    assert isinstance(out, nodes.TanhReadout)
    h = lif.n_out
    if not out.u_max <= FIXED_U_MAX:
        raise IRError(f"u_max {out.u_max:g} V cannot be represented in fixed point (the format "
                      f"takes u_max <= {FIXED_U_MAX:g} V: beyond it u and its quantization "
                      "error overflow float64)", "$.nodes[3].u_max")
    wn = (lif.alpha_v[:, None] * lif.weights) / lif.theta[:, None]
    dv = np.clip(np.rint((1.0 - lif.tau_v) * DECAY_UNITY), 0, DECAY_UNITY - 1).astype(np.int64)
    hidden = _hidden_groups(wn, dv)
    dvt = np.clip(np.rint((1.0 - tr.tau_t) * DECAY_UNITY), 1, DECAY_UNITY - 1).astype(np.int64)
    traces = []
    x_scale = np.zeros(h)
    for v, idx in _groups_by(dvt):
        g, s = _trace_group(idx, v, tr.alpha_t)
        traces.append(g)
        x_scale[idx] = s
    c = out.weights * x_scale * 2.0**TANH_FRAC_BITS       # table units per integer trace unit
    cmax = float(np.max(np.abs(c)))
    if cmax > READOUT_MAX + 0.5:
        i = int(np.argmax(np.abs(c)))
        raise IRError(f"readout weight {out.weights[i]:g} cannot be represented in fixed point "
                      f"(it needs {cmax:.4g} > {READOUT_MAX} in the 16-bit readout, even "
                      "unshifted)", f"$.nodes[3].weights[{i}]")
    shift = 0 if cmax == 0 else int(min(max(_floor_log2(READOUT_MAX / cmax), 0), 62))
    w_out = np.clip(np.rint(c * 2.0**shift), -READOUT_MAX, READOUT_MAX).astype(np.int64)
    meta = dict(net.meta)
    meta["quantized_from"] = {"format": "snnir", "version": 1}
    return QuantizedNetwork(net.dt, np.array(enc.edges, dtype=np.float64), hidden,
                            tuple(traces), w_out, shift, float(out.u_max), x_scale, meta)


# ---------------------------------------------------------------------------- JSON

_TOP = {"format", "version", "kind", "dt", "encoder", "hidden", "trace", "readout", "scales",
        "meta", "provenance"}
_GROUP = {"neurons", "du", "dv", "vth", "bias_mant", "bias_exp", "weight_exp", "sign_mode",
          "weights", "bound"}


def _int(x: Any, path: str, lo: int, hi: int) -> int:
    if isinstance(x, bool) or not isinstance(x, int):
        raise IRError(f"expected an integer, got {x!r}", path)
    if not lo <= x <= hi:
        raise IRError(f"must be in [{lo}, {hi}], got {x}", path)
    return x


def _ints(x: Any, path: str, lo: int, hi: int) -> list[Any]:
    if not isinstance(x, list):
        raise IRError(f"expected a list, got {type(x).__name__}", path)
    return [_ints(v, f"{path}[{i}]", lo, hi) if isinstance(v, list) else _int(v, f"{path}[{i}]",
                                                                              lo, hi)
            for i, v in enumerate(x)]


def _group(d: Any, path: str, n_in: int | None, h: int) -> Group:
    if not isinstance(d, dict):
        raise IRError("a group must be an object", path)
    for k in d:
        if k not in _GROUP:
            raise IRError(f"unknown field {k!r}", f"{path}.{k}")
    for k in ("neurons", "du", "dv", "vth", "weight_exp", "weights"):
        if k not in d:
            raise IRError(f"missing field {k!r}", path)
    neurons = _ints(d["neurons"], f"{path}.neurons", 0, h - 1)
    if not neurons:
        raise IRError("a group needs at least one neuron", f"{path}.neurons")
    w = _ints(d["weights"], f"{path}.weights", -256, 255)
    arr = np.array(w, dtype=np.int64)
    want = (len(neurons), n_in) if n_in is not None else (len(neurons),)
    if arr.shape != want:
        raise IRError(f"expected shape {list(want)}, got {list(arr.shape)}", f"{path}.weights")
    if not np.array_equal(lava_dense_weights(arr), arr):
        raise IRError("weights change under Lava's clip/truncate rules (mixed sign mode needs "
                      "even mantissas)", f"{path}.weights")
    if "sign_mode" in d and d["sign_mode"] != determine_sign_mode(arr):
        raise IRError(f"sign_mode {d['sign_mode']!r} disagrees with the weights "
                      f"({determine_sign_mode(arr)!r})", f"{path}.sign_mode")
    bound = d.get("bound")
    return Group(tuple(neurons), _int(d["du"], f"{path}.du", 0, 4095),
                 _int(d["dv"], f"{path}.dv", 0, 4095), _int(d["vth"], f"{path}.vth", 0, VTH_MAX),
                 _int(d["weight_exp"], f"{path}.weight_exp", WEXP_MIN, WEXP_MAX), arr,
                 _int(d.get("bias_mant", 0), f"{path}.bias_mant", -4096, 4095),
                 _int(d.get("bias_exp", 0), f"{path}.bias_exp", 0, 7),
                 None if bound is None else _int(bound, f"{path}.bound", 0, MAX_UV))


def from_dict(d: Any, *, source: str | None = None) -> QuantizedNetwork:
    """Build and check a quantized network from its JSON object (`IRError` with a path)."""
    try:
        return _from_dict(d)
    except IRError as exc:
        raise exc.located(source) from None


def _from_dict(d: Any) -> QuantizedNetwork:
    if not isinstance(d, dict):
        raise IRError("expected a JSON object")
    if d.get("format") != FORMAT:
        raise IRError(f"format must be {FORMAT!r}, got {d.get('format')!r}", "$.format")
    v = d.get("version")
    if isinstance(v, bool) or not isinstance(v, int) or v not in SUPPORTED_VERSIONS:
        raise IRError(f"unknown version {v!r}; this neuroblimp reads 1", "$.version")
    for k in d:
        if k not in _TOP:
            raise IRError(f"unknown field {k!r}", f"$.{k}")
    for k in ("kind", "dt", "encoder", "hidden", "trace", "readout"):
        if k not in d:
            raise IRError(f"missing field {k!r}", "$")
    if d["kind"] != "snn":
        raise IRError(f"kind must be 'snn', got {d['kind']!r}", "$.kind")
    dt = d["dt"]
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not dt > 0:
        raise IRError(f"dt must be a number > 0, got {dt!r}", "$.dt")
    enc = d["encoder"]
    if not isinstance(enc, dict) or not isinstance(enc.get("edges"), list) or not enc["edges"]:
        raise IRError("encoder must be {\"edges\": [numbers]}", "$.encoder")
    edges = np.array(enc["edges"], dtype=np.float64)
    if not (np.all(np.isfinite(edges)) and np.all(np.diff(edges) > 0)):
        raise IRError("edges must be finite and strictly increasing", "$.encoder.edges")
    ro = d["readout"]
    if not isinstance(ro, dict):
        raise IRError("readout must be an object", "$.readout")
    for k in ro:
        if k not in ("weights", "shift", "u_max", "tanh_lut"):
            raise IRError(f"unknown field {k!r}", f"$.readout.{k}")
    if ro.get("tanh_lut", TANH_LUT_ID) != TANH_LUT_ID:
        raise IRError(f"unknown table {ro['tanh_lut']!r} (this neuroblimp has {TANH_LUT_ID!r})",
                      "$.readout.tanh_lut")
    w_out = np.array(_ints(ro.get("weights"), "$.readout.weights", -READOUT_MAX, READOUT_MAX),
                     dtype=np.int64)
    h = int(w_out.shape[0]) if w_out.ndim == 1 else 0
    if h == 0:
        raise IRError("readout weights must be a non-empty list", "$.readout.weights")
    shift = _int(ro.get("shift"), "$.readout.shift", 0, 62)
    u_max = ro.get("u_max")
    if isinstance(u_max, bool) or not isinstance(u_max, (int, float)) or not (
            math.isfinite(u_max) and u_max > 0):
        raise IRError(f"u_max must be a finite number > 0, got {u_max!r}", "$.readout.u_max")
    if u_max > FIXED_U_MAX:
        raise IRError(f"u_max {u_max:g} V is more than the format takes ({FIXED_U_MAX:g} V)",
                      "$.readout.u_max")
    n_in = int(edges.shape[0]) + 1
    groups = []
    for key, n in (("hidden", n_in), ("trace", None)):
        if not isinstance(d[key], list):
            raise IRError(f"{key} must be a list of groups", f"$.{key}")
        gs = tuple(_group(g, f"$.{key}[{i}]", n, h) for i, g in enumerate(d[key]))
        covered = sorted(i for g in gs for i in g.neurons)
        if covered != list(range(h)):
            raise IRError(f"the {key} groups must hold each of the {h} neurons exactly once",
                          f"$.{key}")
        groups.append(gs)
    scales = d.get("scales", {})
    xs = np.array(scales.get("x", [0.0] * h), dtype=np.float64) if isinstance(scales, dict) \
        else np.zeros(h)
    meta = d.get("meta", {})
    if not isinstance(meta, dict):
        raise IRError("meta must be an object", "$.meta")
    return QuantizedNetwork(float(dt), edges, groups[0], groups[1], w_out, shift, float(u_max),
                            xs, meta)


def loads(data: str | bytes, *, source: str | None = None) -> QuantizedNetwork:
    """Parse a quantized network from JSON text or bytes (as strictly as `snnir.loads`)."""
    from snnir.network import parse_json

    return from_dict(parse_json(data, source=source), source=source)


def dumps(qnet: QuantizedNetwork, provenance: dict[str, Any] | None = None) -> str:
    return json.dumps(qnet.to_dict(provenance), indent=2, allow_nan=False) + "\n"


def save(qnet: QuantizedNetwork, path: str | os.PathLike[str], *,
         provenance: dict[str, Any] | None = None) -> None:
    """Write a quantized network atomically, with the caller's `provenance` (as `snnir.save`)."""
    from nbcore.fileio import write_text

    write_text(path, dumps(qnet, provenance))
