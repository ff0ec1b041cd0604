"""The paper's claims and figures, and what the demo makes of each (docs/REFERENCES.md#paper).

The paper's figures are real flights; everything the demo measures is a simulation, and the
report says so next to every pair. `CLAIMS` is the report's claims table, one `Claim` per row:
what the paper claims, its figure, and a `check` that reads the demo's results and returns a
`Finding` - what was measured here, whether that reproduces the claim (`yes`, `no` or
`partly`) and why. A finding may carry more measured columns (`Finding.columns`, e.g. a
second demo configuration); the table shows every column any row has, after "here".

To add a row: append a `Claim` to `CLAIMS` (or call `add_claim`) whose check reads the keys it
needs from the results (`neuroblimp.demo.run_demo`'s dict, plus `tracking`: the per-controller
means of `neuroblimp.report.tracking_table`) and returns None when they are missing.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

#: The controllers of the paper, in the order every table lists them.
CONTROLLERS: tuple[str, ...] = ("snn", "ann", "pid")

#: RMSAE [m] of the authors' real flights over the evaluation waypoints.
PAPER_REAL_FLIGHT_RMSAE: dict[str, float] = {"pid": 0.29, "ann": 0.27, "snn": 0.27}

#: The radar's uncertainty the paper quotes (+-0.2 m): simulated and real RMSAEs closer than
#: this count as agreeing (still only `partly`: a simulation is not a flight).
RADAR_UNCERTAINTY_M = 0.2

#: The identified model's RMSAE against the real flight data (300 s), as the paper reports.
PAPER_MODEL_RMSAE_M = 0.27

VERDICTS = ("yes", "no", "partly")
SIMULATED = "simulation, not a flight: the demo flies no blimp"

LABELS = {"snn": "SNN 10-5-1", "ann": "ANN 1-3-2-1", "pid": "PID"}


@dataclass(frozen=True)
class Finding:
    here: str                    # what the demo measured, with its unit and what it is
    reproduced: str              # one of VERDICTS
    why: str
    columns: dict[str, str] = field(default_factory=dict)   # further measured columns

    def __post_init__(self) -> None:
        if self.reproduced not in VERDICTS:
            raise ValueError(f"reproduced must be one of {VERDICTS}, got {self.reproduced!r}")


@dataclass(frozen=True)
class Claim:
    key: str
    claim: str                   # what the paper claims, in words
    paper: str                   # its figure or statement, and where in the paper
    check: Callable[[Mapping[str, Any]], Finding | None]


def _rmsae(results: Mapping[str, Any], kind: str) -> dict[str, float] | None:
    row = results.get("tracking", {}).get(kind)
    return row["rmsae"] if row else None


def _rmsae_claim(kind: str) -> Claim:
    paper = PAPER_REAL_FLIGHT_RMSAE[kind]

    def check(results: Mapping[str, Any]) -> Finding | None:
        r = _rmsae(results, kind)
        if r is None:
            return None
        n = results["tracking"][kind]["n"]
        here = f"{r['mean']:.3f} ± {r['sd']:.3f} m (`fly --sim`, {n} seeds)"
        gap = r["mean"] - paper
        if abs(gap) <= RADAR_UNCERTAINTY_M:
            return Finding(here, "partly", f"{SIMULATED}; within the radar's ±0.2 m of the "
                           "paper's figure")
        checked = " (BENCHMARKS.md, Evolution, records what was checked)" if kind == "snn" \
            else ""
        return Finding(here, "no", f"{SIMULATED}; {abs(gap):.2f} m "
                       f"{'above' if gap > 0 else 'below'} the paper's figure, more than the "
                       f"radar's ±0.2 m{checked}")

    return Claim(f"{kind}-rmsae", f"The evolved {LABELS[kind]} holds the altitude set-points",
                 f"RMSAE {paper:.2f} m (real flight, waypoints 3, 2, 1, 2.5, 1.5 m)", check)


def _on_par(results: Mapping[str, Any]) -> Finding | None:
    rs = {k: _rmsae(results, k) for k in CONTROLLERS}
    if any(v is None for v in rs.values()):
        return None
    means = {k: v["mean"] for k, v in rs.items() if v is not None}
    here = ", ".join(f"{k.upper()} {means[k]:.3f}" for k in CONTROLLERS) + " m (`fly --sim`)"
    gap = means["snn"] - min(means["ann"], means["pid"])
    if gap <= 0.05:
        return Finding(here, "partly", f"{SIMULATED}; the SNN is within 0.05 m of the best "
                       "baseline")
    return Finding(here, "no", f"{SIMULATED}; the SNN is {gap:.2f} m worse than the best "
                   "baseline in this simulation")


def _effort(results: Mapping[str, Any]) -> Finding | None:
    t = results.get("tracking", {})
    if not all(k in t for k in CONTROLLERS):
        return None
    eff = {k: t[k]["control_effort"]["mean"] for k in CONTROLLERS}
    here = ", ".join(f"{k.upper()} {eff[k]:.0f}" for k in CONTROLLERS) + \
        " V s (∫|u| dt over the flight, `fly --sim`)"
    lowest = min(eff, key=lambda k: eff[k])
    if lowest == "snn":
        return Finding(here, "partly", f"{SIMULATED}; the SNN's effort is the lowest")
    return Finding(here, "no", f"{SIMULATED}; the {lowest.upper()} spends less than the SNN")


def _model_fit(results: Mapping[str, Any]) -> Finding | None:
    return Finding("not measured: the demo has no teleoperation log of a real blimp",
                   "no", "needs real flight data; `neuroblimp identify` fits a `teleop --sim` "
                   "log of the simulated blimp (README, workflow steps 1-2), which checks the "
                   "method, not the paper's model")


def _loihi(results: Mapping[str, Any]) -> Finding | None:
    lava = results.get("lava")
    if not lava:
        return None
    fx, fl = lava["lava-fixed"], lava["lava"]
    here = (f"Lava 0.10 CPU simulation: fixed point {'equals' if fx['equal'] else 'differs from'}"
            f" the CPU fixed-point kernel (max |du| {fx['max_abs_u_diff']:.3g} V), floating "
            f"point within {fl['max_abs_u_diff']:.2g} V of the CPU f64 kernel")
    return Finding(here, "partly", "Lava's simulation of Loihi's arithmetic on a CPU; no Loihi "
                   "chip (Intel's lava-loihi extension is not public)")


def _energy(results: Mapping[str, Any]) -> Finding | None:
    en = results.get("energy", {})
    if "snn_loihi" not in en or "snn_cmos" not in en:
        return None
    lo, cpu = en["snn_loihi"]["picojoules_per_step"], en["snn_cmos"]["picojoules_per_step"]
    here = (f"estimate per control step: {lo:.0f} pJ on Loihi 1 neuro-cores against {cpu:.0f} "
            f"pJ for the same SNN on a 45 nm CPU datapath ({lo / cpu:.2f}x)")
    why = ("an estimate from op counts and cited per-operation energies (pre-silicon Loihi "
           "figures, docs/REFERENCES.md#energy-loihi, #energy-cmos), not a measurement; ")
    if lo < cpu:
        return Finding(here, "partly", why + "Loihi comes out lower")
    return Finding(here, "no", why + "a 10-5-1 network updates every neuron each step and has "
                   "little sparsity to exploit")


def _recipe_on_par(results: Mapping[str, Any]) -> Finding | None:
    """The same claim for the default recipe (issue 14) beside the paper preset's row."""
    rec = results.get("recipe")
    if not rec:
        return None
    flights = rec.get("flights", {})
    if not flights.get("snn") or not flights.get("pid"):
        return None

    def mean(kind: str) -> float:
        vals = [f["metrics"]["rmsae"] for f in flights[kind]]
        return sum(vals) / len(vals)

    snn, pid = mean("snn"), mean("pid")
    here = f"SNN {snn:.3f}, PID {pid:.3f} m (`fly --sim`, `--preset recipe`)"
    ratio = snn / pid
    verdict = "partly" if ratio <= 1.10 else "no"
    return Finding(here, verdict, f"{SIMULATED}; the recipe's SNN is {ratio:.2f} x the PID of "
                   "the same recipe (target 1.10 x)")


CLAIMS: list[Claim] = [
    _rmsae_claim("snn"), _rmsae_claim("ann"), _rmsae_claim("pid"),
    Claim("snn-on-par", "The SNN performs like the ANN and the PID",
          "RMSAE SNN 0.27, ANN 0.27, PID 0.29 m (real flights)", _on_par),
    Claim("snn-effort", "The SNN needs a low control effort",
          "conclusion: advantages of SNNs in adaptability and low control effort", _effort),
    Claim("model-fit", "The identified second-order model reproduces the blimp",
          f"RMSAE {PAPER_MODEL_RMSAE_M:.2f} m against flight data over 300 s", _model_fit),
    Claim("loihi", "The SNN can run on a neuromorphic processor (Loihi)",
          "conclusion (future work): on board neuromorphic controllers such as Loihi", _loihi),
    Claim("loihi-energy", "On Loihi the SNN would save energy",
          "conclusion (future work): advantages in processing time and energy", _energy),
    Claim("recipe-snn-on-par", "The SNN performs like the PID (evolved by the default recipe)",
          "RMSAE SNN 0.27, PID 0.29 m (real flights)", _recipe_on_par),
]


def add_claim(claim: Claim) -> None:
    """Add a row to the claims table (keys are unique)."""
    if any(c.key == claim.key for c in CLAIMS):
        raise ValueError(f"a claim {claim.key!r} exists")
    CLAIMS.append(claim)


def claims_table(results: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One dict per claim whose check found what it needs: key, claim, paper, here, the extra
    columns, reproduced, why."""
    rows = []
    for c in CLAIMS:
        f = c.check(results)
        if f is None:
            continue
        rows.append({"key": c.key, "claim": c.claim, "paper": c.paper, "here": f.here,
                     **f.columns, "reproduced": f.reproduced, "why": f.why})
    return rows


#: Targets of issue 14 that the report checks for the default recipe beside the paper preset:
#: (claim, controller, kind of check, bound). "abs": RMSAE [m] in fly --sim <= bound;
#: "vs_pid": RMSAE <= bound x the PID's of the same recipe.
RECIPE_CLAIMS: tuple[tuple[str, str, str, float], ...] = (
    ("recipe SNN RMSAE in fly --sim <= 0.45 m", "snn", "abs", 0.45),
    ("recipe SNN RMSAE <= 1.10 x the recipe PID's (fly --sim)", "snn", "vs_pid", 1.10),
)
