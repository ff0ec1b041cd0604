"""Energy per control step from SPEC's op counters and cited per-operation energies.

Sources (docs/REFERENCES.md#energy-loihi, #energy-cmos, #pi-zero):
- Loihi (Davies et al., IEEE Micro 2018, Table 2; pre-silicon figures): synaptic spike op
  23.6 pJ, neuron update 52 pJ inactive / 81 pJ active, within-tile spike 1.7 pJ.
- 45 nm CMOS at 0.9 V (Horowitz, ISSCC 2014): int32 add 0.1 pJ, int32 mult 3.1 pJ, fp32 add
  0.9 pJ, fp32 mult 3.7 pJ, 8-bit add 0.03 pJ, 8-bit mult 0.2 pJ, 8 KB SRAM read 10 pJ.
- Raspberry Pi Zero W: about 0.6 W idle, about 1 W under CPU load.

Operations with no cited figure (tanh, comparisons, shifts) are reported as counts, with the
assumption each estimate makes stated beside it; they are never silently priced.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

PJ = 1e-12

LOIHI = {
    "synaptic_op_pj": 23.6,
    "neuron_update_inactive_pj": 52.0,
    "neuron_update_active_pj": 81.0,
    "spike_within_tile_pj": 1.7,
    "source": "Davies et al., IEEE Micro 2018, Table 2 (Loihi 1, pre-silicon)",
}

CMOS45 = {
    "int32_add_pj": 0.1, "int32_mul_pj": 3.1, "fp32_add_pj": 0.9, "fp32_mul_pj": 3.7,
    "int8_add_pj": 0.03, "int8_mul_pj": 0.2, "sram_read_8kb_pj": 10.0,
    "source": "Horowitz, ISSCC 2014 (45 nm, 0.9 V)",
}

PI_ZERO = {"idle_w": 0.6, "load_w": 1.0, "source": "docs/REFERENCES.md#pi-zero"}


@dataclass(frozen=True)
class EnergyEstimate:
    """Energy per control step [J] of one estimate, with what it leaves unpriced."""

    name: str
    joules_per_step: float
    breakdown: dict[str, float]
    unpriced: dict[str, float]     # counter -> count per step with no cited energy
    assumptions: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "joules_per_step": self.joules_per_step,
                "picojoules_per_step": self.joules_per_step / PJ,
                "breakdown_pj": {k: v / PJ for k, v in self.breakdown.items()},
                "unpriced_per_step": self.unpriced, "assumptions": list(self.assumptions)}


def per_step(counters: dict[str, float]) -> dict[str, float]:
    """Totals from a kernel's `counters()` divided by its `steps`."""
    steps = counters.get("steps", 0)
    if not steps:
        raise ValueError("counters hold no steps")
    return {k: v / steps for k, v in counters.items() if k != "steps"}


def loihi(counters: dict[str, float], hidden: int) -> EnergyEstimate:
    """The SNN's neuron and synapse work on a Loihi neuro-core; the readout is on the host.

    Neuron updates of neurons that spiked are priced as active, the others as inactive; every
    spike (the input spike and the hidden spikes) as a within-tile spike."""
    c = per_step(counters)
    active = c.get("spikes", 0.0)
    inactive = max(c.get("neuron_updates", 0.0) - active, 0.0)
    spikes = c.get("spikes", 0.0) + c.get("input_spikes", 0.0)
    readout_ops = {"float_mul": float(hidden + 1), "float_add": float(hidden - 1),
                   "transcendental": 1.0}
    br = {
        "synaptic_ops": c.get("synaptic_events", 0.0) * LOIHI["synaptic_op_pj"] * PJ,
        "neuron_updates_active": active * LOIHI["neuron_update_active_pj"] * PJ,
        "neuron_updates_inactive": inactive * LOIHI["neuron_update_inactive_pj"] * PJ,
        "spikes": spikes * LOIHI["spike_within_tile_pj"] * PJ,
    }
    return EnergyEstimate(
        "SNN on Loihi (neuro-cores)", sum(br.values()), br,
        {f"readout_{k}": v for k, v in readout_ops.items()},
        ("Loihi 1 pre-silicon figures (Davies et al. 2018)",
         "encoder and tanh readout run on the embedded x86 core: counted, not priced",
         "neurons that spiked priced as active updates, the rest as inactive"),
    )


def cmos(counters: dict[str, float], name: str, *, fixed: bool = False) -> EnergyEstimate:
    """Arithmetic and SRAM reads of a controller on a 45 nm CPU datapath.

    Float ops are priced at fp32 (the cited figures; the f32 kernel), integer ops at int32;
    each memory word read as one 8 KB SRAM read (an upper bound for registers/L1 hits)."""
    c = per_step(counters)
    br = {
        "float_add": c.get("float_add", 0.0) * CMOS45["fp32_add_pj"] * PJ,
        "float_mul": c.get("float_mul", 0.0) * CMOS45["fp32_mul_pj"] * PJ,
        "int_add": c.get("int_add", 0.0) * CMOS45["int32_add_pj"] * PJ,
        "int_mul": c.get("int_mul", 0.0) * CMOS45["int32_mul_pj"] * PJ,
        "mem_reads": c.get("mem_reads", 0.0) * CMOS45["sram_read_8kb_pj"] * PJ,
    }
    unpriced = {k: c.get(k, 0.0) for k in ("compare", "transcendental", "int_shift")
                if c.get(k, 0.0)}
    return EnergyEstimate(
        name, sum(br.values()), br, unpriced,
        ("45 nm CMOS, 0.9 V (Horowitz 2014); float ops at fp32 figures",
         "one 8 KB SRAM read (10 pJ) per memory word: an upper bound",
         "comparisons, shifts and tanh have no cited figure: counted only"),
    )


def pi_share(loop_seconds_per_step: float, period_s: float = 0.2,
             measured_on: str = "this machine") -> EnergyEstimate:
    """The control loop's share of the Pi Zero's power: its busy time at (load - idle) watts.

    The busy time should be measured on the Pi; measured elsewhere, the estimate says so."""
    extra_w = PI_ZERO["load_w"] - PI_ZERO["idle_w"]
    j = loop_seconds_per_step * extra_w
    return EnergyEstimate(
        "control loop on the Pi Zero W", j, {"busy_time": j}, {},
        (f"busy {loop_seconds_per_step * 1e6:.1f} us per {period_s:.1f} s step (measured on "
         f"{measured_on}) at {extra_w:.1f} W above idle (0.6 W idle, 1 W loaded)",),
    )
