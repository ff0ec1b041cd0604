"""The control research of issue 14: which recipe makes the evolved SNN fly as well as the PID.

    .venv/bin/python bench/control_research.py baseline --seeds 0 1 2 3 4 --out R.json
    .venv/bin/python bench/control_research.py recipe NAME --kind snn --seeds 0 1 2 --out R.json
    .venv/bin/python bench/control_research.py gap NET.json ... [--fly]      (sim-to-flight)
    .venv/bin/python bench/control_research.py list                          (the recipes)

Each recipe (`RECIPES`) is one set of levers: optimizer (the paper's GA through `evolve.run`,
or `evolve.cmaes`), init (random or a `snnir.templates` template), training world ("spec":
SPEC's episode on the Rust evaluator, noise 0.1 m; "flight": `snnir.flight` on the compiled
twin `bench/flight_jit.py`), training hold and set-points, encoder edges, H, the effort weight
on the total variation of u. Every evolved controller is scored the same way (`score`):

- `spec_wp`: SPEC episode, paper waypoints (3, 2, 1, 2.5, 1.5 m, 60 s), noise 0.1 m, from 0 m;
- `flight_wp`: the flight model (`fly --sim`'s world), paper waypoints from 1.0 m, 5 seeds of
  the model's streams (mean);
- `flight_unseen`: the flight model on 10 fixed schedules of 5 waypoints in U[0.5, 3] m held 60 s
  (schedule seed 14), from 1.0 m; `spec_unseen` the same schedules in SPEC's episode (from 0 m);
  `fly_unseen` (where asked) `fly --sim` on some of them;
- `flight_rand20`: the flight model on the paper waypoints with 20 plants randomized +-20 %;
- `sd_last30`: the true-altitude sd over the last 30 s of each paper hold (flight model);
- with `--fly`, `fly_wp`: `neuroblimp fly --sim` on the paper waypoints (seed 0).

Budgets are counted in network steps (evaluations x episode steps). Timings are wall-clock on
the shared 2-core machine (load noted in the report).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

if sys.path and os.path.abspath(sys.path[0]) == os.path.dirname(os.path.abspath(__file__)):
    sys.path.pop(0)
sys.path.append(os.path.dirname(os.path.abspath(__file__)))   # flight_jit, after the packages

import numpy as np  # noqa: E402

PAPER_EDGES = (-0.4, -0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3, 0.4)
WIDE_EDGES = (-1.6, -0.8, -0.4, -0.2, 0.0, 0.2, 0.4, 0.8, 1.6)
FINE_EDGES = (-1.6, -0.8, -0.4, -0.2, -0.1, -0.05, 0.0, 0.05, 0.1, 0.2, 0.4, 0.8, 1.6)
WAYPOINTS = (3.0, 2.0, 1.0, 2.5, 1.5)
UNSEEN_SEED = 14


@dataclass(frozen=True)
class Recipe:
    optimizer: str = "cmaes"          # ga (the paper's, evolve.run) | cmaes
    init: str = "random"              # random | p | pd | pi (snnir.templates)
    world: str = "spec"               # spec | flight
    hold: float = 15.0                # training hold [s]
    setpoints: int = 10
    low: float = 0.0
    high: float = 3.0
    episodes: int = 1                 # training episodes per iteration (fresh each iteration)
    edges: tuple[float, ...] = PAPER_EDGES
    hidden: int = 5
    effort: float = 0.0               # weight of TV(u) / K in the fitness [m per V]
    budget_steps: float = 115e6       # network steps (the paper protocol's: 114.8 M)
    sigma0: float = 0.2
    lam: int | None = None
    noise: float = 0.1                # spec world's radar noise [m]
    flight_noise: float = 0.0         # flight world: extra Gaussian per reading [m]
    randomize: float = 0.0            # flight world: +-% plant randomization while training
    stagnation: int = 40
    pre: str | None = None            # a recipe trained first; its result is this one's mean
    pre_budget_steps: float | None = None   # that recipe's budget (None: its own)
    keep_start: bool = False          # the start competes in the final choice (a guard)
    kp: float = 4.0                   # template gains
    kd_gain: float = 1.0
    slow: float = 0.8
    ki: float = 0.05


RECIPES: dict[str, Recipe] = {
    "paper-ga": Recipe(optimizer="ga"),
    "cma": Recipe(),
    "cma-pd": Recipe(init="pd"),
    "cma-pd-60": Recipe(init="pd", hold=60.0, setpoints=5),
    "cma-pd-60-wide": Recipe(init="pd", hold=60.0, setpoints=5, edges=WIDE_EDGES),
    "cma-pd-60-wide-h10": Recipe(init="pd", hold=60.0, setpoints=5, edges=WIDE_EDGES, hidden=10),
    "cma-pd-60-fine-h10": Recipe(init="pd", hold=60.0, setpoints=5, edges=FINE_EDGES,
                                 hidden=10),
    "flight-ft-fine": Recipe(pre="cma-pd-60-fine-h10", world="flight", hold=30.0, setpoints=5,
                             low=0.5, high=3.0, episodes=2, edges=FINE_EDGES, hidden=10,
                             budget_steps=20e6, sigma0=0.05),
    "flight-pd-fine": Recipe(init="pd", world="flight", hold=30.0, setpoints=5, low=0.5,
                             high=3.0, episodes=2, edges=FINE_EDGES, hidden=10,
                             budget_steps=25e6, sigma0=0.1, lam=24),
    # the recommended recipe: a PD template (one fast/slow pair per edge) tuned in the flight
    # world by CMA-ES from the template
    "flight-tmpl": Recipe(init="pd", kp=2.0, kd_gain=3.0, slow=0.7, world="flight", hold=30.0,
                          setpoints=5, low=0.5, high=3.0, episodes=2, edges=FINE_EDGES,
                          hidden=24, budget_steps=20e6, sigma0=0.03, lam=24),
    "flight-tmpl-effort": Recipe(init="pd", kp=2.0, kd_gain=3.0, slow=0.7, world="flight",
                                 hold=30.0, setpoints=5, low=0.5, high=3.0, episodes=2,
                                 edges=FINE_EDGES, hidden=24, budget_steps=20e6, sigma0=0.03,
                                 lam=24, effort=0.02),
    # proposed default, NOT measured in this session: the template, a search on 60 s holds
    # with 4 episodes per iteration, and the template kept unless the search beats it
    "recommended": Recipe(init="pd", kp=2.0, kd_gain=3.0, slow=0.7, world="flight", hold=60.0,
                          setpoints=5, low=0.5, high=3.0, episodes=4, edges=FINE_EDGES,
                          hidden=24, budget_steps=40e6, sigma0=0.03, lam=24, keep_start=True),
    "tmpl-only": Recipe(init="pd", kp=2.0, kd_gain=3.0, slow=0.7, world="flight",
                        edges=FINE_EDGES, hidden=24, budget_steps=0),
    "flight-ft": Recipe(pre="cma-pd-60-wide-h10", world="flight", hold=30.0, setpoints=5,
                        low=0.5, high=3.0, episodes=2, edges=WIDE_EDGES, hidden=10,
                        budget_steps=20e6, sigma0=0.05),
    "flight-ft-effort": Recipe(pre="cma-pd-60-wide-h10", world="flight", hold=30.0,
                               setpoints=5, low=0.5, high=3.0, episodes=2, edges=WIDE_EDGES,
                               hidden=10, budget_steps=20e6, sigma0=0.05, effort=0.05),
}


# ----------------------------------------------------------------------------- scoring


def unseen_schedules() -> list[tuple[float, ...]]:
    rng = np.random.Generator(np.random.PCG64(UNSEEN_SEED))
    return [tuple(float(x) for x in np.round(rng.uniform(0.5, 3.0, 5), 3)) for _ in range(10)]


def _flight_eval(kind: str, genomes: np.ndarray, model: Any, refs: np.ndarray, seed: int,
                 **opts: Any) -> np.ndarray:
    import flight_jit

    return flight_jit.evaluate(kind, genomes, model, refs, seed, per_episode=True, **opts)


def score(kind: str, genome: np.ndarray, recipe: Recipe, *, fly: bool = False,
          fly_seeds: tuple[int, ...] = (0,),
          fly_unseen: tuple[int, ...] = ()) -> dict[str, Any]:
    from evolve.plants import resolve_plant
    from snnir.episode import waypoint_references
    from snnir.flight import FlightModel, flight_references

    opts = _net_opts(kind, recipe)
    g = np.atleast_2d(genome)
    plant = resolve_plant(None)
    out: dict[str, Any] = {}
    out["spec_wp"] = float(_rust(kind, g, plant, waypoint_references(), 0.1, 1, recipe)[0])
    sched = unseen_schedules()
    out["spec_unseen"] = spec_unseen(kind, genome, recipe)
    m = FlightModel()
    wp = flight_references(WAYPOINTS, 60.0)
    out["flight_wp"] = float(np.mean([_flight_eval(kind, g, m, wp, s, **opts)[0, 0]
                                      for s in range(5)]))
    un = np.vstack([flight_references(s, 60.0) for s in unseen_schedules()])
    out["flight_unseen"] = float(_flight_eval(kind, g, m, un, 1, **opts).mean())
    mr = m.replace(randomize_pct=20.0)
    out["flight_rand20"] = float(_flight_eval(kind, g, mr, np.repeat(wp, 20, axis=0), 2,
                                              **opts).mean())
    out["sd_last30"] = sd_last30(kind, genome, recipe)
    if fly:
        out["fly_wp"] = float(np.mean([fly_sim(kind, genome, recipe, s) for s in fly_seeds]))
    if fly_unseen:       # fly --sim on these unseen schedules (seed 0 each)
        out["fly_unseen"] = float(np.mean([fly_sim(kind, genome, recipe, 0, sched[i])
                                           for i in fly_unseen]))
        out["fly_unseen_schedules"] = list(fly_unseen)
    return out


def spec_unseen(kind: str, genome: np.ndarray, recipe: Recipe) -> float:
    """SPEC's episode (from 0 m, noise 0.1 m) on the unseen schedules, mean RMSAE."""
    from evolve.plants import resolve_plant
    from snnir.episode import waypoint_references

    g, plant = np.atleast_2d(genome), resolve_plant(None)
    return float(np.mean([_rust(kind, g, plant, waypoint_references(s), 0.1, 1 + i, recipe)[0]
                          for i, s in enumerate(unseen_schedules())]))


def sd_last30(kind: str, genome: np.ndarray, recipe: Recipe) -> float:
    import flight_jit

    from snnir.flight import FlightModel, flight_references

    out = flight_jit.run(kind, np.atleast_2d(genome), FlightModel(),
                         flight_references(WAYPOINTS, 60.0), 0, record=True,
                         **_net_opts(kind, recipe))
    h = out["h"][0, 0]
    # ticks k = 1..1500; hold i covers ticks 300 i .. 300 i + 299 (t = k dt); last 30 s
    return float(np.mean([np.std(h[300 * i + 149: 300 * i + 299]) for i in range(5)]))


def fly_sim(kind: str, genome: np.ndarray, recipe: Recipe, seed: int = 0,
            waypoints: tuple[float, ...] = WAYPOINTS, hold: float = 60.0) -> float:
    """RMSAE of `neuroblimp fly --sim` (default plant, 1.0 m start, floor 0)."""
    import contextlib
    import io
    import tempfile

    import snnir
    from blimp import metrics
    from nbcore.fileio import read_csv
    from neuroblimp.cli import main
    from snnir.genome import from_genome

    net = from_genome(kind, genome, **_net_opts(kind, recipe))
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "net.json"
        snnir.save(net, p)
        log = Path(d) / "f.csv"
        with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
            rc = main(["fly", "--sim", "--controller", str(p), "--log", str(log),
                       "--no-watchdog", "--port", "-1", "--seed", str(seed), "--waypoints",
                       ",".join(map(str, waypoints)), "--hold", str(hold)])
        if rc != 0:
            return float("inf")
        t = read_csv(log)
        return metrics.rmsae(t["h_ref"], t["h_true"])


# ----------------------------------------------------------------------------- training


def _net_opts(kind: str, r: Recipe) -> dict[str, Any]:
    if kind == "snn":
        return {"edges": r.edges, "hidden": r.hidden}
    return {}


def _rust(kind: str, g: np.ndarray, plant: Any, refs: np.ndarray, noise: float, seed: int,
          r: Recipe) -> np.ndarray:
    """The Rust evaluator on SPEC's episode, for the recipe's layout."""
    from backends.cpu import evaluate_population
    from snnir.episode import Scenario

    return evaluate_population(_layout(kind, r), g, Scenario(plant, refs, noise, seed))


def _layout(kind: str, r: Recipe) -> Any:
    from snnir.genome import layout

    if kind == "snn":
        return layout("snn", edges=r.edges, hidden=r.hidden)
    return layout(kind)


def _x0(kind: str, r: Recipe, lay: Any) -> np.ndarray:
    from evolve.cmaes import from_domain
    from snnir.genome import to_genome

    if r.init == "random" or kind != "snn":
        return np.full(lay.size, 0.5)
    from snnir.templates import template

    net = template(r.init, r.edges, r.hidden, kp=r.kp, kd_gain=r.kd_gain, slow=r.slow, ki=r.ki)
    return from_domain(to_genome(net), lay.low, lay.high)


def train(kind: str, r: Recipe, seed: int) -> dict[str, Any]:
    """Evolve one controller; returns genome, wall time, network steps, optimizer log."""
    t0 = time.perf_counter()
    if r.optimizer == "ga":
        from evolve import EvolveConfig, run

        res = run(EvolveConfig(controller=kind, seed=seed), progress="none")
        steps = 5 * 100 * 301 * 750 + 5 * 105 * 5 * 750
        return {"genome": res.genome, "wall_s": time.perf_counter() - t0, "steps": steps,
                "log": []}
    from evolve.cmaes import CMAConfig, Restarts, to_domain
    from evolve.ga import derived_seed
    from evolve.plants import resolve_plant
    from snnir.episode import training_references
    from snnir.flight import FlightModel

    lay = _layout(kind, r)
    low, high = lay.low, lay.high
    plant = resolve_plant(None)
    ep_steps = int(round(r.hold / 0.2)) * r.setpoints * r.episodes
    budget = int(r.budget_steps // ep_steps)
    sigma0 = r.sigma0 if (kind == "snn" and r.init != "random") else 0.2
    cfg = CMAConfig(sigma0=sigma0, lam=r.lam, budget=max(budget, 1), restarts="ipop",
                    stagnation=r.stagnation, tolx=1e-4, tolfun=1e-5, seed=seed)
    x0 = _x0(kind, r, lay)
    pre_steps = 0
    if r.pre is not None:
        from evolve.cmaes import from_domain

        base = replace(RECIPES[r.pre], edges=r.edges, hidden=r.hidden)
        if r.pre_budget_steps is not None:
            base = replace(base, budget_steps=r.pre_budget_steps)
        tr0 = train(kind, base, seed)
        x0, pre_steps = from_domain(tr0["genome"], low, high), tr0["steps"]
        sigma0 = r.sigma0
    model = FlightModel(noise_std=r.flight_noise, randomize_pct=r.randomize)

    def evaluate(x: np.ndarray, evals: int) -> np.ndarray:
        g = to_domain(x, low, high)
        it = evals                                       # a new episode every iteration
        s = derived_seed(seed, 1, it)
        refs = training_references(s, n_setpoints=r.setpoints, hold_s=r.hold, low=r.low,
                                   high=r.high, n_episodes=r.episodes)
        if r.world == "spec":
            f = _rust(kind, g, plant, refs, r.noise, derived_seed(s, 0), r)
            return np.where(np.isnan(f), np.inf, f)
        res = _flight_run(kind, g, model, refs, derived_seed(s, 0), r)
        return (res["rmsae"] + r.effort * res["tv"] / refs.shape[1]).mean(axis=1)

    if r.budget_steps <= 0:                       # no search: the init itself
        return {"genome": to_domain(x0, low, high), "wall_s": time.perf_counter() - t0,
                "steps": 0, "log": [], "evals": 0, "restarts": 0}
    opt = Restarts.start(cfg, x0)
    while opt.step(evaluate):
        pass
    # the final choice: the best mean of the last runs is noisy; re-score the run's mean and
    # the best-ever sample on 5 fresh episodes and keep the better
    cands = np.vstack([to_domain(opt.run.mean, low, high), to_domain(opt.best_x, low, high)]
                      + ([to_domain(x0, low, high)] if r.keep_start else []))
    s = derived_seed(seed, 5)
    refs = training_references(s, n_setpoints=r.setpoints, hold_s=r.hold, low=r.low,
                               high=r.high, n_episodes=5)
    if r.world == "spec":
        fin = _rust(kind, cands, plant, refs, r.noise, derived_seed(s, 0), r)
    else:
        res = _flight_run(kind, cands, model, refs, derived_seed(s, 0), r)
        fin = (res["rmsae"] + r.effort * res["tv"] / refs.shape[1]).mean(axis=1)
    best = int(np.argmin(fin))
    return {"genome": cands[best], "wall_s": time.perf_counter() - t0,
            "steps": pre_steps + opt.evals * ep_steps + len(cands) * 5 * refs.shape[1],
            "log": opt.log,
            "evals": opt.evals, "restarts": opt.restart, "final_fitness": float(fin[best])}


def _flight_run(kind: str, g: np.ndarray, model: Any, refs: np.ndarray, seed: int,
                r: Recipe) -> dict[str, np.ndarray]:
    import flight_jit

    return flight_jit.run(kind, g, model, refs, seed, **_net_opts(kind, r))


# ----------------------------------------------------------------------------- commands


def cmd_recipe(args: argparse.Namespace) -> dict[str, Any]:
    r = RECIPES[args.name]
    if args.set:
        r = replace(r, **{k: _parse(v) for k, v in (s.split("=", 1) for s in args.set)})
    rows = []
    for kind in args.kind:
        for seed in args.seeds:
            tr = train(kind, r, seed)
            sc = score(kind, tr["genome"], r, fly=args.fly)
            row = {"recipe": args.name, "kind": kind, "seed": seed, **sc,
                   "wall_s": tr["wall_s"], "steps": tr["steps"],
                   "restarts": tr.get("restarts"), "genome": tr["genome"].tolist()}
            print(json.dumps({k: v for k, v in row.items() if k != "genome"}), flush=True)
            rows.append(row)
            if args.out:                       # after every row: a crash loses nothing
                _write(args.out, {"recipe": args.name, "settings": asdict(r), "rows": rows})
    return {"recipe": args.name, "settings": asdict(r), "rows": rows}


def _write(path: Path, res: dict[str, Any]) -> None:
    from nbcore.fileio import write_json
    from nbcore.provenance import provenance

    write_json(path, {"provenance": provenance(), **res})


def _parse(v: str) -> Any:
    try:
        return json.loads(v)
    except json.JSONDecodeError:
        return v


def cmd_gap(args: argparse.Namespace) -> dict[str, Any]:
    """fly --sim vs the flight model for saved networks, same waypoints/hold/start/seeds."""
    import snnir
    from snnir.flight import FlightModel, flight_references, run_flight
    from snnir.genome import to_genome
    from snnir.reference import Batch

    rows = []
    scheds = [WAYPOINTS] + (unseen_schedules()[: args.unseen] if args.unseen else [])
    for path in args.nets:
        net = snnir.load(path)
        for sched in scheds:
            for seed in args.seeds:
                m = run_flight(Batch([net]), FlightModel(), flight_references(sched, 60.0),
                               seed)["rmsae"][0, 0]
                kind = net.kind
                rec = Recipe(edges=tuple(net.nodes[0].edges.tolist()),
                             hidden=net.nodes[1].n_out) if kind == "snn" else Recipe()
                f = fly_sim(kind, to_genome(net), rec, seed, sched)
                row = {"net": str(path), "schedule": list(sched), "seed": seed,
                       "model": float(m), "fly": f, "gap": float((f - m) / m)}
                print(json.dumps(row), flush=True)
                rows.append(row)
    return {"rows": rows}


def cmd_templates(args: argparse.Namespace) -> dict[str, Any]:
    """The PD template without any search, per encoder and H: the best of a gain grid on the
    flight model's paper waypoints (seed 0), then scored like the recipes."""
    import itertools

    import flight_jit

    from snnir.flight import FlightModel, flight_references
    from snnir.genome import to_genome
    from snnir.templates import template

    wp = flight_references(WAYPOINTS, 60.0)
    grid = list(itertools.product((0.8, 1.0, 1.5, 2.0, 3.0), (0.6, 0.7, 0.78, 0.85),
                                  (1.0, 2.0, 3.0, 4.0)))
    rows = []
    for name, edges in (("paper", PAPER_EDGES), ("wide", WIDE_EDGES), ("fine", FINE_EDGES)):
        for h in args.hidden:
            gs = np.array([to_genome(template("pd", edges, h, kp=kp, kd_gain=g, slow=lam))
                           for kp, lam, g in grid])
            f = flight_jit.evaluate("snn", gs, FlightModel(), wp, 0, edges=edges, hidden=h)
            i = int(np.argmin(f))
            kp, lam, g = grid[i]
            r = Recipe(edges=edges, hidden=h)
            row = {"recipe": f"template-{name}-h{h}", "kind": "snn", "seed": 0, "kp": kp,
                   "slow": lam, "kd_gain": g, **score("snn", gs[i], r, fly=args.fly),
                   "genome": gs[i].tolist()}
            print(json.dumps({k: v for k, v in row.items() if k != "genome"}), flush=True)
            rows.append(row)
    return {"recipe": "templates", "rows": rows}


METRICS = ("spec_wp", "flight_wp", "flight_unseen", "flight_rand20", "sd_last30", "fly_wp",
           "wall_s", "steps")


def cmd_table(args: argparse.Namespace) -> dict[str, Any]:
    """Mean +- sd (sample) per recipe and kind of result files, as a markdown table."""
    rows: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for path in args.files:
        for row in json.loads(Path(path).read_text())["rows"]:
            rows.setdefault((row["recipe"], row["kind"]), []).append(row)
    cols = [m for m in METRICS if any(m in r for v in rows.values() for r in v)]
    print("| recipe | kind | seeds | " + " | ".join(cols) + " |")
    print("|---" * (len(cols) + 3) + "|")
    out = {}
    for (name, kind), rs in rows.items():
        cells = []
        for m in cols:
            v = np.array([r[m] for r in rs if m in r and r[m] is not None], dtype=float)
            if not v.size:
                cells.append("")
            elif m == "steps":
                cells.append(f"{v.mean() / 1e6:.0f} M")
            elif m == "wall_s":
                cells.append(f"{v.mean():.0f}")
            else:
                sd = v.std(ddof=1) if v.size > 1 else 0.0
                cells.append(f"{v.mean():.3f} +- {sd:.3f}")
            out[f"{name}/{kind}/{m}"] = v.tolist()
        print(f"| {name} | {kind} | {len(rs)} | " + " | ".join(cells) + " |")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("recipe", help="train and score one recipe")
    p.add_argument("name", choices=sorted(RECIPES))
    p.add_argument("--kind", nargs="+", default=["snn"])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--set", nargs="*", help="override recipe fields: hold=60 hidden=10 ...")
    p.add_argument("--fly", action="store_true", help="also fly --sim (seed 0)")
    p.add_argument("--out", type=Path)
    g = sub.add_parser("gap", help="fly --sim vs the flight model")
    g.add_argument("nets", nargs="+")
    g.add_argument("--seeds", type=int, nargs="+", default=[0])
    g.add_argument("--unseen", type=int, default=0, help="also N unseen schedules")
    g.add_argument("--out", type=Path)
    sub.add_parser("list", help="the recipes")
    tp = sub.add_parser("templates", help="the PD template alone, per encoder and H")
    tp.add_argument("--hidden", type=int, nargs="+", default=[5, 10, 24])
    tp.add_argument("--fly", action="store_true")
    tp.add_argument("--out", type=Path)
    t = sub.add_parser("table", help="mean +- sd of result files (markdown)")
    t.add_argument("files", nargs="+")
    args = ap.parse_args(argv)
    if args.cmd == "list":
        for k, v in RECIPES.items():
            print(k, json.dumps(asdict(v)))
        return 0
    if args.cmd == "table":
        cmd_table(args)
        return 0
    res = (cmd_recipe(args) if args.cmd == "recipe" else cmd_templates(args)
           if args.cmd == "templates" else cmd_gap(args))
    if args.out:
        _write(args.out, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
