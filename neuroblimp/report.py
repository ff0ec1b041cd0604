"""The demo report: `out/report.md` and its PNG figures, from the demo's results."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from neuroblimp.demo import CONTROLLERS, PAPER_REAL_FLIGHT_RMSAE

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
    try:
        import backends.cpu._native as native

        out["neuroblimp-kernel"] = native.__version__
    except ImportError:
        out["neuroblimp-kernel"] = "not built"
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
    figs = out / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    tracking = tracking_table(results["flights"])
    ops = ops_per_step(results["counters"])
    fig_files = _figures(out, figs, results, runs, compiled, errors)
    prov = results["provenance"]
    cfg = results["config"]
    lines: list[str] = []
    w = lines.append
    w("# neuroblimp demo report\n")
    seeds = ", ".join(map(str, cfg["seeds"]))
    w(f"neuroblimp {prov['neuroblimp_version']}, commit `{prov['git_commit']}`, "
      f"Python {prov['python']}, created {prov['created']}; seeds {seeds}. "
      f"Command: `{prov['command']}`.\n")
    w("Versions: " + ", ".join(f"{k} {v}" for k, v in _versions().items()) + ".\n")
    w(f"Evolution: {cfg['populations']} populations x {cfg['population']} individuals x "
      f"{cfg['generations']} generations per controller and seed "
      f"({'reduced test configuration' if cfg['quick'] else 'the paper protocol'}). Evaluation: "
      f"waypoints 3, 2, 1, 2.5, 1.5 m, {cfg['hold_s']:g} s each, flown by `neuroblimp fly --sim` "
      "(the on-board loop with simulated radar frames through the radar pipeline, the 30 Hz "
      "blimp model, the actuator mapping).\n")

    w("## Tracking\n")
    w("Simulation: mean ± sd over the seeds (one evolution and one flight per seed). "
      "Real flight: the paper's figures (one flight each, real blimp).\n")
    w("| controller | RMSAE [m] (simulation) | RMSAE [m] (paper, real flight) | control effort "
      "[V s] | total variation of u [V] | time in ±0.2 m [%] |")
    w("|---|---|---|---|---|---|")
    for kind in CONTROLLERS:
        if kind not in tracking:
            continue
        t = tracking[kind]
        tib = {"mean": 100 * t["time_in_band"]["mean"], "sd": 100 * t["time_in_band"]["sd"]}
        w(f"| {kind.upper()} | {_pm(t['rmsae'])} | {PAPER_REAL_FLIGHT_RMSAE[kind]:.2f} | "
          f"{_pm(t['control_effort'], '.1f')} | {_pm(t['total_variation'], '.1f')} | "
          f"{_pm(tib, '.1f')} |")
    w("")
    if tracking:
        order = sorted(tracking, key=lambda k: tracking[k]["rmsae"]["mean"])
        w("Ranked by simulated RMSAE: " + " < ".join(k.upper() for k in order) + ". "
          "The simulation adds what evolution did not see (the radar pipeline and filter, the "
          "motors' dead zone, the servo's flip time, the safety supervisor), so a controller "
          "that switches often pays for it: compare the total variation of u. BENCHMARKS.md "
          "(Evolution) records what was checked about the SNN against the PID.\n")
    w("Evolution fitness (mean RMSAE over the 5 final re-evaluation episodes, training schedule):"
      "\n")
    w("| controller | " + " | ".join(f"seed {s}" for s in cfg["seeds"]) + " | wall time [s] |")
    w("|---|" + "---|" * (len(cfg["seeds"]) + 1))
    for kind in CONTROLLERS:
        rs = results["runs"][kind]
        w(f"| {kind.upper()} | " + " | ".join(f"{r['fitness']:.3f}" for r in rs) +
          f" | {sum(r['wall_s'] for r in rs):.1f} |")
    w("")

    w("## Op counts per control step\n")
    w("Read from the kernels' counters during the simulated flights above (SPEC.md section 7), "
      "averaged over every step of every flight.\n")
    keys = ["input_spikes", "synaptic_events", "neuron_updates", "spikes", "float_add",
            "float_mul", "int_add", "int_mul", "compare", "transcendental", "mem_reads"]
    w("| counter | " + " | ".join(k.upper() for k in CONTROLLERS if k in ops) + " |")
    w("|---|" + "---|" * len([k for k in CONTROLLERS if k in ops]))
    for key in keys:
        w(f"| {key} | " + " | ".join(f"{ops[k].get(key, 0):.3f}" for k in CONTROLLERS
                                     if k in ops) + " |")
    w("")

    w("## Energy per control step\n")
    w("From the op counts above and the cited per-operation energies "
      "([docs/REFERENCES.md](../docs/REFERENCES.md)): Loihi 1 figures (Davies et al. 2018, "
      "**pre-silicon**) for the SNN on neuro-cores; 45 nm CMOS "
      "(Horowitz 2014) arithmetic and SRAM reads for each controller on a CPU datapath; the "
      "control loop's share of the Pi Zero W's power.\n")
    w("| estimate | energy per step | not priced (count per step) | assumptions |")
    w("|---|---|---|---|")
    for e in results["energy"].values():
        unp = ", ".join(f"{k} {v:.2f}" for k, v in e["unpriced_per_step"].items()) or "-"
        val = _energy(e["picojoules_per_step"])
        w(f"| {e['name']} | {val} | {unp} | {'; '.join(e['assumptions'])} |")
    w("")

    en = results["energy"]
    if "snn_loihi" in en and "snn_cmos" in en:
        ratio = en["snn_loihi"]["picojoules_per_step"] / en["snn_cmos"]["picojoules_per_step"]
        w(f"On these figures the SNN's synapses and neurons on Loihi cost {ratio:.2f}x its "
          "arithmetic and memory reads on a 45 nm CPU datapath: every step updates all 10 "
          "compartments (52-81 pJ each) while only one input neuron fires, so in a 10-5-1 "
          "network the neuron updates, not the synaptic events, dominate, and event-driven "
          "hardware has little sparsity to exploit. Both are orders of magnitude below what "
          "the Pi spends running the loop.\n")

    lat = results["latency"]
    w("## Latency per step\n")
    w("| executor | per step |")
    w("|---|---|")
    rows = [("CPU kernel, native (inside `run`)", lat.get("cpu_native_ns"), "ns"),
            ("CPU kernel, `Kernel.step` from Python", lat.get("cpu_python_us"), "us"),
            ("numpy reference", lat.get("reference_us"), "us"),
            ("PyTorch per-step loop (the authors' approach)", lat.get("torch_per_step_us"), "us"),
            ("Lava simulation, floating point", lat.get("lava_us"), "us"),
            ("Lava simulation, fixed point", lat.get("lava_fixed_us"), "us")]
    for name, v, unit in rows:
        if v is not None:
            w(f"| {name} | {v:.3g} {'µs' if unit == 'us' else 'ns'} |")
    cg = results.get("callgrind")
    if cg:
        w(f"| CPU kernel, instructions per step (callgrind) | {cg['instructions_per_step']:.0f}"
          " instructions |")
    w("")
    w("Lava's figures are wall time per step of a run that includes starting its runtime; each "
      "LIF group and Dense is an OS process in Lava 0.10's CPU simulation.\n")

    lava, fixed = results["lava"], results["fixed"]
    w("## Lava equivalence and quantization\n")
    w(f"The best SNN on the first {lava['steps']} errors of its flight, in Lava "
      "(`Loihi2SimCfg`) against the CPU kernel:\n")
    w("| run | max abs u difference | spikes equal | verdict |")
    w("|---|---|---|---|")
    for name, label in (("lava", "Lava floating_pt vs CPU f64"),
                        ("lava-fixed", "Lava fixed_pt vs CPU fixed")):
        r = lava[name]
        w(f"| {label} | {r['max_abs_u_diff']:.3g} | {r.get('spikes_equal', '-')} | "
          f"{'equal' if r['equal'] else 'DIFFERENT'} |")
    w("")
    w(f"Quantization (8-bit weights, 12-bit decays, 24-bit state, 16-bit tanh table) over "
      f"{fixed['steps']} flight steps: u error RMS {fixed['u_rms_error']:.4f} V, max "
      f"{fixed['u_max_error']:.4f} V; closed-loop RMSAE on the waypoints (SPEC episode) "
      f"{fixed['closed_loop_rmsae_f64']:.3f} m in f64, {fixed['closed_loop_rmsae_fixed']:.3f} m "
      f"in fixed point. The CPU fixed kernel equals the numpy fixed reference bit for bit: "
      f"{fixed['cpu_fixed_equals_reference_fixed']}.\n")

    w("## Figures\n")
    for caption, rel in fig_files:
        w(f"![{caption}]({rel})\n")
        w(f"*{caption}*\n")
    w("## Stage times\n")
    w("| stage | seconds |")
    w("|---|---|")
    for name, t in results["stage_seconds"].items():
        w(f"| {name} | {t:.1f} |")
    w("")
    from nbcore.fileio import write_text

    write_text(out / "report.md", "\n".join(lines) + "\n")
    return {"tracking": tracking, "ops_per_step": ops, "energy": results["energy"],
            "figures": [rel for _, rel in fig_files]}


def _figures(out: Path, figs: Path, results: dict[str, Any], runs: dict[str, list[Any]],
             compiled: dict[str, Any], errors: np.ndarray) -> list[tuple[str, str]]:
    from nbcore.errors import require

    require("matplotlib", "sim")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nbcore.fileio import read_csv, savefig

    files: list[tuple[str, str]] = []
    # Fig. 6 per controller: altitude and reference over motor commands, best seed.
    for kind in CONTROLLERS:
        fl = min(results["flights"][kind], key=lambda f: f["metrics"]["rmsae"])
        t = read_csv(out / fl["log"])
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 5), sharex=True,
                                       gridspec_kw={"height_ratios": [2, 1]})
        ax1.plot(t["t"], t["h_ref"], "k--", lw=1, label="$h_{ref}$")
        ax1.plot(t["t"], t["h_true"], lw=1.2, label="$h$ (true)")
        ax1.plot(t["t"], t["altitude"], lw=0.6, alpha=0.6, label="radar altitude")
        ax1.set_ylabel("altitude [m]")
        ax1.legend(loc="upper right", fontsize=8)
        ax1.set_title(f"{kind.upper()} (seed {fl['seed']}): RMSAE {fl['metrics']['rmsae']:.3f} m"
                      " (hardware-in-the-loop simulation)")
        ax2.plot(t["t"], t["u"], lw=0.8, color="tab:red")
        ax2.set_ylabel("u [V]")
        ax2.set_xlabel("t [s]")
        fig.tight_layout()
        name = f"fig6_{kind}.png"
        savefig(fig, figs / name, dpi=110)
        plt.close(fig)
        files.append((f"{kind.upper()} flight: altitude over motor commands (paper Fig. 6)",
                      f"figures/{name}"))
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
    ax.legend(fontsize=8)
    fig.tight_layout()
    savefig(fig, figs / "fitness.png", dpi=110)
    plt.close(fig)
    files.append(("Fitness curves: best individual per generation, mean over seeds (faint: "
                  "raw; each generation has a new training episode)", "figures/fitness.png"))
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
    files.append(("The SNN's hidden spikes during its flight", "figures/spike_raster.png"))
    return files
