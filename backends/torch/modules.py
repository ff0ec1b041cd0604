r"""The IR's SNN, ANN and PID as batched torch modules, with SPEC.md's exact step semantics.

Each module holds a population of B genomes (`snnir.genome` layouts) as one parameter
`genome` (B, G) and steps all of them at once over any number of lanes per genome (episodes):
errors, state and outputs have shape (B, R). The arithmetic is that of `snnir.reference`,
operation for operation and in the same order, so float64 on the CPU reproduces the reference
bit for bit (`tanh` there is numpy's, see `tanh`; on a GPU it is within a few ulp):

    SNN    j = #{i : b_i <= e}                    (position encoder)
           v = tau_v v + (alpha_v W)[:, j];  z = v >= theta;  v[z] = 0
           X = tau_t X + alpha_t z;          u = u_max tanh(sum_i w_i X_i)   (left to right)
    ANN    h1 = tanh(W1 e + b1);  h2 = tanh(W2 h1 + b2);  u = clip(W3 h2 + b3, +-u_max)
    PID    I* = I + Ki T (e + e_prev) / 2;  u* = Kp e + Kd (e - e_prev) / T + I*
           u = clip(u*, +-u_max);  I = I* unless clipped (anti-windup)

For training (`surrogate` set), the forward values stay exactly these, and two surrogates
give the hard steps a gradient (BPTT through the closed loop, `backends.torch.episode`):

- the spike `z = H(v - theta)`: fast sigmoid, dz/dv = 1 / (1 + k |v - theta|)^2, or
  straight-through, dz/dv = 1 (`Surrogate.spike`, `Surrogate.slope` = k);
- the position encoder: straight-through with a soft one-hot: the selected column gets the
  gradient w.r.t. the weights, and de flows through sigmoid((e - b_i) / width) bin memberships
  (`Surrogate.encoder_width`, in metres).

The reset `v[z] = 0` passes no gradient through the spike (the usual detached reset).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor, nn

from snnir.genome import Layout, layout_of, to_genome
from snnir.network import Network

SPIKE_SURROGATES = ("fast-sigmoid", "straight-through")


@dataclass(frozen=True)
class Surrogate:
    """How the hard steps get gradients when training (forward values never change)."""

    spike: str = "fast-sigmoid"    # "fast-sigmoid" | "straight-through"
    slope: float = 10.0            # k of the fast sigmoid [1/V]
    encoder_width: float = 0.05    # soft bin edge width of the encoder surrogate [m]

    def __post_init__(self) -> None:
        if self.spike not in SPIKE_SURROGATES:
            raise ValueError(f"unknown spike surrogate {self.spike!r} "
                             f"(expected {' or '.join(SPIKE_SURROGATES)})")
        if not (self.slope > 0 and self.encoder_width > 0):
            raise ValueError("surrogate slope and encoder width must be > 0")


class _FastSigmoidSpike(torch.autograd.Function):
    """H(x) forward (x >= 0, i.e. v >= theta); 1 / (1 + k|x|)^2 backward."""

    @staticmethod
    def forward(ctx: Any, x: Tensor, slope: float) -> Tensor:  # type: ignore[override]
        ctx.save_for_backward(x)
        ctx.slope = slope
        return (x >= 0).to(x.dtype)

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor, None]:  # type: ignore[override]
        (x,) = ctx.saved_tensors
        return grad / (1.0 + ctx.slope * x.abs()) ** 2, None


class _StraightThroughSpike(torch.autograd.Function):
    """H(x) forward; identity backward."""

    @staticmethod
    def forward(ctx: Any, x: Tensor) -> Tensor:  # type: ignore[override]
        return (x >= 0).to(x.dtype)

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> Tensor:  # type: ignore[override]
        return grad


def spike(x: Tensor, surrogate: Surrogate | None) -> Tensor:
    """z = [x >= 0] as 0.0 / 1.0; with a surrogate, differentiable in x.

    For finite floats `v - theta >= 0` is exactly `v >= theta` (gradual underflow makes a
    difference of unequal numbers non-zero), so the forward value is SPEC's."""
    if surrogate is None:
        return (x >= 0).to(x.dtype)
    if surrogate.spike == "fast-sigmoid":
        return _FastSigmoidSpike.apply(x, surrogate.slope)
    return _StraightThroughSpike.apply(x)


def tanh(x: Tensor) -> Tensor:
    """tanh; on the CPU in float64 without gradients it is numpy's, the reference's own libm.

    torch's vectorized tanh and numpy's differ by one ulp in about a fifth of all inputs; in
    a closed loop near saturation such differences can grow to 1e-8 over an episode. Using
    the same function keeps CPU evaluation bit-identical to `snnir.reference` (zero-copy)."""
    if x.device.type == "cpu" and x.dtype == torch.float64 and not x.requires_grad:
        return torch.from_numpy(np.tanh(x.numpy()))
    return torch.tanh(x)


def sqrt(x: Tensor) -> Tensor:
    """sqrt; numpy's on the CPU in float64 without gradients (torch's vectorized CPU sqrt is
    not always correctly rounded: 1 ulp apart for about 1 % of inputs)."""
    if x.device.type == "cpu" and x.dtype == torch.float64 and not x.requires_grad:
        return torch.from_numpy(np.sqrt(x.numpy()))
    return torch.sqrt(x)


def dot_lr(w: Tensor, x: Tensor) -> Tensor:
    """sum_i w_i x_i over the last axis, accumulated left to right (SPEC's order)."""
    prod = w * x
    acc = prod[..., 0]
    for i in range(1, prod.shape[-1]):
        acc = acc + prod[..., i]
    return acc


def _as_genomes(genomes: Any, lay: Layout, dtype: torch.dtype, device: Any) -> Tensor:
    g = torch.as_tensor(genomes, dtype=dtype, device=device)
    if g.ndim == 1:
        g = g[None, :]
    if g.ndim != 2 or g.shape[1] != lay.size:
        raise ValueError(f"{lay.kind} genomes have {lay.size} numbers each, got shape "
                         f"{tuple(g.shape)}")
    return g


class Population(nn.Module):
    """B controllers of one kind, as one genome parameter (B, G); see the module docstring."""

    kind: str = ""

    def __init__(self, genomes: Any, lay: Layout, *, dtype: torch.dtype = torch.float64,
                 device: Any = None, surrogate: Surrogate | None = None) -> None:
        super().__init__()
        if lay.kind != self.kind:
            raise ValueError(f"a {self.kind} population needs a {self.kind} layout, got "
                             f"{lay.kind}")
        self.layout = lay
        self.u_max = float(lay.u_max)
        self.dt = float(lay.dt)
        self.surrogate = surrogate
        self.genome = nn.Parameter(_as_genomes(genomes, lay, dtype, device),
                                   requires_grad=surrogate is not None)
        self._slices = lay.slices()

    @property
    def size(self) -> int:
        return int(self.genome.shape[0])

    def field(self, name: str) -> Tensor:
        """One genome field for the whole batch, shaped (B, *field shape)."""
        f = next(f for f in self.layout.fields if f.name == name)
        return self.genome[:, self._slices[name]].reshape(self.size, *f.shape)

    def low_high(self) -> tuple[Tensor, Tensor]:
        """The search domain of every gene (G,), on the genome's device."""
        kw = {"dtype": self.genome.dtype, "device": self.genome.device}
        return (torch.as_tensor(self.layout.low, **kw),  # type: ignore[arg-type]
                torch.as_tensor(self.layout.high, **kw))  # type: ignore[arg-type]

    # Subclasses: prepare() -> params, initial_state(r) -> state, step(p, s, e) -> (u, s).
    def prepare(self) -> Any:  # pragma: no cover - overridden
        raise NotImplementedError

    def initial_state(self, lanes: int) -> Any:  # pragma: no cover - overridden
        raise NotImplementedError

    def step(self, p: Any, s: Any, e: Tensor) -> tuple[Tensor, Any]:  # pragma: no cover
        raise NotImplementedError

    def net_options(self) -> dict[str, Any]:
        """Keyword arguments of `snnir.from_genome` that rebuild these networks."""
        return {"dt": self.dt, "u_max": self.u_max}


# ---------------------------------------------------------------------------- SNN


class SNNParams(NamedTuple):
    edges: Tensor     # (E,)
    wa_t: Tensor      # (B, N, H): alpha_v * W_in, transposed so column j is row j
    theta: Tensor     # (B, 1, H)
    tau_v: Tensor
    tau_t: Tensor
    alpha_t: Tensor
    w_out: Tensor     # (B, 1, H)


class SNNState(NamedTuple):
    v: Tensor         # (B, R, H)
    x: Tensor         # (B, R, H)


class SNN(Population):
    """PositionEncoder -> LIF -> Trace -> TanhReadout for B genomes (SPEC.md section 2)."""

    kind = "snn"

    def __init__(self, genomes: Any, lay: Layout, **kw: Any) -> None:
        super().__init__(genomes, lay, **kw)
        self.n_hidden = int(lay.hidden[0])
        self.edges_np = np.asarray(lay.edges, dtype=np.float64)
        self.register_buffer("edges", torch.as_tensor(self.edges_np, dtype=self.genome.dtype,
                                                      device=self.genome.device))
        #: spikes (B, R, H) of the last step, for recording and op counts
        self.last_spikes: Tensor | None = None

    def prepare(self) -> SNNParams:
        alpha_v = self.field("alpha_v")
        wa = alpha_v[:, :, None] * self.field("w_in")          # one product, as SPEC allows

        def lane(name: str) -> Tensor:
            return self.field(name)[:, None, :]

        return SNNParams(self.edges, wa.transpose(1, 2).contiguous(), lane("theta"),
                         lane("tau_v"), lane("tau_t"), lane("alpha_t"), lane("w_out"))

    def initial_state(self, lanes: int) -> SNNState:
        z = self.genome.new_zeros((self.size, lanes, self.n_hidden))
        return SNNState(z, z.clone())

    def encode(self, e: Tensor) -> Tensor:
        """Index of the spiking input neuron: the number of edges <= e (closed on the left)."""
        return torch.searchsorted(self.edges, e.detach().contiguous(), right=True)

    def step(self, p: SNNParams, s: SNNState, e: Tensor) -> tuple[Tensor, SNNState]:
        h = self.n_hidden
        j = self.encode(e)                                        # (B, R)
        w_j = torch.gather(p.wa_t, 1, j[:, :, None].expand(-1, -1, h))   # (B, R, H)
        sg = self.surrogate
        if sg is not None:
            # straight-through encoder: forward adds exactly 0, backward is d(soft)/de
            c = torch.sigmoid((e[:, :, None] - p.edges) / sg.encoder_width)    # (B, R, E)
            one = torch.ones_like(c[..., :1])
            soft = torch.cat([one, c], -1) - torch.cat([c, 0 * one], -1)      # (B, R, N)
            soft_w = torch.bmm(soft, p.wa_t.detach())
            w_j = w_j + (soft_w - soft_w.detach())
        v = p.tau_v * s.v + w_j
        fired = v >= p.theta
        z = spike(v - p.theta, sg) if sg is not None else fired.to(v.dtype)
        v = v.masked_fill(fired, 0.0)
        x = p.tau_t * s.x + p.alpha_t * z
        u = self.u_max * tanh(dot_lr(p.w_out, x))
        self.last_spikes = fired
        return u, SNNState(v, x)

    def net_options(self) -> dict[str, Any]:
        return {**super().net_options(), "edges": self.edges_np, "hidden": self.n_hidden}


# ---------------------------------------------------------------------------- ANN


class ANN(Population):
    """DenseTanh+ -> LinearClamp for B genomes (SPEC.md section 3); stateless."""

    kind = "ann"

    def __init__(self, genomes: Any, lay: Layout, **kw: Any) -> None:
        super().__init__(genomes, lay, **kw)
        self.hidden = tuple(lay.hidden)
        self.n_layers = len(self.hidden) + 1

    def prepare(self) -> list[tuple[Tensor, Tensor]]:
        # (B, 1, m, n) and (B, 1, m): broadcast over the lanes
        return [(self.field(f"W{i}")[:, None], self.field(f"b{i}")[:, None])
                for i in range(1, self.n_layers + 1)]

    def initial_state(self, lanes: int) -> None:
        return None

    def step(self, p: list[tuple[Tensor, Tensor]], s: None, e: Tensor) -> tuple[Tensor, None]:
        x = e[:, :, None]                                          # (B, R, 1)
        *hidden, (w, b) = p
        for wh, bh in hidden:
            x = tanh(dot_lr(wh, x[:, :, None, :]) + bh)
        u = torch.clamp(dot_lr(w, x[:, :, None, :]) + b, -self.u_max, self.u_max)
        return u[:, :, 0], None

    def net_options(self) -> dict[str, Any]:
        return {**super().net_options(), "hidden": self.hidden}


# ---------------------------------------------------------------------------- PID


class PIDState(NamedTuple):
    integral: Tensor       # (B, R) I_{k-1}
    e_prev: Tensor | None  # (B, R) e_{k-1}; None before the first step (e_{-1} = e_0)


class PID(Population):
    """Trapezoidal PID with clamp and anti-windup for B genomes (SPEC.md section 4)."""

    kind = "pid"

    def __init__(self, genomes: Any, lay: Layout, **kw: Any) -> None:
        super().__init__(genomes, lay, **kw)

    def prepare(self) -> tuple[Tensor, Tensor, Tensor]:
        g = self.genome
        return g[:, 0:1], g[:, 1:2], g[:, 2:3]                     # (B, 1) each

    def initial_state(self, lanes: int) -> PIDState:
        return PIDState(self.genome.new_zeros((self.size, lanes)), None)

    def step(self, p: tuple[Tensor, Tensor, Tensor], s: PIDState,
             e: Tensor) -> tuple[Tensor, PIDState]:
        kp, ki, kd = p
        dt = self.dt
        e_prev = e if s.e_prev is None else s.e_prev
        i_new = s.integral + ki * dt * (e + e_prev) / 2.0
        u_star = kp * e + kd * (e - e_prev) / dt + i_new
        u = torch.clamp(u_star, -self.u_max, self.u_max)
        integral = torch.where(u != u_star, s.integral, i_new)
        return u, PIDState(integral, e)


# ---------------------------------------------------------------------------- builders


KINDS: dict[str, type[Population]] = {"snn": SNN, "ann": ANN, "pid": PID}


def from_genomes(lay: Layout, genomes: Any, *, dtype: torch.dtype = torch.float64,
                 device: Any = None, surrogate: Surrogate | None = None) -> Population:
    """A population module of genomes (B, G) of layout `lay` (`snnir.genome.layout`)."""
    if lay.kind not in KINDS:
        raise ValueError(f"unknown kind {lay.kind!r} (expected snn, ann or pid)")
    return KINDS[lay.kind](genomes, lay, dtype=dtype, device=device, surrogate=surrogate)


def from_networks(nets: list[Network], **kw: Any) -> Population:
    """A population module of IR networks of one kind and one shape."""
    if not nets:
        raise ValueError("need at least one network")
    lay = layout_of(nets[0])
    if any(layout_of(n) != lay for n in nets[1:]):
        raise ValueError("a batch of networks must share kind, dt, u_max, edges and sizes")
    return from_genomes(lay, np.stack([to_genome(n) for n in nets]), **kw)


def check_valid(kind: str, module: Population) -> None:
    """SPEC's validity of every genome of a population (ValueError naming the first bad one)."""
    g = module.genome.detach()
    bad = (~torch.isfinite(g)).any(dim=1)
    if bad.any():
        i = int(torch.nonzero(bad)[0, 0])
        raise ValueError(f"genome {i} has a non-finite gene")
    if kind != "snn":
        return
    checks = (("theta", lambda a: a > 0, "threshold must be > 0"),
              ("tau_v", lambda a: (a >= 0) & (a <= 1), "decay must be in [0, 1]"),
              ("tau_t", lambda a: (a >= 0) & (a <= 1), "decay must be in [0, 1]"),
              ("alpha_v", lambda a: a >= 0, "alpha must be >= 0"),
              ("alpha_t", lambda a: a >= 0, "alpha must be >= 0"))
    for name, ok, what in checks:
        a = module.field(name).detach()
        bad = ~ok(a).all(dim=1)
        if bad.any():
            i = int(torch.nonzero(bad)[0, 0])
            raise ValueError(f"genome {i}: {name}: {what}")
