"""Instructions per kernel step from `valgrind --tool=callgrind`: repeatable, unlike seconds.

Runs the kernel crate's `steps` example (`backends/cpu/kernel/examples/steps.rs`) twice with
different step counts and takes the difference, so the fixed cost of start-up is removed.
Needs a source checkout (cargo) and valgrind; returns None where either is missing.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent


def _count(exe: Path, what: str, n: int) -> int:
    return _run(exe, what, n)[0]


def _run(exe: Path, what: str, n: int) -> tuple[int, dict[str, int]]:
    """(instructions, {source function: self instructions}) of one run of the example."""
    with tempfile.TemporaryDirectory() as d:
        r = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={d}/cg.out",
                            "--compress-strings=no", "--compress-pos=no", str(exe), what,
                            str(n)], capture_output=True, text=True, check=True)
        lines = Path(f"{d}/cg.out").read_text().splitlines()
    m = re.search(r"Collected : (\d+)", r.stderr)
    if m is None:
        raise RuntimeError("callgrind printed no instruction count")
    return int(m.group(1)), _by_source_function(lines)


def _by_source_function(lines: list[str]) -> dict[str, int]:
    """Self cost per source function: each (file, line) of callgrind's output, inlined code
    included, charged to the project function whose body holds that line (`file.rs:fn`);
    other files by name (the standard library's inlined iterators and float ops)."""
    per_line: dict[tuple[str, int], int] = {}
    fl = fi = ""
    skip = False
    for line in lines:
        if line.startswith("fl="):
            fl = fi = line[3:]
        elif line.startswith(("fi=", "fe=")):
            fi = line[3:]
        elif line.startswith("fn="):
            fi = fl
        elif line.startswith("calls="):
            skip = True           # the next cost line is the call's inclusive cost
        elif line[:1].isdigit():
            if skip:
                skip = False
                continue
            pos, _, cost = line.partition(" ")
            key = (fi, int(pos))
            per_line[key] = per_line.get(key, 0) + int(cost.split()[0])
    spans: dict[str, list[tuple[int, str]]] = {}
    out: dict[str, int] = {}
    for (file, ln), cost in per_line.items():
        path = Path(file)
        if ROOT in path.parents and path.suffix == ".rs":
            if file not in spans:
                spans[file] = [(i + 1, mm.group(1)) for i, t in
                               enumerate(path.read_text().splitlines())
                               if (mm := re.match(r"\s*(?:pub(?:\(crate\))? )?fn (\w+)", t))]
            name = next((f for start, f in reversed(spans[file]) if start <= ln), "?")
            key = f"{path.name}:{name}"
        else:
            key = path.name or "?"
        out[key] = out.get(key, 0) + cost
    return out


#: `steps` modes of the per-function profile: (what, run lengths, networks per step)
PROFILED = {"baseline": ("baseline", (1_000, 2_000), 32),
            "evaluator": ("eval", (1_000, 2_000), 32),
            "evaluator_f32": ("eval-f32", (1_000, 2_000), 64),
            "ann": ("ann", (1_000, 2_000), 32),
            "ann_baseline": ("ann-baseline", (1_000, 2_000), 32),
            "flight": ("flight", (500, 1_000), 8)}


def function_profile(names: tuple[str, ...] = ("baseline", "evaluator")
                     ) -> dict[str, dict[str, float]] | None:
    """Instructions per network step by source function (`_by_source_function`: inlined
    code charged to the function it was written in), the difference of two run lengths of the
    `steps` example, for the modes of `PROFILED`; None without valgrind."""
    exe = _build()
    if exe is None:
        return None
    out: dict[str, dict[str, float]] = {}
    for name in names:
        what, (n1, n2), per = PROFILED[name]
        (c1, f1), (c2, f2) = _run(exe, what, n1), _run(exe, what, n2)
        rows = {k: (f2.get(k, 0) - f1.get(k, 0)) / (n2 - n1) / per for k in set(f1) | set(f2)}
        rows = {k: v for k, v in sorted(rows.items(), key=lambda kv: -kv[1]) if v >= 0.5}
        out[name] = {"total": (c2 - c1) / (n2 - n1) / per, **rows}
    return out


def _build() -> Path | None:
    if shutil.which("valgrind") is None or shutil.which("cargo") is None or \
            not (ROOT / "backends" / "cpu" / "kernel" / "examples" / "steps.rs").exists():
        return None
    subprocess.run(["cargo", "build", "--release", "--example", "steps", "-p",
                    "neuroblimp-kernel"], cwd=ROOT, check=True, capture_output=True)
    return ROOT / "target" / "release" / "examples" / "steps"


def kernel_instructions_per_step() -> dict[str, Any] | None:
    """{'instructions_per_step': single f64 kernel step, 'evaluator_network_step': one network
    step inside the batched closed-loop evaluator ('..._baseline': the evaluator before issue
    19), 'evaluator_flight_step': one network tick on the flight model}; None without valgrind
    or cargo."""
    exe = _build()
    if exe is None:
        return None
    out: dict[str, Any] = {}
    # (what, two run lengths, networks per step of the example)
    for what, (n1, n2), per, key in (("kernel", (10_000, 20_000), 1, "instructions_per_step"),
                                     ("eval", (2_000, 4_000), 32, "evaluator_network_step"),
                                     ("baseline", (2_000, 4_000), 32,
                                      "evaluator_network_step_baseline"),
                                     ("flight", (1_000, 2_000), 8,
                                      "evaluator_flight_step")):
        c1, c2 = _count(exe, what, n1), _count(exe, what, n2)
        out[key] = (c2 - c1) / (n2 - n1) / per
    out["note"] = ("valgrind runs the AVX2 build (it cannot execute AVX-512); difference of "
                   "two run lengths")
    return out
