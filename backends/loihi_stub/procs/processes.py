r"""The backend's own Lava processes and their Python ProcessModels (LoihiProtocol, CPU).

- `PositionEncoder` (embedded CPU): one error per network in, one spike per network out
  (SPEC's encoder: `j = #{edges <= e}`, intervals closed on the left), from its `e_in` InPort
  (a RingBuffer of recorded errors, or the plant) or, for `step()`, from its `e_host` Var.
- `TanhReadout` (embedded CPU): in the post-management phase of every step it reads each
  trace process's voltage `v` through a RefPort and computes u (float: SPEC's formula; fixed:
  the quantized IR's integer sum and 16-bit tanh table); it sends that u on `u_out` in the
  next step's spike phase. It also records u, the traces and (through InPorts) the hidden
  spikes, in ring buffers of `n_hist` steps.
- `BlimpPlant` (host): SPEC's linear plant and measurement noise, in the loop: in each spike
  phase it receives u, advances h, and sends the error `h_ref - (h + n)` to the encoder.

A ProcessModel that raises inside Lava's runtime hangs the whole run (lava-nc 0.10), so these
models never raise: a non-finite error becomes 0 and counts in a `bad` Var that the host checks
after the run.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np
from lava.magma.core.decorator import implements, requires
from lava.magma.core.model.py.model import PyLoihiProcessModel
from lava.magma.core.model.py.ports import PyInPort, PyOutPort, PyRefPort
from lava.magma.core.model.py.type import LavaPyType
from lava.magma.core.process.ports.ports import InPort, OutPort, RefPort
from lava.magma.core.process.process import AbstractProcess
from lava.magma.core.process.variable import Var
from lava.magma.core.resources import CPU
from lava.magma.core.sync.protocols.loihi_protocol import LoihiProtocol

# ---------------------------------------------------------------------------- encoder


class PositionEncoder(AbstractProcess):
    """Position coding of B errors into B one-hot spike vectors of N neurons, (B*N,)."""

    def __init__(self, *, edges: np.ndarray, networks: int, host_input: bool = False,
                 name: str | None = None) -> None:
        edges = np.asarray(edges, dtype=np.float64)
        super().__init__(edges=edges, networks=networks, host_input=host_input, name=name)
        n_in = int(edges.shape[0]) + 1
        self.e_in = InPort(shape=(networks,))
        self.s_out = OutPort(shape=(networks * n_in,))
        self.edges = Var(shape=edges.shape, init=edges)
        self.e_host = Var(shape=(networks,), init=0.0)
        self.bad = Var(shape=(1,), init=0)


@implements(proc=PositionEncoder, protocol=LoihiProtocol)
@requires(CPU)
class PyPositionEncoderModel(PyLoihiProcessModel):
    e_in: PyInPort = LavaPyType(PyInPort.VEC_DENSE, float)
    s_out: PyOutPort = LavaPyType(PyOutPort.VEC_DENSE, float)
    edges: np.ndarray = LavaPyType(np.ndarray, float)
    e_host: np.ndarray = LavaPyType(np.ndarray, float)
    bad: np.ndarray = LavaPyType(np.ndarray, int)

    def run_spk(self) -> None:
        if self.proc_params["host_input"]:
            e = np.array(self.e_host, dtype=np.float64)
        else:
            e = np.asarray(self.e_in.recv(), dtype=np.float64)
        ok = np.isfinite(e)
        if not np.all(ok):
            self.bad[0] += int(np.sum(~ok))
            e = np.where(ok, e, 0.0)
        n_in = self.edges.shape[0] + 1
        j = np.searchsorted(self.edges, e, side="right")
        s = np.zeros(e.shape[0] * n_in)
        s[np.arange(e.shape[0]) * n_in + j] = 1.0
        self.s_out.send(s)


# ---------------------------------------------------------------------------- readout


class TanhReadout(AbstractProcess):
    """Host-side readout of B networks: RefPorts `x_t` to the trace processes' `v`, InPorts
    `z_g` from the hidden processes' spikes, OutPort `u_out` (B,)."""

    def __init__(self, *, x_shapes: list[tuple[int, ...]], z_shapes: list[tuple[int, ...]],
                 networks: int, hidden: int, n_hist: int, params: dict[str, Any],
                 name: str | None = None) -> None:
        super().__init__(networks=networks, hidden=hidden, n_hist=n_hist, params=params,
                         n_x=len(x_shapes), n_z=len(z_shapes), name=name)
        for t, s in enumerate(x_shapes):
            setattr(self, f"x_{t}", RefPort(shape=s))
        for g, s in enumerate(z_shapes):
            setattr(self, f"z_{g}", InPort(shape=s))
        self.u_out = OutPort(shape=(networks,))
        self.u = Var(shape=(networks,), init=0.0)
        self.u_hist = Var(shape=(n_hist, networks), init=0.0)
        self.x_hist = Var(shape=(n_hist, networks, hidden), init=0)
        self.z_hist = Var(shape=(n_hist, networks, hidden), init=0)


class _ReadoutModelBase(PyLoihiProcessModel):
    u_out: PyOutPort = LavaPyType(PyOutPort.VEC_DENSE, float)
    u: np.ndarray = LavaPyType(np.ndarray, float)
    u_hist: np.ndarray = LavaPyType(np.ndarray, float)
    z_hist: np.ndarray = LavaPyType(np.ndarray, np.int8)

    def __init__(self, proc_params: Any) -> None:
        super().__init__(proc_params)
        p = proc_params["params"]
        self._x_index = np.asarray(p["x_index"])
        self._z_index = np.asarray(p["z_index"])
        self._n_x = proc_params["n_x"]
        self._n_z = proc_params["n_z"]
        self._n_hist = proc_params["n_hist"]
        self._setup(p)

    def _setup(self, p: dict[str, Any]) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def _u(self, x: np.ndarray) -> np.ndarray:  # pragma: no cover - overridden
        raise NotImplementedError

    def run_spk(self) -> None:
        self.u_out.send(np.array(self.u, dtype=np.float64))
        if self._n_z:
            z = np.concatenate([np.asarray(getattr(self, f"z_{g}").recv()).ravel()
                                for g in range(self._n_z)])
            self.z_hist[(self.time_step - 1) % self._n_hist] = z[self._z_index] != 0

    def post_guard(self) -> bool:
        return True

    def run_post_mgmt(self) -> None:
        x = np.concatenate([np.asarray(getattr(self, f"x_{t}").read()).ravel()
                            for t in range(self._n_x)])[self._x_index]         # (B, H)
        u = self._u(x)
        row = (self.time_step - 1) % self._n_hist
        self.u[:] = u
        self.u_hist[row] = u
        self.x_hist[row] = x


class _FloatReadout(_ReadoutModelBase):
    x_hist: np.ndarray = LavaPyType(np.ndarray, float)

    def _setup(self, p: dict[str, Any]) -> None:
        self._w = np.asarray(p["w_out"], dtype=np.float64)
        self._u_max = float(p["u_max"])

    def _u(self, x: np.ndarray) -> np.ndarray:
        # SPEC: u = u_max * tanh(sum_i w_i X_i), summed left to right.
        acc = self._w[:, 0] * x[:, 0]
        for i in range(1, self._w.shape[1]):
            acc = acc + self._w[:, i] * x[:, i]
        return self._u_max * np.tanh(acc)


class _FixedReadout(_ReadoutModelBase):
    x_hist: np.ndarray = LavaPyType(np.ndarray, np.int64)

    def _setup(self, p: dict[str, Any]) -> None:
        from snnir.quantize import tanh_lut

        self._w = [[int(v) for v in row] for row in np.asarray(p["w_out"]).tolist()]
        self._shift = [int(k) for k in np.asarray(p["shift"]).ravel()]
        self._lut = [int(v) for v in tanh_lut()]
        self._u_scale = float(p["u_max"]) / 32767.0

    def _u(self, x: np.ndarray) -> np.ndarray:
        # The quantized IR's readout: acc = sum w_q X_q (exact integers, left to right);
        # idx = clip((acc + 2^(k-1)) >> k, +-6144) (round half up); u = sign * LUT[|idx|] *
        # u_max / 32767.
        out = np.empty(len(self._w))
        m = len(self._lut) - 1
        for b, (w, xb) in enumerate(zip(self._w, x.tolist())):
            acc = 0
            for wi, xi in zip(w, xb):
                acc += wi * int(xi)
            k = self._shift[b]
            idx = (acc + (1 << (k - 1))) >> k if k > 0 else acc
            idx = max(-m, min(m, idx))
            t = self._lut[abs(idx)] * (1 if idx >= 0 else -1)
            out[b] = float(t) * self._u_scale
        return out


@cache
def readout_model(mode: str, n_x: int, n_z: int) -> type:
    """The ProcessModel class of a `TanhReadout` with n_x RefPorts and n_z spike InPorts
    (Lava types each port by a class attribute, so the class is made per port count)."""
    base = _FloatReadout if mode == "float" else _FixedReadout
    dtype: type = float if mode == "float" else int
    attrs: dict[str, Any] = {f"x_{t}": LavaPyType(PyRefPort.VEC_DENSE, dtype)
                             for t in range(n_x)}
    attrs.update({f"z_{g}": LavaPyType(PyInPort.VEC_DENSE, dtype) for g in range(n_z)})
    cls = type(f"PyTanhReadout{mode.title()}Model_{n_x}_{n_z}", (base,), attrs)
    return implements(proc=TanhReadout, protocol=LoihiProtocol)(requires(CPU)(cls))


# ---------------------------------------------------------------------------- plant


class BlimpPlant(AbstractProcess):
    r"""SPEC's closed-loop plant for B controllers, one control step per Lava step:

    .. math:: h_k = -d_1 h_{k-1} - d_2 h_{k-2} + n_1 u_{k-1} + n_2 u_{k-2},\quad
              e_k = h_{ref}[k] - (h_k + n_k)

    where u is what arrives on `u_in` (the readout's u of the previous step)."""

    def __init__(self, *, d1: float, d2: float, n1: float, n2: float,
                 references: np.ndarray, noise: np.ndarray, networks: int,
                 name: str | None = None) -> None:
        refs = np.asarray(references, dtype=np.float64)
        n_steps = int(refs.shape[0])
        super().__init__(d1=float(d1), d2=float(d2), n1=float(n1), n2=float(n2),
                         name=name)
        self.u_in = InPort(shape=(networks,))
        self.e_out = OutPort(shape=(networks,))
        self.references = Var(shape=(n_steps,), init=refs)
        self.noise = Var(shape=(n_steps,), init=np.asarray(noise, dtype=np.float64))
        self.h_hist = Var(shape=(n_steps, networks), init=0.0)
        self.meas_hist = Var(shape=(n_steps, networks), init=0.0)
        self.u_hist = Var(shape=(n_steps, networks), init=0.0)
        self.state = Var(shape=(4, networks), init=0.0)   # h_k, h_{k-1}, u_{k-1}, u_{k-2}
        self.bad = Var(shape=(1,), init=0)


@implements(proc=BlimpPlant, protocol=LoihiProtocol)
@requires(CPU)
class PyBlimpPlantModel(PyLoihiProcessModel):
    u_in: PyInPort = LavaPyType(PyInPort.VEC_DENSE, float)
    e_out: PyOutPort = LavaPyType(PyOutPort.VEC_DENSE, float)
    references: np.ndarray = LavaPyType(np.ndarray, float)
    noise: np.ndarray = LavaPyType(np.ndarray, float)
    h_hist: np.ndarray = LavaPyType(np.ndarray, float)
    meas_hist: np.ndarray = LavaPyType(np.ndarray, float)
    u_hist: np.ndarray = LavaPyType(np.ndarray, float)
    state: np.ndarray = LavaPyType(np.ndarray, float)
    bad: np.ndarray = LavaPyType(np.ndarray, int)

    def run_spk(self) -> None:
        p = self.proc_params
        u = np.asarray(self.u_in.recv(), dtype=np.float64)
        k = self.time_step - 1
        n_steps = self.references.shape[0]
        h, h_prev, u_prev = self.state[0].copy(), self.state[1].copy(), self.state[2].copy()
        if k >= 1:
            # SPEC, closed loop: h_{k} from (h_{k-1}, h_{k-2}, u_{k-1}, u_{k-2}), left to right
            h, h_prev = -p["d1"] * h - p["d2"] * h_prev + p["n1"] * u + p["n2"] * u_prev, h
            u_prev = u
        if k < n_steps:
            measured = h + self.noise[k]
            e = self.references[k] - measured
            self.h_hist[k] = h
            self.meas_hist[k] = measured
            if k >= 1:
                self.u_hist[k - 1] = u
        else:
            e = np.zeros_like(h)
        ok = np.isfinite(e)
        if not np.all(ok):
            self.bad[0] += int(np.sum(~ok))
            e = np.where(ok, e, 0.0)
        self.state[0], self.state[1], self.state[2] = h, h_prev, u_prev
        self.e_out.send(e)
