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
    with tempfile.TemporaryDirectory() as d:
        r = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={d}/cg.out",
                            str(exe), what, str(n)], capture_output=True, text=True, check=True)
    m = re.search(r"Collected : (\d+)", r.stderr)
    if m is None:
        raise RuntimeError("callgrind printed no instruction count")
    return int(m.group(1))


def kernel_instructions_per_step() -> dict[str, Any] | None:
    """{'instructions_per_step': single f64 kernel step, 'evaluator_network_step': one network
    step inside the batched closed-loop evaluator, 'evaluator_flight_step': one network tick
    on the flight model}; None without valgrind or cargo."""
    if shutil.which("valgrind") is None or shutil.which("cargo") is None or \
            not (ROOT / "backends" / "cpu" / "kernel" / "examples" / "steps.rs").exists():
        return None
    subprocess.run(["cargo", "build", "--release", "--example", "steps", "-p",
                    "neuroblimp-kernel"], cwd=ROOT, check=True, capture_output=True)
    exe = ROOT / "target" / "release" / "examples" / "steps"
    out: dict[str, Any] = {}
    # (what, two run lengths, networks per step of the example)
    for what, (n1, n2), per, key in (("kernel", (10_000, 20_000), 1, "instructions_per_step"),
                                     ("eval", (2_000, 4_000), 8, "evaluator_network_step"),
                                     ("flight", (1_000, 2_000), 8,
                                      "evaluator_flight_step")):
        c1, c2 = _count(exe, what, n1), _count(exe, what, n2)
        out[key] = (c2 - c1) / (n2 - n1) / per
    out["note"] = ("valgrind runs the AVX2 build (it cannot execute AVX-512); difference of "
                   "two run lengths")
    return out
