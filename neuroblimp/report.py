"""The demo report: `out/report.md` and its PNG figures, from the demo's results."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from neuroblimp.claims import CONTROLLERS, PAPER_REAL_FLIGHT_RMSAE, RECIPE_CLAIMS, claims_table
from snnir.paper import PAPER_WAYPOINTS

METRIC_KEYS = ("rmsae", "control_effort", "total_variation", "time_in_band")


def tracking_table(flights: dict[str, list[dict[str, Any]]]) -> dict[str, dict[str, Any]]:
    """Mean and sd over seeds of each flight metric, per controller."""
    out: dict[str, dict[str, Any]] = {}
    for kind, fl in flights.items():
        row: dict[str, Any] = {"n": len(fl)}
        for key in METRIC_KEYS:
            vals = np.array([f["metrics"][key] for f in fl], dtype=float)
            row[key] = {"mean": float(vals.mean()),
                        "sd": float(vals.std(ddof=1)) if vals.size > 1 else 0.0}
        out[kind] = row
    return out


def ops_per_step(counters: dict[str, dict[str, float]]) -> dict[str, dict[str, float]]:
    out = {}
    for kind, c in counters.items():
        steps = c.get("steps", 0)
        if steps:
            out[kind] = {k: v / steps for k, v in c.items() if k != "steps"}
    return out


def _versions() -> dict[str, str]:
    """Versions of the packages the demo's numbers depend on."""
    from importlib import metadata

    out = {}
    for name in ("numpy", "scipy", "deap", "lava-nc", "torch", "gpiozero", "matplotlib"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    from backends.cpu import KERNEL_VERSION

    out["neuroblimp-kernel"] = KERNEL_VERSION or "not built"
    return out


def _energy(pj: float) -> str:
    if pj >= 1e6:
        return f"{pj / 1e6:.2f} µJ"
    return f"{pj / 1e3:.1f} nJ" if pj >= 1e3 else f"{pj:.1f} pJ"


def _pm(d: dict[str, float], fmt: str = ".3f") -> str:
    return f"{d['mean']:{fmt}} ± {d['sd']:{fmt}}"


def write(out: Path, results: dict[str, Any], runs: dict[str, list[Any]], compiled: dict[str, Any],
          errors: np.ndarray) -> dict[str, Any]:
    """Write report.md and the figures; return the summary the report's numbers come from."""
    from nbcore.fileio import write_text
    from nbcore.outputs import make_folder

    figs = make_folder(out / "figures")
    tracking = tracking_table(results["flights"])
    ops = ops_per_step(results["counters"])
    claims = claims_table({**results, "tracking": tracking})
    three = snn_rmsaes(results)
    fig_files = _figures(out, figs, results, runs, compiled, errors)
    sections = (_header(results), _claims(claims), _tracking(results, tracking),
                _recipe(results, tracking), _three_rmsaes(three, results), _op_counts(ops),
                _energy_section(results, ops), _latency(results), _lava(results),
                _figure_list(fig_files), _stage_times(results))
    write_text(out / "report.md", "\n".join(line for sec in sections for line in sec) + "\n")
    return {"tracking": tracking, "ops_per_step": ops, "energy": results["energy"],
            "claims": claims, "snn_rmsaes": three, "figures": [rel for _, rel in fig_files]}


def best_seed(results: dict[str, Any], kind: str) -> int:
    """The seed whose run has the lowest final evolution fitness: the controller the paper's
    selection would fly (the demo compiles, quantizes and runs that SNN in Lava)."""
    return int(min(results["runs"][kind], key=lambda r: r["fitness"])["seed"])


def snn_rmsaes(results: dict[str, Any]) -> list[dict[str, Any]]:
    """The three RMSAEs of one SNN (the best seed's), each with what it measures."""
    cfg = results["config"]
    seed = best_seed(results, "snn")
    run = next(r for r in results["runs"]["snn"] if r["seed"] == seed)
    flight = next(f for f in results["flights"]["snn"] if f["seed"] == seed)
    waypoints = ", ".join(f"{w:g}" for w in PAPER_WAYPOINTS)
    spec = "SPEC's closed-loop episode: the linear 5 Hz plant, radar noise N(0, 0.1 m)"
    return [
        {"what": "evolution fitness", "rmsae": run["fitness"], "start_m": 0.0,
         "episodes": "5 re-evaluation episodes of the training schedule (10 random set-points "
                     "in [0, 3] m, 15 s each)", "loop": spec},
        {"what": "SPEC episode on the waypoints", "rmsae":
         results["fixed"]["closed_loop_rmsae_f64"], "start_m": 0.0,
         "episodes": f"waypoints {waypoints} m, {cfg['hold_s']:g} s each", "loop": spec},
        {"what": "`fly --sim`", "rmsae": flight["metrics"]["rmsae"],
         "start_m": float(flight.get("sim_h0", 1.0)),
         "episodes": f"waypoints {waypoints} m, {cfg['hold_s']:g} s each",
         "loop": "the on-board loop: radar frames through the pipeline and median filter, "
                 "actuator dead zone and servo, safety supervisor, the authors' 30 Hz model"},
    ]


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _claims(rows: list[dict[str, Any]]) -> list[str]:
    extra = [k for r in rows for k in r if k not in
             ("key", "claim", "paper", "here", "reproduced", "why")]
    extra = list(dict.fromkeys(extra))
    cols = ["claim", "paper (real flights)", "here (simulation)", *extra, "reproduced", "why"]
    keys = ["claim", "paper", "here", *extra, "reproduced", "why"]
    lines = ["## Claims of the paper, and what this demo reproduces\n",
             "The paper's figures are from real flights of the blimp; every figure measured "
             "here is a simulation (`neuroblimp fly --sim`, SPEC's episode) or an estimate. "
             "*partly*: the simulation agrees, but a simulation is not a flight; *no*: it "
             "does not, or the demo cannot test it. Rows come from `neuroblimp/claims.py`.\n",
             "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(_cell(r.get(k, "-")) if k != "reproduced" else
                                        f"**{r[k]}**" for k in keys) + " |")
    return lines + [""]


def _three_rmsaes(rows: list[dict[str, Any]], results: dict[str, Any]) -> list[str]:
    seed = best_seed(results, "snn")
    lines = ["## One SNN, three RMSAEs\n",
             f"The best SNN (seed {seed}: the lowest evolution fitness) is scored three ways, "
             "and the three are not comparable with each other: they fly different schedules, "
             "start at different altitudes and go through different loops. The paper's 0.27 m "
             "is a fourth: a real flight.\n",
             "| RMSAE | value [m] | schedule | start altitude | loop |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['what']} | {r['rmsae']:.3f} | {_cell(r['episodes'])} | "
                     f"{r['start_m']:g} m | {_cell(r['loop'])} |")
    return lines + ["", "`simulate` and SPEC's episode start the blimp at 0 m (h_0 = 0, as "
                        "evolution does); `fly --sim` starts it at 1 m (`--sim-h0`, a hand "
                        "launch), so its first set-point is approached from another height.\n"]


def _header(results: dict[str, Any]) -> list[str]:
    prov, cfg = results["provenance"], results["config"]
    seeds = ", ".join(map(str, cfg["seeds"]))
    waypoints = ", ".join(f"{w:g}" for w in PAPER_WAYPOINTS)
    return [
        "# neuroblimp demo report: a reproduction of the paper in simulation\n",
        f"neuroblimp {prov['neuroblimp_version']}, commit `{prov['git_commit']}`, "
        f"Python {prov['python']}, created {prov['created']}; seeds {seeds}. "
        f"Command: `{prov['command']}`.\n",
        "Versions: " + ", ".join(f"{k} {v}" for k, v in _versions().items()) + ".\n",
        f"Evolution: {cfg['populations']} populations x {cfg['population']} individuals x "
        f"{cfg['generations']} generations per controller and seed "
        f"({'reduced test configuration' if cfg['quick'] else 'the paper protocol'}). "
        f"Evaluation: waypoints {waypoints} m, {cfg['hold_s']:g} s each, flown by "
        "`neuroblimp fly --sim` (the on-board loop with simulated radar frames through the radar "
        "pipeline, the 30 Hz blimp model, the actuator mapping).\n",
    ]


def _tracking(results: dict[str, Any], tracking: dict[str, dict[str, Any]]) -> list[str]:
    cfg = results["config"]
    lines = [
        "## Tracking\n",
        "Simulation: mean ± sd over the seeds (one evolution and one flight per seed). "
        "Real flight: the paper's figures (one flight each, real blimp).\n",
        "| controller | RMSAE [m], simulation (`fly --sim`) | RMSAE [m], paper (real flight) | "
        "control effort [V s] (sim) | total variation of u [V] (sim) | time in ±0.2 m [%] "
        "(sim) |",
        "|---|---|---|---|---|---|",
    ]
    for kind in (k for k in CONTROLLERS if k in tracking):
        t = tracking[kind]
        tib = {"mean": 100 * t["time_in_band"]["mean"], "sd": 100 * t["time_in_band"]["sd"]}
        lines.append(f"| {kind.upper()} | {_pm(t['rmsae'])} | "
                     f"{PAPER_REAL_FLIGHT_RMSAE[kind]:.2f} | {_pm(t['control_effort'], '.1f')} | "
                     f"{_pm(t['total_variation'], '.1f')} | {_pm(tib, '.1f')} |")
    lines.append("")
    if tracking:
        order = sorted(tracking, key=lambda k: tracking[k]["rmsae"]["mean"])
        lines.append("Ranked by simulated RMSAE: " + " < ".join(k.upper() for k in order) + ". "
                     "The simulation adds what evolution did not see (the radar pipeline and "
                     "filter, the motors' dead zone, the servo's flip time, the safety "
                     "supervisor), so a controller that switches often pays for it: compare the "
                     "total variation of u. BENCHMARKS.md (Evolution) records what was checked "
                     "about the SNN against the PID.\n")
    lines += ["Evolution fitness (simulation: mean RMSAE over the 5 final re-evaluation episodes "
              "of the training schedule, SPEC's episode, start 0 m):\n",
              "| controller | " + " | ".join(f"seed {s}" for s in cfg["seeds"]) +
              " | wall time [s] |",
              "|---|" + "---|" * (len(cfg["seeds"]) + 1)]
    for kind in CONTROLLERS:
        rs = results["runs"][kind]
        lines.append(f"| {kind.upper()} | " + " | ".join(f"{r['fitness']:.3f}" for r in rs) +
                     f" | {sum(r['wall_s'] for r in rs):.1f} |")
    return lines + [""]


def _recipe(results: dict[str, Any], tracking: dict[str, dict[str, Any]]) -> list[str]:
    """The paper preset (the reproduction) beside the default recipe, and the recipe's claims."""
    rec = results.get("recipe")
    if not rec:
        return []
    mine = tracking_table(rec["flights"])
    seeds = ", ".join(str(r["seed"]) for r in next(iter(rec["runs"].values()), []))
    lines = ["## Paper preset and default recipe\n",
             "`neuroblimp evolve --preset paper` (the reproduction, seeds as above) beside the "
             f"default `--preset recipe` (seeds {seeds}; FORMATS.md, presets), both flown by "
             "`fly --sim` on the same waypoints: RMSAE [m] and time within ±0.2 m.\n",
             "| controller | paper preset RMSAE | recipe RMSAE | paper preset in ±0.2 m [%] | "
             "recipe in ±0.2 m [%] | recipe result kept |", "|---|---|---|---|---|---|"]
    for kind in (k for k in CONTROLLERS if k in tracking and k in mine):
        a, b = tracking[kind], mine[kind]
        kept = ", ".join(sorted({str(r.get("source")) for r in rec["runs"][kind]}))
        lines.append(f"| {kind.upper()} | {_pm(a['rmsae'])} | {_pm(b['rmsae'])} | "
                     f"{100 * a['time_in_band']['mean']:.1f} | "
                     f"{100 * b['time_in_band']['mean']:.1f} | {kept} |")
    lines += ["", "| claim (issue 14, default recipe) | measured | met |", "|---|---|---|"]
    for claim, kind, how, bound in RECIPE_CLAIMS:
        if kind not in mine or (how == "vs_pid" and "pid" not in mine):
            continue
        v = mine[kind]["rmsae"]["mean"]
        if how == "vs_pid":
            v = v / mine["pid"]["rmsae"]["mean"]
        lines.append(f"| {claim} | {v:.3f}{' x' if how == 'vs_pid' else ' m'} | "
                     f"{'yes' if v <= bound else 'no'} |")
    return lines + [""]


#: The counters the op-count table shows, in its order (SPEC section 7).
OP_KEYS = ("input_spikes", "synaptic_events", "neuron_updates", "spikes", "float_add",
           "float_mul", "int_add", "int_mul", "compare", "transcendental", "mem_reads")


def _op_counts(ops: dict[str, dict[str, float]]) -> list[str]:
    kinds = [k for k in CONTROLLERS if k in ops]
    lines = ["## Op counts per control step\n",
             "Read from the kernels' counters during the simulated flights above (SPEC.md "
             "section 7), averaged over every step of every flight.\n",
             "| counter | " + " | ".join(k.upper() for k in kinds) + " |",
             "|---|" + "---|" * len(kinds)]
    for key in OP_KEYS:
        lines.append(f"| {key} | " + " | ".join(f"{ops[k].get(key, 0):.3f}" for k in kinds) +
                     " |")
    return lines + [""]


def _du_verdict(max_du: float) -> str:
    from neuroblimp.ir import MAX_DU

    return (f"above the {MAX_DU:g} V at which `neuroblimp ir quantize` warns" if max_du > MAX_DU
            else f"within the {MAX_DU:g} V at which `neuroblimp ir quantize` warns")


def _references_link(out: str) -> str:
    """docs/REFERENCES.md as a link that works from OUT/report.md wherever OUT is (plain text
    where the package runs without its source tree)."""
    import os

    refs = Path(__file__).resolve().parent.parent / "docs" / "REFERENCES.md"
    if not refs.exists():
        return "docs/REFERENCES.md in the neuroblimp repository"
    return f"[docs/REFERENCES.md]({os.path.relpath(refs, Path(out).resolve())})"


def _energy_section(results: dict[str, Any], ops: dict[str, dict[str, float]]) -> list[str]:
    lines = ["## Energy per control step\n",
             "From the op counts above and the cited per-operation energies "
             f"({_references_link(results['config']['out'])}): Loihi 1 figures (Davies et al. "
             "2018, **pre-silicon**) for the SNN on neuro-cores; 45 nm CMOS (Horowitz 2014) "
             "arithmetic and SRAM reads for each controller on a CPU datapath; the control "
             "loop's share of the Pi Zero W's power.\n",
             "| estimate | energy per step | not priced (count per step) | assumptions |",
             "|---|---|---|---|"]
    en = results["energy"]
    for e in en.values():
        unp = ", ".join(f"{k} {v:.2f}" for k, v in e["unpriced_per_step"].items()) or "-"
        lines.append(f"| {e['name']} | {_energy(e['picojoules_per_step'])} | {unp} | "
                     f"{'; '.join(e['assumptions'])} |")
    lines.append("")
    snn = ops.get("snn", {})
    if "snn_loihi" in en and "snn_cmos" in en and snn:
        ratio = en["snn_loihi"]["picojoules_per_step"] / en["snn_cmos"]["picojoules_per_step"]
        lines.append(
            f"On these figures the SNN's synapses and neurons on Loihi cost {ratio:.2f}x its "
            f"arithmetic and memory reads on a 45 nm CPU datapath: every step updates "
            f"{snn.get('neuron_updates', 0):.0f} compartments (52-81 pJ each) while "
            f"{snn.get('input_spikes', 0):.0f} input neuron and {snn.get('spikes', 0):.2f} hidden "
            "neurons fire on average, so the neuron updates, not the synaptic events, dominate, "
            "and event-driven hardware has little sparsity to exploit. Both are orders of "
            "magnitude below what the Pi spends running the loop.\n")
    return lines


def _latency(results: dict[str, Any]) -> list[str]:
    lat = results["latency"]
    lines = ["## Latency per step\n", "| executor | per step |", "|---|---|"]
    rows = [("CPU kernel, native (inside `run`)", lat.get("cpu_native_ns"), "ns"),
            ("CPU kernel, `Kernel.step` from Python", lat.get("cpu_python_us"), "us"),
            ("numpy reference", lat.get("reference_us"), "us"),
            ("PyTorch per-step loop (the authors' approach)", lat.get("torch_per_step_us"), "us"),
            ("Lava simulation, floating point", lat.get("lava_us"), "us"),
            ("Lava simulation, fixed point", lat.get("lava_fixed_us"), "us")]
    for name, v, unit in rows:
        if v is not None:
            lines.append(f"| {name} | {v:.3g} {'µs' if unit == 'us' else 'ns'} |")
    cg = results.get("callgrind")
    if cg:
        lines.append(f"| CPU kernel, instructions per step (callgrind) | "
                     f"{cg['instructions_per_step']:.0f} instructions |")
    return lines + ["", "Lava's figures are wall time per step of a run that includes starting "
                        "its runtime; each LIF group and Dense is an OS process in Lava 0.10's "
                        "CPU simulation.\n"]


def _lava(results: dict[str, Any]) -> list[str]:
    lava, fixed = results["lava"], results["fixed"]
    lines = ["## Lava equivalence and quantization\n",
             f"The best SNN on the first {lava['steps']} errors of its flight, in Lava "
             "(`Loihi2SimCfg`) against the CPU kernel:\n",
             "| run | max abs u difference | spikes equal | verdict |", "|---|---|---|---|"]
    for name, label in (("lava", "Lava floating_pt vs CPU f64"),
                        ("lava-fixed", "Lava fixed_pt vs CPU fixed")):
        r = lava[name]
        lines.append(f"| {label} | {r['max_abs_u_diff']:.3g} | {r.get('spikes_equal', '-')} | "
                     f"{'equal' if r['equal'] else 'DIFFERENT'} |")
    return lines + [
        "",
        f"Quantization (8-bit weights, 12-bit decays, 24-bit state, 16-bit tanh table) over "
        f"{fixed['steps']} flight steps: u error RMS {fixed['u_rms_error']:.4f} V, max "
        f"{fixed['u_max_error']:.4f} V ({_du_verdict(fixed['u_max_error'])}); closed-loop "
        f"RMSAE on the waypoints (SPEC episode, "
        f"start 0 m) {fixed['closed_loop_rmsae_f64']:.3f} m in f64, "
        f"{fixed['closed_loop_rmsae_fixed']:.3f} m in fixed point. The CPU fixed kernel "
        f"equals the numpy fixed reference bit for bit: "
        f"{fixed['cpu_fixed_equals_reference_fixed']}.\n"]


def _figure_list(fig_files: list[tuple[str, str]]) -> list[str]:
    lines = ["## Figures\n"]
    for caption, rel in fig_files:
        lines += [f"![{caption}]({rel})\n", f"*{caption}*\n"]
    return lines


def _stage_times(results: dict[str, Any]) -> list[str]:
    return ["## Stage times\n", "| stage | seconds |", "|---|---|",
            *(f"| {name} | {t:.1f} |" for name, t in results["stage_seconds"].items()), ""]


def _readable_legend(leg: Any) -> None:
    """Legend lines drawn thick and opaque, whatever the plotted line's width and alpha."""
    for handle in leg.legend_handles:
        if handle is not None:
            handle.set_linewidth(2.0)
            handle.set_alpha(1.0)


def _figures(out: Path, figs: Path, results: dict[str, Any], runs: dict[str, list[Any]],
             compiled: dict[str, Any], errors: np.ndarray) -> list[tuple[str, str]]:
    from nbcore.errors import require

    require("matplotlib", "sim")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nbcore.fileio import read_csv, savefig

    files: list[tuple[str, str]] = []
    # Fig. 6 per controller: altitude and reference over motor commands, for the seed the
    # paper's selection picks (lowest evolution fitness), not the best flight.
    for kind in CONTROLLERS:
        seed = best_seed(results, kind)
        fl = next(f for f in results["flights"][kind] if f["seed"] == seed)
        ranked = sorted(f["metrics"]["rmsae"] for f in results["flights"][kind])
        rank = ranked.index(fl["metrics"]["rmsae"]) + 1
        t = read_csv(out / fl["log"])
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 5), sharex=True,
                                       gridspec_kw={"height_ratios": [2, 1]})
        ax1.plot(t["t"], t["h_ref"], "k--", lw=1, label="$h_{ref}$ (set-point)")
        ax1.plot(t["t"], t["altitude"], lw=0.7, color="tab:orange", alpha=0.7,
                 label="radar altitude (simulated frames)")
        ax1.plot(t["t"], t["h_true"], lw=1.3, color="tab:blue", label="$h$ (true, simulated)")
        ax1.set_ylabel("altitude [m]")
        _readable_legend(ax1.legend(loc="upper right", fontsize=8, framealpha=0.9))
        ax1.set_title(f"{kind.upper()}, seed {seed}, fly --sim (simulation, not a flight): "
                      f"RMSAE {fl['metrics']['rmsae']:.3f} m", fontsize=10)
        ax2.plot(t["t"], t["u"], lw=0.8, color="tab:red")
        ax2.set_ylabel("u [V]")
        ax2.set_xlabel("t [s]")
        fig.tight_layout()
        name = f"fig6_{kind}.png"
        savefig(fig, figs / name, dpi=110)
        plt.close(fig)
        files.append((f"{kind.upper()} in the hardware-in-the-loop simulation (`fly --sim`, "
                      f"start at 1 m), seed {seed}: the run with the lowest evolution fitness, "
                      f"as the paper selects its controller (its flight RMSAE ranks {rank} of "
                      f"{len(ranked)} seeds). Altitude over the motor command, as the paper's "
                      "Fig. 6, which shows a real flight", f"figures/{name}"))
    # Fitness curves: each generation draws a new episode, so the raw best fitness jumps with
    # the episode's difficulty; plot its mean over seeds, smoothed, over the raw band.
    fig, ax = plt.subplots(figsize=(7, 4))
    colors = {"snn": "tab:purple", "ann": "tab:blue", "pid": "tab:green"}
    for kind in CONTROLLERS:
        per_seed = []
        for run in runs[kind]:
            gens: dict[int, float] = {}
            for rec in run.logbook:
                g = int(rec["gen"])
                gens[g] = min(gens.get(g, np.inf), float(rec["min"]))
            per_seed.append([gens[g] for g in sorted(gens)])
        n = min(len(x) for x in per_seed)
        curve = np.mean([x[:n] for x in per_seed], axis=0)
        ax.plot(np.arange(n), curve, lw=0.5, alpha=0.3, color=colors[kind])
        win = max(1, min(15, n // 5))
        smooth = np.convolve(curve, np.ones(win) / win, mode="valid")
        ax.plot(np.arange(smooth.size) + (win - 1) / 2, smooth, lw=2, color=colors[kind],
                label=f"{kind.upper()} ({len(per_seed)} seeds, {win}-generation mean)")
    ax.set_xlabel("generation")
    ax.set_ylabel("best RMSAE on the generation's episode [m]")
    ax.set_yscale("log")
    _readable_legend(ax.legend(fontsize=8))
    fig.tight_layout()
    savefig(fig, figs / "fitness.png", dpi=110)
    plt.close(fig)
    files.append(("Fitness curves (simulation, SPEC's episode): best individual per generation, "
                  "mean over seeds (faint: raw; each generation has a new training episode)",
                  "figures/fitness.png"))
    # Spike raster of the best SNN over its flight's errors.
    import backends.cpu as cpu

    rec = cpu.compile(compiled["net"], mode="f64").run_record(errors)
    sp = np.asarray(rec["spikes"], dtype=bool)
    dt = compiled["net"].dt
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 4), sharex=True)
    for i in range(sp.shape[1]):
        ks = np.flatnonzero(sp[:, i])
        ax1.vlines(ks * dt, i + 0.6, i + 1.4, lw=0.6)
    ax1.set_ylabel("hidden neuron")
    ax1.set_title(f"SNN spike raster ({int(sp.sum())} spikes in {sp.shape[0]} steps)")
    ax2.plot(np.arange(errors.shape[0]) * dt, errors, lw=0.7)
    ax2.set_ylabel("error [m]")
    ax2.set_xlabel("t [s]")
    fig.tight_layout()
    savefig(fig, figs / "spike_raster.png", dpi=110)
    plt.close(fig)
    files.append((f"The best SNN's hidden spikes (seed {best_seed(results, 'snn')}) on the "
                  "errors of its `fly --sim` flight", "figures/spike_raster.png"))
    return files
