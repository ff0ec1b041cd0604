"""The ablation of issue 14: the paper's GA, each lever, the default recipe, and SNN / ANN / PID
under the same recipe, scored the same way (`bench/control_research.py`'s `score`).

    .venv/bin/python bench/control.py --seeds 0 1 2 3 4 --out bench/results/control.json
    .venv/bin/python bench/control.py --table bench/results/control.json   (markdown)

Every row is one `evolve.run` of an `EvolveConfig` (`ROWS`: the paper preset, then levers
from `evolve.config.RECIPE`), so it is what `neuroblimp evolve` does with those flags, on the
engine `neuroblimp evolve` takes (`--engine auto`: the Rust evaluator, its flight model
included). `--engine flight-jit` trains flight scenarios on the compiled numba twin of
`snnir.flight` (`bench/flight_jit.py`, equal to the numpy model to 1e-9) instead, as the rows
of 0.2's first table did.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

if sys.path and os.path.abspath(sys.path[0]) == os.path.dirname(os.path.abspath(__file__)):
    sys.path.pop(0)
sys.path.append(os.path.dirname(os.path.abspath(__file__)))   # flight_jit, control_research

import numpy as np  # noqa: E402

JIT = "flight-jit"
ENGINE = "auto"


def jit_evaluate(layout: Any, genomes: Any, scenario: Any) -> np.ndarray:
    """The engine "flight-jit": flight scenarios on the numba twin, SPEC's on Rust."""
    if scenario.flight is None:
        from backends.cpu import evaluate_population

        return evaluate_population(layout, genomes, scenario)
    import flight_jit

    opts: dict[str, Any] = {}
    if layout.kind == "snn":
        opts = {"edges": layout.edges, "hidden": layout.hidden[0]}
    elif layout.kind == "ann":
        opts = {"hidden": layout.hidden}
    return flight_jit.evaluate(layout.kind, genomes, scenario.flight, scenario.references,
                               scenario.seed, effort=scenario.effort, **opts)


def register() -> None:
    from evolve.engines import register_engine

    register_engine(JIT, jit_evaluate, ("flight", "effort"))


def _paper(**kw: Any) -> dict[str, Any]:
    return {"preset": "paper", **kw}


def _recipe(**kw: Any) -> dict[str, Any]:
    return {"preset": "recipe", **kw}


#: The rows: (name, what changes, controller, preset and flags). The levers in the issue's
#: order: optimizer, init, schedule, encoder, flight world (= the recipe).
_CMA = dict(optimizer="cmaes", populations=1, population=24, generations=200, sigma0=0.2)
_SCHED = dict(hold_s=60.0, n_setpoints=5, setpoint_range=(0.5, 3.0), train_episodes=4,
              final_episodes=8)
ROWS: list[tuple[str, str, str, dict[str, Any]]] = [
    ("recipe", "the default recipe: + the PID template (6 integrator neurons) on the dense "
     "encoder, H 50 (CMA-ES over its gains in the flight world, guarded)", "snn", _recipe()),
    ("recipe", "PID under the same recipe (CMA-ES over its gains, random start)", "pid",
     _recipe()),
    ("recipe", "ANN under the same recipe (CMA-ES over the genome, random start)", "ann",
     _recipe()),
    ("paper", "the paper's GA (--preset paper)", "snn", _paper()),
    ("+cmaes", "CMA-ES (IPOP, lambda 24, 200 iterations) from a random start, SPEC episode",
     "snn", _paper(**_CMA)),
    ("+template", "+ the PD template start (paper edges, H 5), sigma0 0.03", "snn",
     _paper(**{**_CMA, "init": "template", "sigma0": 0.03})),
    ("+schedule", "+ 60 s holds, 5 set-points in [0.5, 3] m, 4 episodes per iteration", "snn",
     _paper(**{**_CMA, "init": "template", "sigma0": 0.03, **_SCHED, "generations": 60})),
    ("+encoder", "+ fine edges, H 24", "snn",
     _paper(**{**_CMA, "init": "template", "sigma0": 0.03, **_SCHED, "generations": 60,
               "edges": "fine", "hidden": 24})),
    ("+flight", "+ the flight world (0.2's first recipe: genome search from the PD template, "
     "guarded)", "snn", _recipe(template="pd", space="genome", edges="fine", hidden=24,
                                population=24, generations=60, sigma0=0.03)),
    ("+gains", "+ the search over the PD template's gains instead of its genome", "snn",
     _recipe(template="pd", edges="fine", hidden=24)),
    ("template", "the recipe's start alone (no search: --generations 0)", "snn",
     _recipe(generations=0)),
]

#: rows flown by `fly --sim` on unseen schedules too (seed s: schedules s and s + 5)
FLY_UNSEEN = {("recipe", "snn"), ("recipe", "pid")}


def config_of(controller: str, spec: dict[str, Any], seed: int, engine: str = ENGINE) -> Any:
    from evolve.config import preset_config

    kw = {k: v for k, v in spec.items() if k != "preset"}
    return preset_config(spec["preset"], controller, seed=seed, engine=engine,
                         checkpoint_every=0, **kw)


def steps_of(res: Any, cfg: Any) -> int:
    """Network steps the run cost: training evaluations x episode steps, plus the final."""
    ep = int(round(cfg.hold_s / 0.2)) * cfg.n_setpoints
    train = sum(int(r["nevals"]) for r in res.logbook) * ep * cfg.train_episodes
    final = sum(f.genomes.shape[0] for f in res.finals) * ep * cfg.final_episodes
    return train + final


def one_row(name: str, what: str, controller: str, spec: dict[str, Any], seed: int,
            fly: bool, engine: str = ENGINE) -> list[dict[str, Any]]:
    """The row's run and its scores; the recipe's SNN row also scores the search's own
    result without the guard (the last run's mean) as the row `recipe-unguarded`."""
    import control_research as cr

    from evolve import run

    cfg = config_of(controller, spec, seed, engine)
    t0 = time.perf_counter()
    res = run(cfg, progress="none")
    wall = time.perf_counter() - t0
    recipe = cr.Recipe()
    if controller == "snn":
        recipe = cr.Recipe(edges=tuple(cfg.edges or cr.PAPER_EDGES), hidden=int(cfg.hidden or 5))
    base = {"kind": controller, "seed": seed, "wall_s": wall, "steps": steps_of(res, cfg),
            "settings": res.settings, "engine": res.engine}
    unseen = (seed % 5, seed % 5 + 5) if fly and (name, controller) in FLY_UNSEEN else ()
    out = [{"recipe": name, "what": what, **base, **cr.score(controller, res.genome, recipe,
                                                           fly=fly, fly_unseen=unseen),
            "source": res.source, "genome": res.genome.tolist(),
            "template": res.best_net.meta.get("template")}]
    fin = res.finals[0]
    if name == "recipe" and controller == "snn" and fin.labels:
        g = fin.genomes[fin.labels.index("mean")]
        out.append({"recipe": "recipe-unguarded", "what": "the recipe's search result "
                    "without the guard (the last run's mean)", **base,
                    **cr.score(controller, g, recipe, fly=fly), "source": "mean",
                    "genome": g.tolist()})
    return out


def reused(files: list[Path], seeds: list[int], names: list[str] | None,
           done: set[tuple[str, str, int]]) -> list[dict[str, Any]]:
    """Rows of earlier runs that this script would run identically: the SPEC world (its
    evaluator is Rust under "flight-jit" too), every setting but the engine's name equal;
    the columns added since are scored from the stored genome."""
    import control_research as cr

    out = []
    for f in files:
        for r in json.loads(f.read_text())["rows"]:
            key = (r["recipe"], r["kind"], r["seed"])
            spec = next((sp for n, _, k, sp in ROWS if (n, k) == key[:2]), None)
            if spec is None or key in done or r["seed"] not in seeds or \
                    (names and r["recipe"] not in names):
                continue
            cfg = config_of(r["kind"], spec, r["seed"])
            want = {k: v for k, v in cfg.settings().items() if k != "engine"}
            have = {k: v for k, v in r["settings"].items() if k != "engine"}
            from evolve.config import upgrade_settings

            if cfg.world != "spec" or want != upgrade_settings(have):
                continue
            row = dict(r, reused_from=str(f))
            if "spec_unseen" not in row:
                recipe = cr.Recipe()
                if r["kind"] == "snn":
                    recipe = cr.Recipe(edges=tuple(cfg.edges or cr.PAPER_EDGES),
                                       hidden=int(cfg.hidden or 5))
                row["spec_unseen"] = cr.spec_unseen(r["kind"], np.asarray(r["genome"]),
                                                    recipe)
            out.append(row)
            done.add(key)
    return out


def table(rows: list[dict[str, Any]]) -> str:
    """Mean +- sd (sample) per row of the ablation, markdown."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["recipe"], r["kind"]), []).append(r)
    cols = ("spec_wp", "spec_unseen", "flight_wp", "flight_unseen", "flight_rand20",
            "sd_last30", "fly_wp", "fly_unseen")
    out = ["| row | controller | what | seeds | " + " | ".join(cols)
           + " | network steps | wall s | kept |", "|---" * (len(cols) + 7) + "|"]
    for (name, kind), rs in groups.items():
        cells = []
        for c in cols:
            v = np.array([r[c] for r in rs if r.get(c) is not None], dtype=float)
            sd = v.std(ddof=1) if v.size > 1 else 0.0
            cells.append(f"{v.mean():.3f} +- {sd:.3f}" if v.size else "")
        kept = ", ".join(sorted({str(r.get("source")) for r in rs}))
        steps = np.mean([r["steps"] for r in rs]) / 1e6
        out.append(f"| `{name}` | {kind} | {rs[0]['what']} | {len(rs)} | " + " | ".join(cells)
                   + f" | {steps:.1f} M | {np.mean([r['wall_s'] for r in rs]):.0f} | {kept} |")
    return "\n".join(out)


def write_examples(rows: list[dict[str, Any]], folder: Path, seed: int = 0) -> list[Path]:
    """`examples/KIND-recipe.json`: the default recipe's result for `seed`, per controller
    (the network `neuroblimp evolve --controller KIND --seed SEED` writes as best.json)."""
    import snnir
    from evolve.config import EvolveConfig
    from nbcore.provenance import provenance
    from snnir.genome import from_genome

    out = []
    for r in rows:
        if r["recipe"] != "recipe" or r["seed"] != seed:
            continue
        cfg = EvolveConfig.from_settings(r["settings"])
        meta = {"name": f"{r['kind']}-recipe", "preset": "recipe", "seed": seed,
                "source": r["source"], "made_by": f"neuroblimp evolve --controller {r['kind']} "
                f"--seed {seed} (bench/control.py, engine {r.get('engine', JIT)})",
                "flight_wp_rmsae": r["flight_wp"], "fly_wp_rmsae": r.get("fly_wp")}
        if r.get("template"):
            meta["template"] = r["template"]
        net = from_genome(r["kind"], np.asarray(r["genome"]), edges=cfg.edges,
                          hidden=cfg.hidden if r["kind"] != "pid" else None, meta=meta)
        path = folder / f"{r['kind']}-recipe.json"
        snnir.save(net, path, provenance=provenance(seed=seed))
        out.append(path)
    return out


def _save(path: Path | None, rows: list[dict[str, Any]]) -> None:
    if path:
        from nbcore.fileio import write_json
        from nbcore.provenance import provenance

        write_json(path, {"provenance": provenance(), "load": os.getloadavg(), "rows": rows})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--rows", nargs="*", help="only these row names (default: all)")
    ap.add_argument("--no-fly", action="store_true", help="skip fly --sim (fly_wp, fly_unseen)")
    ap.add_argument("--engine", default=ENGINE, help=f"training engine ({ENGINE}; {JIT}: the "
                    "numba twin of the flight model)")
    ap.add_argument("--out", type=Path, help="results JSON (rewritten after every row)")
    ap.add_argument("--reuse", nargs="*", type=Path, metavar="FILE", help="take over the SPEC-"
                    "world rows of earlier result files whose settings equal this script's "
                    "(those runs train on Rust under either engine), adding missing columns")
    ap.add_argument("--table", nargs="*", type=Path, help="print the table of result files")
    ap.add_argument("--examples", type=Path, metavar="DIR", help="with --table: write "
                    "DIR/KIND-recipe.json from the recipe rows of seed 0")
    args = ap.parse_args(argv)
    if args.table:
        rows = [r for p in args.table for r in json.loads(p.read_text())["rows"]]
        print(table(rows))
        if args.examples:
            for path in write_examples(rows, args.examples):
                print(f"wrote {path}", file=sys.stderr)
        return 0
    register()
    rows: list[dict[str, Any]] = []
    if args.out and args.out.exists():            # continue: skip the rows already there
        rows = json.loads(args.out.read_text())["rows"]
    if args.reuse:
        rows += reused(args.reuse, args.seeds, args.rows,
                       {(r["recipe"], r["kind"], r["seed"]) for r in rows})
    done = {(r["recipe"], r["kind"], r["seed"]) for r in rows}
    for seed in args.seeds:
        for name, what, kind, spec in ROWS:
            if (args.rows and name not in args.rows) or (name, kind, seed) in done:
                continue
            for row in one_row(name, what, kind, spec, seed, not args.no_fly, args.engine):
                print(json.dumps({k: v for k, v in row.items()
                                  if k not in ("genome", "settings")}), flush=True)
                rows.append(row)
            _save(args.out, rows)
    _save(args.out, rows)
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
