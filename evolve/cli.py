"""Commands of the `evolve` package: `neuroblimp evolve`."""

from __future__ import annotations

import argparse
from typing import Any

#: option dest -> EvolveConfig field (options left out keep the default, or on --resume the
#: checkpoint's value; options given on --resume must equal the checkpoint's)
_FIELDS = {
    "controller": "controller", "plant": "plant", "populations": "populations",
    "population": "population", "generations": "generations", "tournament": "tournament",
    "noise": "noise", "seed": "seed", "engine": "engine",
    "checkpoint_every": "checkpoint_every", "randomize_plant": "randomize_plant",
    "sensor_delay": "sensor_delay", "dropout": "dropout", "robustness": "robustness",
    "p_individual": "p_individual", "p_gene": "p_gene", "hof_size": "hof_size",
    "final_episodes": "final_episodes", "optimizer": "optimizer", "init": "init",
    "sigma0": "sigma0", "train_hold": "hold_s", "setpoints": "n_setpoints",
    "setpoint_range": "setpoint_range", "edges": "edges", "hidden": "hidden",
    "effort": "effort", "world": "world", "train_episodes": "train_episodes",
    "template": "template", "space": "space",
}

#: options of the GA only (refused under --optimizer cmaes)
_GA_ONLY = ("tournament", "p_individual", "p_gene", "hof_size")

PRESET_HELP = (
    "presets: 'recipe' (the default) is the recipe that flies best (BENCHMARKS.md, issue 14): "
    "a PID template SNN (--init template --template pid: fast-minus-slow trace pairs for P and "
    "D and 6 integrator neurons on the dense encoder, --edges dense, --hidden 50) whose four "
    "gains CMA-ES tunes (--optimizer cmaes --space gains, lambda 16, 40 iterations, sigma0 "
    "0.2) in the flight world (--world flight: fly --sim's radar frames, filter, actuator and "
    "supervisor) on 4 fresh episodes per iteration of 5 set-points in [0.5, 3] m held 60 s, "
    "then a guarded final choice: the search's mean, best sample and its start re-scored on 8 "
    "held-out flight episodes, the lowest kept; for ann and pid CMA-ES over the genome from a "
    "random start (lambda 24, 60 iterations, sigma0 0.2). 'paper' is the paper's protocol "
    "(GA, 5 x 100, 300 generations, 15 s holds in SPEC's episode) and EvolveConfig()'s "
    "defaults. A flag given overrides its part of the preset.")


def register(sub: argparse._SubParsersAction) -> None:
    """Add this package's commands to the `neuroblimp` parser."""
    p = sub.add_parser(
        "evolve", help="evolve an SNN, ANN or PID controller (default: the flight recipe; "
        "--preset paper: the paper's protocol)",
        description="Evolve a controller and write RUN_DIR (FORMATS.md). The paper's GA: "
        "mutation-only evolution with DEAP (tournament selection, uniform mutation in the "
        "search domains of snnir.genome, a hall of fame, independent populations, a new "
        "training episode every generation, then re-evaluation of the halls of fame and final "
        "populations on more episodes). Or CMA-ES (evolve.cmaes, IPOP restarts) on the same "
        "evaluator. " + PRESET_HELP,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        argument_default=argparse.SUPPRESS)
    p.add_argument("--preset", choices=("recipe", "paper"), help="the settings to start from "
                   "(default recipe; see above)")
    p.add_argument("--controller", choices=("snn", "ann", "pid"), help="what to evolve "
                   "(default snn)")
    p.add_argument("--optimizer", choices=("ga", "cmaes"), help="the paper's GA, or CMA-ES: "
                   "--population is then lambda of the first run, --generations the budget in "
                   "iterations of it (paper: ga; recipe: cmaes)")
    p.add_argument("--init", metavar="random|template|FILE", help="where the search starts: "
                   "random, the --template SNN (snn only), or a network file of the run's layout "
                   "(GA: it and N-1 mutants; CMA-ES: the mean) (paper: random; recipe: "
                   "template for snn)")
    p.add_argument("--template", choices=("p", "pd", "pi", "pid"), help="the control law "
                   "--init template builds (snnir.templates) (pd; recipe: pid)")
    p.add_argument("--space", choices=("genome", "gains"), help="what CMA-ES searches: every "
                   "gene, or the template's gains (kp, lead gain, slow decay, ki) (genome; "
                   "recipe: gains for snn)")
    p.add_argument("--sigma0", type=float, metavar="S", help="CMA-ES initial step as a share "
                   "of each searched value's box (0.2)")
    p.add_argument("--world", choices=("spec", "flight"), help="training world: SPEC's "
                   "episode, or the flight model of fly --sim (SPEC section 5b) (paper: spec; "
                   "recipe: flight)")
    p.add_argument("--train-hold", type=float, metavar="S", help="seconds each training "
                   "set-point is held (paper 15, recipe 60)")
    p.add_argument("--setpoints", type=int, metavar="N", help="set-points per training "
                   "episode (paper 10, recipe 5)")
    p.add_argument("--setpoint-range", type=float, nargs=2, metavar=("LOW", "HIGH"),
                   help="training set-points uniform in [LOW, HIGH] m (paper 0 3, recipe 0.5 3)")
    p.add_argument("--train-episodes", type=int, metavar="R", help="fresh training episodes "
                   "per generation (paper 1, recipe 4)")
    p.add_argument("--edges", metavar="paper|wide|fine|dense|LIST", help="SNN encoder edges "
                   "in m: a name or comma-separated increasing numbers (paper: paper; recipe: "
                   "dense)")
    p.add_argument("--hidden", metavar="H", help="hidden neurons (snn: H; ann: widths "
                   "W,W,...) (paper: 5 / 3,2; recipe: 50 for snn)")
    p.add_argument("--effort", type=float, metavar="W", help="fitness = RMSAE + W x mean "
                   "|u_k - u_(k-1)| [V] (0; the RMSAE is reported alone as well)")
    p.add_argument("--plant", metavar="PLANT.json", help="plant model (default: blimp.model's)")
    p.add_argument("--populations", type=int, metavar="P", help="independent populations (5)")
    p.add_argument("--population", type=int, metavar="N", help="individuals each (100)")
    p.add_argument("--generations", type=int, metavar="G", help="generations (300)")
    p.add_argument("--tournament", type=int, metavar="M", help="tournament size (4)")
    p.add_argument("--noise", type=float, metavar="STD", help="radar noise std in m (0.1)")
    p.add_argument("--seed", type=int, help="run seed (0)")
    p.add_argument("--seeds", metavar="S,S,...", help="a seed sweep: one run folder "
                   "RUN_DIR/seed-S per seed, summary in RUN_DIR/sweep.json")
    p.add_argument("--engine", help="evaluator: auto (rust if built, else numpy), rust, "
                   "rust-f32, numpy, torch")
    p.add_argument("--precision", choices=("f64", "f32"), help="the Rust evaluator's "
                   "controllers in float64 (the default: equal to numpy to 1e-9) or float32 "
                   "(--engine rust-f32: twice the lanes, for search; SPEC's episodes only; the "
                   "waypoint RMSAE of the result is scored in f64)")
    p.add_argument("--checkpoint-every", type=int, metavar="K", help="checkpoint every K "
                   "generations, 0 for none (25)")
    p.add_argument("--resume", nargs="?", const="", metavar="RUN_DIR",
                   help="continue the checkpoint of RUN_DIR (given here or with -o)")
    p.add_argument("--dask", metavar="ADDRESS", help="spread populations over a "
                   "dask.distributed scheduler, or 'local' for a LocalCluster")
    p.add_argument("--randomize-plant", type=float, metavar="PCT", help="beyond the paper: "
                   "perturb the plant's gain, time constants and zero by +-PCT %% each "
                   "generation (0)")
    p.add_argument("--sensor-delay", type=int, metavar="STEPS", help="beyond the paper: radar "
                   "delay in control steps during training (0; numpy engine)")
    p.add_argument("--dropout", type=float, metavar="P", help="beyond the paper: probability "
                   "that a radar reading is lost and the last one held (0; numpy engine)")
    p.add_argument("--robustness", type=int, metavar="N", help="report the best's RMSAE on N "
                   "randomized plants in RUN_DIR/robustness.json (0: no)")
    p.add_argument("--p-individual", type=float, metavar="P", help="mutation probability of "
                   "an individual (0.4)")
    p.add_argument("--p-gene", type=float, metavar="P", help="mutation probability of a gene "
                   "(0.6)")
    p.add_argument("--hof-size", type=int, metavar="K", help="hall of fame size (5)")
    p.add_argument("--final-episodes", type=int, metavar="R", help="re-evaluation episodes "
                   "(5)")
    p.add_argument("--progress", choices=("auto", "bar", "plain", "none"),
                   help="progress display (auto: tqdm on a terminal, else plain)")
    p.add_argument("--progress-every", type=int, default=10, metavar="N",
                   help="plain progress: a line every N generations (10), the first and last")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("-o", "--out", metavar="RUN_DIR", help="run folder (required)")
    p.add_argument("--force", action="store_true", help="start afresh in an existing run "
                   "folder: its checkpoint and results are replaced (nothing else in it)")
    p.set_defaults(func=_cmd_evolve)


def _seeds(text: str) -> list[int]:
    from nbcore.errors import UserError

    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise UserError(f"--seeds must be integers separated by commas, got {text!r}") from None
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise UserError(f"--seeds must be distinct non-negative integers, got {text!r}")
    return seeds


def _keep_if_resumable(out: Any, seeds: list[int] | None, seeds_text: str | None) -> None:
    """A run that failed after a checkpoint keeps its folder, and the error line says how to
    continue it; without a checkpoint its partial outputs are removed (nbcore.boundary)."""
    from evolve import checkpoint
    from nbcore.outputs import keep

    dirs = [out] if seeds is None else [out / f"seed-{s}" for s in seeds]
    if any(checkpoint.exists(d) for d in dirs):
        extra = f" --seeds {seeds_text}" if seeds is not None else ""
        keep(out, f"the run folder is left resumable: neuroblimp evolve --resume -o {out}"
                  f"{extra}")


def _hidden(text: str, controller: str | None) -> Any:
    from nbcore.errors import UserError

    try:
        sizes = tuple(int(s) for s in str(text).split(",") if s.strip())
    except ValueError:
        raise UserError(f"--hidden must be integers separated by commas, got {text!r}") from None
    if not sizes or min(sizes) < 1:
        raise UserError(f"--hidden needs sizes >= 1, got {text!r}")
    if controller == "pid":
        raise UserError("a pid has no hidden layer (--hidden is for snn and ann)")
    return sizes[0] if len(sizes) == 1 and controller in (None, "snn") else sizes


def _check_optimizer(config: Any, given: dict[str, Any], opts: dict[str, Any]) -> None:
    """Options that do not apply to the run's optimizer, refused in one line."""
    from nbcore.errors import UserError

    if config.optimizer != "cmaes":
        return
    bad = [d for d in _GA_ONLY if d in given]
    if bad:
        raise UserError(f"{', '.join('--' + b.replace('_', '-') for b in bad)}: GA-only "
                        "option(s), not for --optimizer cmaes")
    if config.populations != 1:
        raise UserError("--optimizer cmaes runs one search per seed: --populations must be 1 "
                        "(use --seeds for independent runs)")
    if "dask" in opts:
        raise UserError("--dask spreads GA populations; --optimizer cmaes runs in this process")


def _cmd_evolve(args: argparse.Namespace) -> int:
    from pathlib import Path

    from evolve import checkpoint
    from evolve.config import EvolveConfig, preset_config
    from evolve.runner import RUN_ENTRIES, run, sweep
    from nbcore.errors import UserError

    opts = vars(args)
    given = {field: opts[dest] for dest, field in _FIELDS.items() if dest in opts}
    if "hidden" in given:
        given["hidden"] = _hidden(given["hidden"], given.get("controller"))
    if opts.get("precision") == "f32":
        engine = given.get("engine", "auto")
        if engine not in ("auto", "rust", "rust-f32"):
            raise UserError(f"--precision f32 is the Rust evaluator's (rust-f32), not "
                            f"--engine {engine}")
        given["engine"] = "rust-f32"
    elif opts.get("precision") == "f64" and given.get("engine") == "rust-f32":
        raise UserError("--precision f64 contradicts --engine rust-f32")
    seeds = _seeds(opts["seeds"]) if "seeds" in opts else None
    if seeds is not None and "seed" in given:
        raise UserError("give --seed or --seeds, not both")
    resume = "resume" in opts
    out_arg = opts.get("out") or (opts["resume"] if resume else None)
    if not out_arg:
        raise UserError("the run folder is required: -o RUN_DIR")
    if resume and opts["resume"] and opts.get("out") and opts["resume"] != opts["out"]:
        raise UserError("--resume and -o name different run folders")
    out = Path(out_arg)
    if opts.get("force") and resume:
        raise UserError("give --resume or --force, not both")
    if not resume:
        from nbcore.outputs import claim_run_folder

        claim_run_folder(out, force=bool(opts.get("force")), entries=RUN_ENTRIES,
                         inputs=[given.get("plant")], hint=" (or --resume to continue it)")
    if resume:
        ck_dir = out / f"seed-{seeds[0]}" if seeds else out
        saved = checkpoint.load_settings(ck_dir)
        if "preset" in opts and opts["preset"] != saved["preset"]:
            raise UserError(f"--preset {opts['preset']}: the checkpoint is of preset "
                            f"{saved['preset']}", where=str(ck_dir))
        execution = {k: given[k] for k in ("checkpoint_every", "robustness") if k in given}
        base = EvolveConfig.from_settings(saved, **execution)
        config = base.replace(**{k: v for k, v in given.items() if k not in execution})
    else:
        controller = given.pop("controller", "snn")
        config = preset_config(opts.get("preset", "recipe"), controller, **given)
    _check_optimizer(config, given, opts)
    if config.engine == "rust-f32" and config.world != "spec":
        raise UserError("--precision f32 is for SPEC's episodes (--world spec); the flight "
                        "world runs in f64")
    progress = opts.get("progress", "auto")
    every = opts.get("progress_every", 10)
    if every < 1:
        raise UserError(f"--progress-every must be >= 1, got {every}")
    dask = opts.get("dask")
    try:
        if seeds is None:
            results = [run(config, out, resume=resume, dask=dask, progress=progress,
                           progress_every=every)]
        else:
            results = sweep(config, seeds, out, resume=resume, dask=dask, progress=progress,
                            progress_every=every)
    except BaseException:
        _keep_if_resumable(out, seeds, opts.get("seeds"))
        raise
    summary: dict[str, Any] = {
        "out": str(out),
        "runs": [{"seed": r.settings["seed"], "fitness": r.fitness,
                  "waypoint_rmsae": r.waypoint_rmsae, "population": r.population,
                  "engine": r.engine, "wall_s": r.wall_s,
                  "robustness_mean": (r.robustness or {}).get("mean")} for r in results],
    }
    if opts.get("json"):
        from nbcore.console import print_json

        print_json(summary)
    else:
        for r in summary["runs"]:
            print(f"seed {r['seed']}: final fitness {r['fitness']:.4f} m (the best "
                  f"{config.controller}'s mean RMSAE over {config.final_episodes} new "
                  f"episodes, not its training score), {r['waypoint_rmsae']:.4f} m on the "
                  f"paper's waypoints ({r['engine']}, {r['wall_s']:.1f} s) -> {out}")
    return 0
