"""Resource report of a graph: neuro-cores, neurons, synapses, synaptic memory, spikes per step.

Counted from the `GraphPlan` (what would be mapped), not from a Loihi compiler (lava-loihi is
not public). Rules, stated so that the figures can be checked by hand:

- neuro-cores: every LIF process takes its own core(s), `ceil(n / NEURONS_PER_CORE)`
  (Lava places one process per core unless told otherwise); Loihi 2 has 128 neuro-cores of up
  to 8192 compartments (1M neurons per chip).
- neurons: LIF compartments (hidden neurons and trace integrators); the encoder and the
  readout run on the embedded CPU and are listed separately.
- synapses: non-zero Dense weights; synaptic memory: synapses x weight bits (8 in fixed point;
  the float graph is reported with the same 8-bit synapses it would be quantized to) and, as
  an upper bound, the dense matrices' entries x 8 bits.
- spikes per step: 1 encoder spike per network, plus the hidden spikes of a workload (the
  numpy reference, float or fixed, on SPEC's evaluation schedule with the caller's plant).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from backends.loihi_stub.plan import GraphPlan

NEURONS_PER_CORE = 8192      # Loihi 2: 1M neurons on 128 neuro-cores
NEURO_CORES_PER_CHIP = 128
WEIGHT_BITS = 8


def static_report(plan: GraphPlan) -> dict[str, Any]:
    """Everything but the measured spikes."""
    lifs = [p for p in plan.procs if p.lava_type == "LIF"]
    dense = [p for p in plan.procs if p.lava_type == "Dense"]
    cores = sum(math.ceil(p.shape[0] / NEURONS_PER_CORE) for p in lifs)
    nnz = sum(int(np.count_nonzero(p.params["weights"])) for p in dense)
    entries = sum(int(np.asarray(p.params["weights"]).size) for p in dense)
    return {
        "mode": plan.mode,
        "networks": plan.n_networks,
        "neuro_cores": cores,
        "chips": math.ceil(cores / NEURO_CORES_PER_CHIP),
        "neurons": sum(p.shape[0] for p in lifs),
        "neurons_by_role": {r: sum(p.shape[0] for p in lifs if p.role == r)
                            for r in ("hidden", "trace")},
        "lif_processes": len(lifs),
        "dense_processes": len(dense),
        "embedded_cpu_processes": [p.name for p in plan.procs if p.placement == "embedded_cpu"],
        "host_processes": [p.name for p in plan.procs if p.placement == "host"],
        "synapses": nnz,
        "synaptic_memory_bits": nnz * WEIGHT_BITS,
        "dense_synaptic_memory_bits": entries * WEIGHT_BITS,
        "weight_bits": WEIGHT_BITS,
        "latency_steps": plan.latency,
        "assumptions": {"neurons_per_core": NEURONS_PER_CORE,
                        "one_process_per_core": True,
                        "synapse_bits": WEIGHT_BITS},
    }


def workload_spikes(net: Any, mode: str, plant: Any, references: Any = None
                    ) -> dict[str, float]:
    """Hidden spikes per step of one network on the evaluation schedule (reference loop)
    against `plant` (a `snnir.episode.LinearPlant`, the caller's)."""
    from backends.loihi_stub.closed_loop import reference_episode
    from snnir.episode import waypoint_references

    refs = waypoint_references(dt=net.dt)[0] if references is None else references
    if mode == "float":
        from snnir.reference import compile as ref_compile
    else:
        from snnir.fixed import compile as ref_compile  # type: ignore[assignment]
    ctrl = ref_compile(net)
    counts: list[int] = []

    class _Counting:
        def reset(self) -> None:
            ctrl.reset()

        def step(self, e: float) -> float:
            u = ctrl.step(e)
            counts.append(int(np.sum(ctrl.last_spikes)))
            return u

    reference_episode(_Counting(), plant, refs)
    c = np.asarray(counts)
    return {"input_spikes_per_step": 1.0, "hidden_spikes_per_step_mean": float(c.mean()),
            "hidden_spikes_per_step_max": int(c.max()),
            "spikes_per_step_mean": 1.0 + float(c.mean()),
            "synaptic_events_per_step_mean": float(plan_fanout(net) + c.mean()),
            "workload": f"reference closed loop, evaluation schedule ({c.size} steps)"}


def plan_fanout(net: Any) -> int:
    """Synapses one encoder spike touches: one per hidden neuron."""
    return int(net.sizes["hidden"])


def report(plan: GraphPlan, net: Any | None = None, **workload: Any) -> dict[str, Any]:
    """The resource report; with `net` (the compiled network), measured spikes per step."""
    rep = static_report(plan)
    if net is not None:
        rep["spikes"] = workload_spikes(net, plan.mode, **workload)
    return rep
