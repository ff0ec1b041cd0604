"""Instantiate a `GraphPlan` as lava-nc 0.10 processes and run it on CPU (or Loihi 2).

    g = build(plan, n_steps, source="ring", errors=E)      # or "host" (step mode), "plant"
    g.run(n_steps); rec = g.record(); g.stop()

Lava is imported here (through `nbcore.errors.require`), never at module level elsewhere
in the project. Simulation uses `Loihi2SimCfg(select_tag="floating_pt" | "fixed_pt")`; every
process of this backend and the RingBuffer (whose error data are floats even in fixed mode:
the encoder runs on the embedded CPU) are mapped to their models explicitly.
"""

from __future__ import annotations

import importlib.util
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from backends.loihi_stub.lava_import import require_lava
from backends.loihi_stub.plan import GraphPlan
from nbcore.errors import UserError

LOIHI_NOT_INSTALLED = (
    "Loihi 2 hardware needs Intel's lava-loihi extension (lava.magma.compiler.subcompilers.nc), "
    "which is not installed (it is not public); simulate on CPU with --backend lava or "
    "lava-fixed instead")


def lava_loihi_available() -> bool:
    """True when Intel's lava-loihi extension (NeuroCore compiler) is importable."""
    try:
        return importlib.util.find_spec("lava.magma.compiler.subcompilers.nc") is not None
    except (ImportError, ValueError):
        return False


def run_config(mode: str, *, hardware: bool = False,
               exceptions: dict[Any, Any] | None = None) -> Any:
    """`Loihi2SimCfg` for the mode, or `Loihi2HwCfg` when `hardware` (needs lava-loihi)."""
    require_lava()
    from lava.magma.core.run_configs import Loihi2HwCfg, Loihi2SimCfg

    tag = "floating_pt" if mode == "float" else "fixed_pt"
    if hardware:
        if not lava_loihi_available():
            raise UserError(LOIHI_NOT_INSTALLED)
        if mode != "fixed":
            raise UserError("Loihi 2 runs fixed point only: use the fixed graph (lava-fixed)")
        return Loihi2HwCfg(exception_proc_model_map=exceptions or {})  # pragma: no cover
    return Loihi2SimCfg(select_tag=tag, exception_proc_model_map=exceptions or {})


@dataclass
class LavaGraph:
    """A built graph: the Lava processes by plan name, its run config and bookkeeping."""

    plan: GraphPlan
    procs: dict[str, Any]
    run_cfg: Any
    n_hist: int
    source: str
    build_s: float
    steps_run: int = 0
    compile_s: float | None = None
    run_s: float = 0.0
    _started: bool = field(default=False, repr=False)

    @property
    def root(self) -> Any:
        return self.procs["encoder"]

    def run(self, n_steps: int) -> None:
        """Run `n_steps` Lava steps (the first call compiles and starts the runtime)."""
        from lava.magma.core.run_conditions import RunSteps

        t0 = time.perf_counter()
        self.root.run(condition=RunSteps(num_steps=int(n_steps)), run_cfg=self.run_cfg)
        dt = time.perf_counter() - t0
        if not self._started:
            self.compile_s = dt
            self._started = True
        else:
            self.run_s += dt
        self.steps_run += int(n_steps)
        bad = int(np.asarray(self.procs["encoder"].bad.get()).ravel()[0])
        if bad:
            raise ValueError(f"the encoder received {bad} non-finite error(s)")

    def stop(self) -> None:
        if self._started:
            self.root.stop()
            self._started = False

    def record(self) -> dict[str, np.ndarray]:
        """The readout's ring buffers, oldest row first (Lava steps steps_run - n_hist + 1 ..)."""
        r = self.procs["readout"]
        out = {"u": np.asarray(r.u_hist.get(), dtype=np.float64),
               "x": np.asarray(r.x_hist.get()),
               "z": np.asarray(r.z_hist.get()) != 0}
        if self.steps_run > self.n_hist:
            roll = self.steps_run % self.n_hist
            out = {k: np.roll(v, -roll, axis=0) for k, v in out.items()}
        elif self.steps_run < self.n_hist:
            out = {k: v[: self.steps_run] for k, v in out.items()}
        if "plant" in self.procs:
            p = self.procs["plant"]
            out["h"] = np.asarray(p.h_hist.get(), dtype=np.float64)
            out["altitude"] = np.asarray(p.meas_hist.get(), dtype=np.float64)
            out["u_applied"] = np.asarray(p.u_hist.get(), dtype=np.float64)
            out["plant_bad"] = np.asarray(p.bad.get()).ravel()
        return out


def _sign_mode(name: str) -> Any:
    from lava.utils.weightutils import SignMode

    return getattr(SignMode, name)


def build(plan: GraphPlan, n_hist: int, *, source: str = "ring",
          errors: np.ndarray | None = None, plant: Any = None, references: Any = None,
          noise: Any = None, hardware: bool = False) -> LavaGraph:
    """Lava processes for `plan`. `source`: "ring" (a RingBuffer of `errors` (B, T)), "host"
    (the encoder's `e_host` Var, set between runs) or "plant" (a `BlimpPlant` closing the
    loop with `plant` (a LinearPlant), `references` (T,) and `noise` (T,))."""
    require_lava()
    from lava.proc.dense.process import Dense
    from lava.proc.io.source import PySendModelFloat, RingBuffer
    from lava.proc.lif.process import LIF

    from backends.loihi_stub.procs import processes

    t0 = time.perf_counter()
    mode = plan.mode
    exceptions: dict[Any, Any] = {}
    procs: dict[str, Any] = {}
    for p in plan.procs:
        if p.role == "input":
            continue
        if p.lava_type == "PositionEncoder":
            obj = processes.PositionEncoder(edges=p.params["edges"], networks=plan.n_networks,
                                    host_input=(source == "host"), name=p.name)
            exceptions[obj] = processes.PyPositionEncoderModel
        elif p.lava_type == "Dense":
            kw = dict(p.params)
            w = kw.pop("weights")
            if mode == "fixed":
                kw["sign_mode"] = _sign_mode(kw["sign_mode"])
                obj = Dense(weights=np.asarray(w, dtype=np.int32), name=p.name, **kw)
            else:
                obj = Dense(weights=np.asarray(w, dtype=np.float64), name=p.name)
        elif p.lava_type == "LIF":
            kw = {k: p.params[k] for k in ("du", "dv", "vth", "bias_mant")}
            if mode == "fixed":
                kw["bias_exp"] = p.params["bias_exp"]
            obj = LIF(shape=p.shape, name=p.name, **kw)
        elif p.lava_type == "TanhReadout":
            x_shapes = [p.ports[f"x_{t}"] for t in range(len(plan.by_role("trace")))]
            z_shapes = [p.ports[f"z_{g}"] for g in range(len(plan.by_role("hidden")))]
            obj = processes.TanhReadout(x_shapes=x_shapes, z_shapes=z_shapes,
                                networks=plan.n_networks, hidden=plan.n_hidden,
                                n_hist=n_hist, params=p.params, name=p.name)
            exceptions[obj] = processes.readout_model(mode, len(x_shapes), len(z_shapes))
        else:  # pragma: no cover - the passes make no other type
            raise ValueError(f"unknown process type {p.lava_type!r}")
        procs[p.name] = obj
    if source == "ring":
        if errors is None:
            raise ValueError("source='ring' needs errors")
        data = np.ascontiguousarray(np.asarray(errors, dtype=np.float64))
        ring = RingBuffer(data=data)
        exceptions[ring] = PySendModelFloat
        procs["input"] = ring
    elif source == "plant":
        refs = np.asarray(references, dtype=np.float64).ravel()
        obj = processes.BlimpPlant(d1=plant.d1, d2=plant.d2, n1=plant.n1, n2=plant.n2,
                           references=refs, noise=np.asarray(noise, dtype=np.float64).ravel(),
                           networks=plan.n_networks, name="plant")
        exceptions[obj] = processes.PyBlimpPlantModel
        procs["plant"] = obj
    elif source != "host":
        raise ValueError(f"unknown source {source!r}")
    for c in plan.conns:
        sp, sport = c.src.split(".")
        dp, dport = c.dst.split(".")
        if sp not in procs:          # the input buffer in host or plant mode
            continue
        src = getattr(procs[sp], sport)
        if c.kind == "ref":
            src.connect_var(getattr(procs[dp], dport))
        else:
            src.connect(getattr(procs[dp], dport))
    if source == "plant":
        procs["plant"].e_out.connect(procs["encoder"].e_in)
        procs["readout"].u_out.connect(procs["plant"].u_in)
    cfg = run_config(mode, hardware=hardware, exceptions=exceptions)
    return LavaGraph(plan, procs, cfg, int(n_hist), source, time.perf_counter() - t0)
