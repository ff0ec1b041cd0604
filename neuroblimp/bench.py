"""`neuroblimp bench FAMILY`: run one benchmark family, write FAMILY.json and FAMILY.md.

Each family is a script in `bench/` (kept there so that it runs from a plain checkout too);
this command runs it with a JSON output file, then renders that JSON as a Markdown table.
`energy` is computed here: the example controllers fly the evaluation waypoints (SPEC episode
on the CPU kernel) and their op counters are priced with the cited energies (docs/REFERENCES.md).
Timings are ratios against baselines measured in the same run; BENCHMARKS.md records them
with the command.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

from nbcore.errors import UserError

ROOT = Path(__file__).resolve().parent.parent

#: family -> (script in bench/, how it takes its JSON output: `--json PATH`, `--out PATH`,
#: or `--json` printing to stdout)
FAMILIES: dict[str, tuple[str, str]] = {
    "kernel": ("kernel.py", "path"),
    "evolve": ("evolve.py", "path"),
    "radar": ("radar.py", "path"),
    "lava": ("lava.py", "path"),
    "c": ("c_kernel.py", "stdout"),
    "torch": ("torch_backend.py", "path"),
    "soak": ("soak.py", "out"),
    "energy": ("", "builtin"),
}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark family (JSON + Markdown table)",
                       description="Run one benchmark family and write OUT/FAMILY.json and "
                       "OUT/FAMILY.md.")
    p.add_argument("family", choices=sorted(FAMILIES))
    p.add_argument("-o", "--out", default="out/bench", help="output folder (out/bench)")
    p.add_argument("--force", action="store_true",
                   help="replace existing FAMILY.json and FAMILY.md (an input is never "
                   "overwritten)")
    p.add_argument("--json", action="store_true", help="also print the results as JSON")
    p.add_argument("--args", default="", metavar="'ARGS'",
                   help="arguments for the family's script, quoted (e.g. --args '--frames 100')")
    p.set_defaults(func=cmd_bench)


def cmd_bench(args: argparse.Namespace) -> int:
    from nbcore.fileio import write_json, write_text
    from nbcore.outputs import claim_folder, make_folder

    out = claim_folder(args.out, [f"{args.family}.json", f"{args.family}.md"],
                       force=args.force)
    make_folder(out)
    script, mode = FAMILIES[args.family]
    import shlex

    extra = shlex.split(args.args)
    if mode == "builtin":
        result = energy_bench()
    else:
        path = ROOT / "bench" / script
        if not path.exists():
            raise UserError(f"bench/{script} is not in this checkout (benchmarks need the "
                            "source tree)")
        json_path = out / f"{args.family}.json"
        cmd = [sys.executable, str(path), *extra]
        cmd += {"path": ["--json", str(json_path)], "out": ["--out", str(json_path)],
                "stdout": ["--json"]}[mode]
        r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        if r.returncode != 0:
            tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or ["(no output)"]
            raise UserError(f"bench/{script} failed (exit {r.returncode}): {tail[0]}")
        sys.stderr.write(r.stderr[-4000:] if mode == "stdout" else "")
        text = r.stdout if mode == "stdout" else json_path.read_text()
        result = json.loads(text)
    write_json(out / f"{args.family}.json", result)
    write_text(out / f"{args.family}.md", markdown(args.family, result))
    if args.json:
        from nbcore.console import print_json

        print_json(result)
    else:
        print(f"wrote {out / (args.family + '.json')} and {out / (args.family + '.md')}")
    return 0


def flatten(obj: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """Leaf values of nested JSON as (dotted.path, value)."""
    if isinstance(obj, dict):
        rows: list[tuple[str, Any]] = []
        for k, v in obj.items():
            rows += flatten(v, f"{prefix}.{k}" if prefix else str(k))
        return rows
    if isinstance(obj, list) and obj and all(isinstance(v, dict) for v in obj):
        rows = []
        for i, v in enumerate(obj):
            rows += flatten(v, f"{prefix}[{i}]")
        return rows
    return [(prefix, obj)]


def markdown(family: str, result: Any) -> str:
    lines = [f"# Benchmark: {family}\n", "| figure | value |", "|---|---|"]
    for key, value in flatten(result):
        if isinstance(value, float):
            value = f"{value:.6g}"
        lines.append(f"| `{key}` | {value} |")
    return "\n".join(lines) + "\n"


def energy_bench() -> dict[str, Any]:
    """Op counts and energy per step of the example SNN, ANN and PID over the waypoints."""
    import numpy as np

    import backends.cpu as cpu
    import snnir
    from blimp.model import default_plant
    from neuroblimp import energy
    from snnir.episode import Scenario, run_controller, waypoint_references

    waypoints = Scenario(default_plant().linear(), waypoint_references(), 0.1, 1)
    res: dict[str, Any] = {}
    for kind in ("snn", "ann", "pid"):
        net = snnir.load(ROOT / "examples" / f"{kind}.json")
        ctl = cpu.compile(net, mode="f64")
        rmsae = float(run_controller(ctl, waypoints)[0])
        c = ctl.counters()
        row: dict[str, Any] = {"rmsae": rmsae, "ops_per_step": energy.per_step(c),
                               "cmos": energy.cmos(c, kind).to_dict()}
        if kind == "snn":
            row["loihi"] = energy.loihi(c, net.nodes[1].n_out).to_dict()
        res[kind] = row
        k = cpu.compile(net, mode="f64")
        e = np.random.default_rng(0).uniform(-1, 1, 2000)
        import time

        t0 = time.perf_counter()
        for x in e:
            k.step(x)
        res[kind]["python_step_us"] = 1e6 * (time.perf_counter() - t0) / e.size
        res[kind]["pi_share"] = energy.pi_share(res[kind]["python_step_us"] * 1e-6).to_dict()
    return res
