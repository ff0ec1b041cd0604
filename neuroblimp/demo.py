"""`neuroblimp demo`: the paper end to end, on embedded defaults, with no network.

Stages (each a function, so tests and benchmarks can call one alone):

1. evolve the SNN, the ANN and the PID with the paper's protocol (`evolve.run`), once per seed,
   and with the default recipe (`evolve --preset recipe`) for the recipe seeds;
2. compile the best SNN: quantize it, build the CPU kernel in f64 and fixed point, the Lava
   graph, and measure the quantization error;
3. fly every evolved controller over the evaluation waypoints (3, 2, 1, 2.5, 1.5 m, 60 s each)
   in the hardware-in-the-loop simulation (`neuroblimp fly --sim`: simulated radar frames
   through the real radar pipeline), reading the kernels' op counters of the actual flight;
4. run the same SNN in Lava (float and fixed) on the flight's errors and check equivalence;
5. measure latency per step on every backend, and instructions per step with callgrind;
6. write `out/report.md` with the tables and PNG figures (`neuroblimp.report`).

The paper's full protocol takes seconds here with the Rust evaluator, so it is the default;
`--quick` shrinks every stage for tests (the same code path, smaller numbers).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from nbcore.errors import UserError
from neuroblimp.claims import CONTROLLERS
from snnir.paper import PAPER_WAYPOINTS, waypoints_text

#: What the demo writes into OUT: what `--force` replaces (and nothing else).
DEMO_ENTRIES = ("runs", "build", "flights", "figures", "report.md", "results.json")
#: Bytes the demo holds per step of one evaluation flight (logs read back, episodes).
DEMO_BYTES_PER_STEP = 4096


@dataclass
class DemoConfig:
    out: Path = Path("out")
    seeds: tuple[int, ...] = (1, 2, 3, 4, 5)
    populations: int = 5
    population: int = 100
    generations: int = 300
    hold_s: float = 60.0            # seconds per evaluation waypoint
    noise: float = 0.1
    lava_steps: int = 1500          # steps of the Lava equivalence run
    latency_steps: int = 20_000
    callgrind: bool = True
    quick: bool = False
    recipe_seeds: tuple[int, ...] = (1,)   # seeds of the default recipe beside the paper's
    recipe: dict[str, Any] = field(default_factory=dict)   # overrides of the recipe's settings
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def quick_config(cls, out: Path) -> DemoConfig:
        """The reduced configuration of the test suite: every stage, small numbers."""
        return cls(out=out, seeds=(1, 2), populations=2, population=8, generations=3,
                   hold_s=3.0, lava_steps=60, latency_steps=500, callgrind=False, quick=True,
                   recipe={"generations": 1, "population": 4, "hold_s": 2.0, "n_setpoints": 2,
                           "train_episodes": 1, "final_episodes": 1})


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="the main job: evolve, compile, simulate, compare, report",
                       description="Reproduce the paper end to end on embedded defaults: "
                       "evolve SNN, ANN and PID, compile the SNN (CPU f64 and fixed, Lava), "
                       "fly the evaluation waypoints in the hardware-in-the-loop simulation, "
                       "and write OUT/report.md.")
    p.add_argument("--out", default="out", help="output folder (default: out)")
    p.add_argument("--seeds", default="1,2,3,4,5",
                   help="evolution seeds, one run per controller and seed (default 1,2,3,4,5)")
    p.add_argument("--generations", type=int, help="generations (default: the paper's 300)")
    p.add_argument("--populations", type=int, help="populations (default: the paper's 5)")
    p.add_argument("--population", type=int, help="individuals (default: the paper's 100)")
    p.add_argument("--hold", type=float, help="seconds per evaluation waypoint (default 60)")
    p.add_argument("--quick", action="store_true",
                   help="a reduced configuration (seconds, for tests): same stages")
    p.add_argument("--no-callgrind", action="store_true", help="skip the valgrind stage")
    p.add_argument("--force", action="store_true",
                   help="replace a non-empty output folder whole (it is kept as OUT.previous "
                   "until the new report is written, and put back if the demo fails)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.set_defaults(func=cmd_demo)


def cmd_demo(args: argparse.Namespace) -> int:
    out = Path(args.out)
    cfg = DemoConfig.quick_config(out) if args.quick else DemoConfig(out=out)
    try:
        cfg.seeds = tuple(int(s) for s in args.seeds.split(",") if s.strip()) \
            if args.seeds != "1,2,3,4,5" or not args.quick else cfg.seeds
    except ValueError:
        raise UserError(f"--seeds must be comma-separated integers, got {args.seeds!r}") from None
    if not cfg.seeds:
        raise UserError("--seeds needs at least one seed")
    for name in ("generations", "populations", "population"):
        if getattr(args, name) is not None:
            setattr(cfg, name, getattr(args, name))
    if args.hold is not None:
        if not args.hold > 0:
            raise UserError(f"--hold must be > 0 s, got {args.hold}")
        cfg.hold_s = args.hold
    if args.no_callgrind:
        cfg.callgrind = False
    from nbcore.resources import require_memory, steps

    n_steps = len(PAPER_WAYPOINTS) * steps(cfg.hold_s, 0.2, "--hold")
    require_memory(n_steps * DEMO_BYTES_PER_STEP, "--hold", cfg.hold_s,
                   f"flights of {n_steps} steps")
    previous = set_aside(out, args.force)
    try:
        results = run_demo(cfg)
    except BaseException:
        if previous is not None:
            shutil.rmtree(out, ignore_errors=True)
            previous.rename(out)
            print(f"[demo] failed: {out} is back as it was before", file=sys.stderr)
        raise
    if previous is not None:
        shutil.rmtree(previous)
    if args.json:
        from nbcore.console import print_json

        print_json(results["summary"])
    return 0


def set_aside(out: Path, force: bool) -> Path | None:
    """Make room for a demo in `out`. An empty or missing folder is used as it is. A folder
    with anything in it is refused without `force`; with it, the folder is renamed to
    OUT.previous beside it, for the caller to delete once the new demo is complete (or to put
    back when it fails), so `--force` replaces OUT whole (no stale file of an earlier run
    stays) and nothing is lost before the replacement exists. Returns the set-aside folder."""
    if out.exists() and not out.is_dir():
        raise UserError("--out is not a folder", where=str(out))
    if not out.exists() or not any(out.iterdir()):
        return None
    what = "holds a report" if (out / "report.md").exists() else "is not empty"
    if not force:
        raise UserError(f"output folder {what}; use --force to replace it", where=str(out))
    here = Path.cwd().resolve()
    if here == out.resolve() or out.resolve() in here.parents:
        raise UserError("--force would replace the folder this command runs in; "
                        "name a folder below it", where=str(out))
    previous = out.with_name(out.name + ".previous")
    if previous.exists() or previous.is_symlink():
        raise UserError(f"{previous} exists (left by an interrupted `demo --force`); "
                        "remove it or move it back first", where=str(previous))
    out.rename(previous)
    return previous


class Progress:
    """One line per stage on stderr, with its time; the total at the end."""

    def __init__(self) -> None:
        self.t0 = time.perf_counter()
        self.times: dict[str, float] = {}

    def stage(self, name: str) -> _Stage:
        return _Stage(self, name)


class _Stage:
    def __init__(self, progress: Progress, name: str) -> None:
        self.p, self.name = progress, name

    def __enter__(self) -> _Stage:
        print(f"[demo] {self.name} ...", file=sys.stderr, flush=True)
        self.t = time.perf_counter()
        return self

    def __exit__(self, *exc: Any) -> None:
        dt = time.perf_counter() - self.t
        self.p.times[self.name] = dt
        if exc[0] is None:
            print(f"[demo] {self.name}: {dt:.1f} s", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------- stages


def stage_evolve(cfg: DemoConfig) -> dict[str, list[Any]]:
    """Evolve each controller once per seed; the run folders go to OUT/runs/KIND-sSEED."""
    import evolve
    from evolve.config import EvolveConfig

    runs: dict[str, list[Any]] = {}
    for kind in CONTROLLERS:
        runs[kind] = []
        for seed in cfg.seeds:
            ecfg = EvolveConfig(controller=kind, populations=cfg.populations,
                                population=cfg.population, generations=cfg.generations,
                                noise=cfg.noise, seed=seed, checkpoint_every=0)
            out = cfg.out / "runs" / f"{kind}-s{seed}"
            if out.exists():
                shutil.rmtree(out)
            runs[kind].append(evolve.run(ecfg, out, progress="none"))
    return runs


def stage_evolve_recipe(cfg: DemoConfig) -> dict[str, list[Any]]:
    """The default recipe (`evolve --preset recipe`) for each controller and recipe seed; the
    run folders go to OUT/runs/KIND-recipe-sSEED. In the flight world: the Rust engine's
    flight model (seconds per run), or numpy where the extension is missing (minutes)."""
    import evolve
    from evolve.config import preset_config
    from evolve.engines import resolve_name

    runs: dict[str, list[Any]] = {}
    for kind in CONTROLLERS:
        runs[kind] = []
        for seed in cfg.recipe_seeds:
            ecfg = preset_config("recipe", kind, seed=seed, checkpoint_every=0, **cfg.recipe)
            if resolve_name("auto", ecfg.needs) != "rust" and not cfg.quick:
                print(f"[demo] recipe {kind} seed {seed} on the numpy flight model (minutes)",
                      file=sys.stderr, flush=True)
            out = cfg.out / "runs" / f"{kind}-recipe-s{seed}"
            if out.exists():
                shutil.rmtree(out)
            runs[kind].append(evolve.run(ecfg, out, progress="none"))
    return runs


def best_of(runs: list[Any]) -> Any:
    """The run whose result has the lowest final fitness (the paper's selection)."""
    return min(runs, key=lambda r: r.fitness)


def stage_compile(cfg: DemoConfig, snn: Any) -> dict[str, Any]:
    """Quantize the best SNN, build its CPU kernels and Lava graph description."""
    import snnir
    from backends import registry
    from blimp.model import default_plant
    from nbcore.outputs import make_folder
    from snnir import quantize

    build = make_folder(cfg.out / "build")
    from nbcore.provenance import provenance

    snnir.save(snn, build / "snn.json", provenance=provenance())
    qnet = quantize.quantize(snn)
    from nbcore.provenance import provenance

    quantize.save(qnet, build / "snn.fixed.json", provenance=provenance())
    info: dict[str, Any] = {"net": snn, "qnet": qnet, "files": ["build/snn.json",
                                                                "build/snn.fixed.json"]}
    lava_info = registry.write(snn, "lava", build / "lava", plant=default_plant().linear())
    info["lava_graph"] = lava_info or {}
    info["files"].append("build/lava")
    return info


def stage_fly(cfg: DemoConfig, runs: dict[str, list[Any]], tag: str = ""
              ) -> dict[str, list[dict[str, Any]]]:
    """Fly every evolved controller over the waypoints through `neuroblimp fly --sim`
    (`tag`: "-recipe" for the runs of `stage_evolve_recipe`)."""
    from blimp import metrics
    from hardware import fly
    from nbcore.fileio import read_csv
    from nbcore.outputs import make_folder

    flights: dict[str, list[dict[str, Any]]] = {}
    for kind, kind_runs in runs.items():
        flights[kind] = []
        for run in kind_runs:
            seed = int(run.settings["seed"])
            net_path = cfg.out / "runs" / f"{kind}{tag}-s{seed}" / "best.json"
            log = cfg.out / "flights" / f"{kind}{tag}-s{seed}.csv"
            make_folder(log.parent)
            if log.exists():
                log.unlink()
            parser = argparse.ArgumentParser()
            fly.add_arguments(parser)
            args = parser.parse_args([
                "--sim", "--controller", str(net_path), "--log", str(log),
                "--waypoints", waypoints_text(), "--hold", str(cfg.hold_s),
                "--seed", str(seed), "--no-watchdog", "--port", "-1"])
            summary = _fly(fly, args)
            table = read_csv(log)
            m = metrics.compute(table["h_ref"], table["h_true"], table["u"], dt=run.best_net.dt)
            flights[kind].append({"seed": seed, "log": str(log.relative_to(cfg.out)),
                                  "summary": summary, "metrics": m, "sim_h0": args.sim_h0})
    return flights


def _fly(fly: Any, args: argparse.Namespace) -> dict[str, Any]:
    import contextlib
    import io

    buf = io.StringIO()
    args.json = True
    with contextlib.redirect_stdout(buf):
        rc = fly.run(args)
    if rc != 0:
        raise RuntimeError(f"fly --sim exited {rc}: {buf.getvalue()[-500:]}")
    return json.loads(buf.getvalue())


def stage_fixed(cfg: DemoConfig, compiled: dict[str, Any], errors: Any) -> dict[str, Any]:
    """Quantization error of u (RMS, max) of the fixed kernel against f64 on flight errors,
    and the closed-loop RMSAE of both on the waypoints (SPEC episode)."""
    import numpy as np

    import backends.cpu as cpu
    from blimp.model import default_plant
    from snnir.episode import Scenario, run_controller, run_episodes, waypoint_references
    from snnir.fixed import compile as fixed_compile

    net, qnet = compiled["net"], compiled["qnet"]
    u64 = cpu.compile(net, mode="f64").run(errors)
    ufx = cpu.compile(qnet, mode="fixed").run(errors)
    ufx_ref = fixed_compile(qnet).run(errors)
    d = ufx - u64
    plant = default_plant().linear()
    refs = waypoint_references(PAPER_WAYPOINTS, cfg.hold_s, net.dt)
    f64_rmsae = float(run_episodes(net, plant, refs, cfg.noise, 1)["rmsae"][0])
    fixed_rmsae = float(run_controller(cpu.compile(qnet, mode="fixed"),
                                       Scenario(plant, refs, cfg.noise, 1))[0])
    return {"steps": int(errors.shape[0]), "u_rms_error": float(np.sqrt(np.mean(d * d))),
            "u_max_error": float(np.max(np.abs(d))),
            "cpu_fixed_equals_reference_fixed": bool(np.array_equal(ufx, ufx_ref)),
            "closed_loop_rmsae_f64": f64_rmsae, "closed_loop_rmsae_fixed": fixed_rmsae}


def stage_lava(cfg: DemoConfig, compiled: dict[str, Any], errors: Any) -> dict[str, Any]:
    """The SNN in Lava, float and fixed, on the first `lava_steps` errors of the flight."""
    import numpy as np

    import backends.cpu as cpu
    from backends import registry

    e = errors[: cfg.lava_steps]
    out: dict[str, Any] = {"steps": int(e.shape[0])}
    for name, net, mode in (("lava", compiled["net"], "f64"),
                            ("lava-fixed", compiled["qnet"], "fixed")):
        t0 = time.perf_counter()
        ctl = registry.compile(net, name)
        t_build = time.perf_counter() - t0
        t0 = time.perf_counter()
        rec = ctl.run_record(e)
        t_run = time.perf_counter() - t0
        cpu_rec = cpu.compile(net, mode=mode).run_record(e)
        diff = np.abs(np.asarray(rec["u"]) - cpu_rec["u"])
        res = {"max_abs_u_diff": float(diff.max()), "build_s": t_build, "run_s": t_run,
               "us_per_step": 1e6 * t_run / e.shape[0]}
        if "spikes" in rec:
            res["spikes_equal"] = bool(np.array_equal(np.asarray(rec["spikes"], dtype=bool),
                                                      cpu_rec["spikes"]))
        res["equal"] = bool(diff.max() <= 1e-9) if mode == "f64" else bool(diff.max() == 0)
        out[name] = res
    return out


def stage_latency(cfg: DemoConfig, net: Any, errors: Any) -> dict[str, Any]:
    """Latency per step: CPU kernel native (inside run) and from Python, the numpy reference,
    the PyTorch per-step loop of the authors' approach."""
    import numpy as np

    import backends.cpu as cpu
    from snnir.reference import compile as ref_compile

    rng = np.random.default_rng(0)
    e = rng.uniform(-1, 1, cfg.latency_steps)
    k = cpu.compile(net, mode="f64")
    out: dict[str, Any] = {}
    big = np.tile(e, max(1, 1_000_000 // e.shape[0]))
    t0 = time.perf_counter()
    k.run(big)
    out["cpu_native_ns"] = 1e9 * (time.perf_counter() - t0) / big.shape[0]
    step = k.step
    t0 = time.perf_counter()
    for x in e:
        step(x)
    out["cpu_python_us"] = 1e6 * (time.perf_counter() - t0) / e.shape[0]
    r = ref_compile(net)
    n_ref = max(200, e.shape[0] // 10)
    t0 = time.perf_counter()
    for x in e[:n_ref]:
        r.step(x)
    out["reference_us"] = 1e6 * (time.perf_counter() - t0) / n_ref
    TorchSNN = _torch_snn_class()
    if TorchSNN is not None:
        import torch

        from snnir.genome import to_genome

        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # one individual's tiny tensors: threads only add overhead
        try:
            t = TorchSNN(to_genome(net))
            n_t = max(100, e.shape[0] // 40)
            for x in e[:10]:
                t.step(float(x))  # warm-up
            t0 = time.perf_counter()
            for x in e[:n_t]:
                t.step(float(x))
            out["torch_per_step_us"] = 1e6 * (time.perf_counter() - t0) / n_t
        finally:
            torch.set_num_threads(threads)
    return out


def _torch_snn_class() -> Any:
    """`bench/torch_baseline.py`'s TorchSNN, loaded from the source tree (None without torch)."""
    import importlib.util

    path = Path(__file__).resolve().parent.parent / "bench" / "torch_baseline.py"
    try:
        import torch  # noqa: F401
    except ImportError:
        return None
    if not path.exists():
        return None
    spec = importlib.util.spec_from_file_location("neuroblimp_torch_baseline", path)
    mod = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod.TorchSNN


def stage_callgrind(cfg: DemoConfig) -> dict[str, Any] | None:
    """Instructions per kernel step from valgrind callgrind (None where valgrind is missing)."""
    if not cfg.callgrind or shutil.which("valgrind") is None:
        return None
    try:
        from neuroblimp.callgrind import kernel_instructions_per_step
    except ImportError:
        return None
    return kernel_instructions_per_step()


def flight_counters(flights: dict[str, list[dict[str, Any]]]) -> dict[str, dict[str, float]]:
    """Op counters per control step of each controller, summed over its flights."""
    out: dict[str, dict[str, float]] = {}
    for kind, fl in flights.items():
        total: dict[str, float] = {}
        for f in fl:
            for k, v in f["summary"].get("counters", {}).items():
                total[k] = total.get(k, 0) + v
        out[kind] = total
    return out


def stage_energy(counters: dict[str, dict[str, float]], hidden: int,
                 latency: dict[str, Any]) -> dict[str, Any]:
    from neuroblimp import energy

    est: dict[str, Any] = {}
    if counters.get("snn", {}).get("steps"):
        est["snn_loihi"] = energy.loihi(counters["snn"], hidden).to_dict()
    for kind in CONTROLLERS:
        if counters.get(kind, {}).get("steps"):
            est[f"{kind}_cmos"] = energy.cmos(counters[kind], f"{kind.upper()} on a 45 nm CPU"
                                              ).to_dict()
    if "cpu_python_us" in latency:
        import platform

        where = platform.machine()
        where = "the Pi" if where.startswith("armv6") else f"this {where} machine, not a Pi Zero"
        est["pi_share"] = energy.pi_share(latency["cpu_python_us"] * 1e-6,
                                          measured_on=where).to_dict()
    return est


# ---------------------------------------------------------------------------- main


def run_demo(cfg: DemoConfig) -> dict[str, Any]:
    """Run every stage and write OUT/report.md; returns what the report shows."""
    import numpy as np

    from nbcore.fileio import finite, read_csv, write_json
    from nbcore.outputs import make_folder
    from nbcore.provenance import provenance
    from neuroblimp import report

    make_folder(cfg.out)
    prog = Progress()
    with prog.stage("evolve SNN, ANN and PID"):
        runs = stage_evolve(cfg)
    best = {k: best_of(v) for k, v in runs.items()}
    with prog.stage("evolve SNN, ANN and PID with the default recipe"):
        recipe_runs = stage_evolve_recipe(cfg)
    with prog.stage("compile the best SNN (CPU f64, fixed, Lava)"):
        compiled = stage_compile(cfg, best["snn"].best_net)
    with prog.stage("fly the waypoints in the hardware-in-the-loop simulation"):
        flights = stage_fly(cfg, runs)
        recipe_flights = stage_fly(cfg, recipe_runs, "-recipe")
    best_seed = int(best["snn"].settings["seed"])
    snn_flight = next(f for f in flights["snn"] if f["seed"] == best_seed)
    table = read_csv(cfg.out / snn_flight["log"])
    errors = np.asarray(table["h_ref"] - table["altitude"], dtype=float)
    errors = np.where(np.isfinite(errors), errors, 0.0)
    with prog.stage("quantization error of the fixed-point SNN"):
        fixed = stage_fixed(cfg, compiled, errors)
    with prog.stage("Lava simulation (float and fixed)"):
        lava = stage_lava(cfg, compiled, errors)
    with prog.stage("latency per step"):
        latency = stage_latency(cfg, compiled["net"], errors)
        latency["lava_us"] = lava["lava"]["us_per_step"]
        latency["lava_fixed_us"] = lava["lava-fixed"]["us_per_step"]
    with prog.stage("instructions per step (callgrind)"):
        callgrind = stage_callgrind(cfg)
    counters = flight_counters(flights)
    hidden = compiled["net"].nodes[1].n_out
    energy_est = stage_energy(counters, hidden, latency)
    results = {
        "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(cfg).items()},
        "runs": {k: [{"seed": int(r.settings["seed"]), "fitness": r.fitness,
                      "waypoint_rmsae": r.waypoint_rmsae, "wall_s": r.wall_s,
                      "engine": r.engine} for r in v] for k, v in runs.items()},
        "flights": flights, "fixed": fixed, "lava": lava, "latency": latency,
        "callgrind": callgrind, "counters": counters, "energy": energy_est,
        "recipe": {"runs": {k: [{"seed": int(r.settings["seed"]), "fitness": r.fitness,
                                 "waypoint_rmsae": r.waypoint_rmsae, "wall_s": r.wall_s,
                                 "engine": r.engine, "source": r.source} for r in v]
                            for k, v in recipe_runs.items()},
                   "flights": recipe_flights},
        "stage_seconds": prog.times, "provenance": provenance(seeds=list(cfg.seeds)),
    }
    with prog.stage("report and figures"):
        results["summary"] = report.write(cfg.out, results, runs, compiled, errors)
    results["summary"]["total_s"] = time.perf_counter() - prog.t0
    write_json(cfg.out / "results.json", finite(results))
    print(f"[demo] wrote {cfg.out / 'report.md'} in {results['summary']['total_s']:.1f} s",
          file=sys.stderr)
    return results
