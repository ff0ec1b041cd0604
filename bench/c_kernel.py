"""Instructions per step of the C99 kernel (callgrind, x86-64) beside the Rust kernel, and the
code and data size of the kernel's ARM1176 object (`arm-linux-gnueabi-size`).

    .venv/bin/python bench/c_kernel.py                 # markdown table on stdout
    .venv/bin/python bench/c_kernel.py --json          # one JSON document
    .venv/bin/python bench/c_kernel.py --steps 20000 --nets examples/snn.json

C kernel: a driver with the errors compiled in calls `nb_step` in a loop, under
`valgrind --tool=callgrind --toggle-collect=nb_step`: the instructions inside `nb_step`
(tanh included), divided by the steps. Rust kernel (when `backends.cpu` is built): callgrind
of a Python process that runs `compile(net, mode).run(errors)` for N and 2N steps
(N >= 200000, PYTHONHASHSEED=0; one `run` call each, the errors drawn alike in both), the
difference divided by N, so the fixed costs cancel. Errors: N(0, 0.6) from seed 0.
Sizes: `nb_net.c` compiled alone with the ARM flags of the
test suite at -O2 and -Os; text = code + read-only parameters, data + bss must be 0. A float
SNN is also quantized (`snnir.quantize`) for the fixed-point rows.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import snnir  # noqa: E402
from backends import c as bc  # noqa: E402

DEFAULT_NETS = ("examples/snn.json", "examples/ann.json", "examples/pid.json")

BENCH_MAIN = r"""
#include <stdlib.h>
#include "nb_net.h"
static const double errs[%(n)d] = {%(errs)s};
int main(int argc, char **argv)
{
    long k, steps = argc > 1 ? atol(argv[1]) : %(n)d;
    volatile nb_real sink = 0;
    nb_state s;
    nb_reset(&s);
    for (k = 0; k < steps; ++k)
        sink = sink + nb_step(&s, (nb_real)errs[k %% %(n)d]);
    return sink != sink;
}
"""


def _errors(n: int) -> np.ndarray:
    return np.random.default_rng(0).normal(0.0, 0.6, n)


def _callgrind_ir(cmd: list[str], toggle: str | None, env: dict[str, str] | None = None) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "cg.out"
        vg = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}"]
        if toggle:
            vg.append(f"--toggle-collect={toggle}")
        subprocess.run(vg + cmd, check=True, capture_output=True, env=env)
        text = out.read_text()
    m = re.search(r"^(?:summary|totals):\s+(\d+)", text, re.M)
    if m is None:
        raise RuntimeError("no totals in the callgrind output")
    return int(m.group(1))


def c_instructions(net: Any, variant: str, steps: int) -> float:
    n = 1000
    with tempfile.TemporaryDirectory(prefix="nb_bench_") as tmp:
        bc.write_target(net, tmp)
        (Path(tmp) / "main.c").unlink()
        errs = ", ".join(repr(float(e)) for e in _errors(n))
        (Path(tmp) / "bench_main.c").write_text(BENCH_MAIN % {"n": n, "errs": errs})
        exe = bc.build(tmp, variant=variant, output="bench")
        ir = _callgrind_ir([str(exe), str(steps)], "nb_step")
    return ir / steps


RUST_MIN_STEPS = 200_000
RUST_SCRIPT = """
import sys, numpy as np
sys.path.insert(0, {root!r})
import snnir
import backends.cpu as cpu
net = snnir.load({net!r}, fixed=True)
if {mode!r} == "fixed" and getattr(net, "FORMAT", "snnir") == "snnir":
    from snnir.quantize import quantize
    net = quantize(net)
e = np.random.default_rng(0).normal(0.0, 0.6, {total})   # the same work in both runs
ctl = cpu.compile(net, mode={mode!r})
ctl.run(e[:{n}])
"""


def rust_instructions(path: str, mode: str, steps: int) -> float | None:
    try:
        import backends.cpu as cpu
    except ImportError:
        return None
    if not getattr(cpu, "AVAILABLE", False):
        return None
    import os

    steps = max(steps, RUST_MIN_STEPS)   # Python's start varies by ~1e6 instructions
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    counts = []
    for n in (steps, 2 * steps):
        script = RUST_SCRIPT.format(root=str(ROOT), net=path, n=n, total=2 * steps, mode=mode)
        counts.append(_callgrind_ir([sys.executable, "-c", script], None, env))
    return (counts[1] - counts[0]) / steps


def arm_size(net: Any, variant: str, opt: str) -> dict[str, int] | None:
    if shutil.which(bc.ARM_CC) is None or shutil.which("arm-linux-gnueabi-size") is None:
        return None
    with tempfile.TemporaryDirectory(prefix="nb_size_") as tmp:
        bc.write_target(net, tmp)
        obj = Path(tmp) / "nb_net.o"
        flags = [f for f in bc.CFLAGS if f != "-O2"] + [opt] + \
            [f for f in bc.ARM_FLAGS if f != "-static"] + \
            (["-DNB_F32"] if variant == "f32" else [])
        subprocess.run([bc.ARM_CC, *flags, "-c", "-I", tmp, str(Path(tmp) / "nb_net.c"),
                        "-o", str(obj)], check=True)
        line = subprocess.run(["arm-linux-gnueabi-size", str(obj)], capture_output=True,
                              text=True, check=True).stdout.splitlines()[1].split()
    return {"text": int(line[0]), "data": int(line[1]), "bss": int(line[2])}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nets", nargs="+", default=list(DEFAULT_NETS))
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if shutil.which("valgrind") is None:
        print("valgrind is not installed", file=sys.stderr)
        return 2
    rows = []
    for path in args.nets:
        net = snnir.load(ROOT / path if not Path(path).is_absolute() else path, fixed=True)
        fixed = getattr(net, "FORMAT", "snnir") != "snnir"
        variants: list[tuple[str, Any]] = [("fixed", net)] if fixed else \
            [("f64", net), ("f32", net)]
        if not fixed and net.kind == "snn":
            try:
                from snnir.quantize import quantize
            except ImportError:
                pass
            else:
                variants.append(("fixed", quantize(net)))
        for variant, vnet in variants:
            row: dict[str, Any] = {"net": path, "kind": net.kind, "variant": variant,
                                   "c_ir_per_step": c_instructions(vnet, variant, args.steps)}
            row["rust_ir_per_step"] = rust_instructions(str(ROOT / path), variant, args.steps)
            for opt in ("-O2", "-Os"):
                row[f"arm{opt}"] = arm_size(vnet, variant, opt)
            rows.append(row)
    if args.json:
        json.dump({"steps": args.steps, "rows": rows}, sys.stdout, indent=2)
        print()
        return 0
    print("| network | variant | C Ir/step | Rust Ir/step | ARM nb_net.o -O2 text/data/bss "
          "| -Os text/data/bss |\n|---|---|---|---|---|---|")
    for r in rows:
        rust = f"{r['rust_ir_per_step']:.1f}" if r["rust_ir_per_step"] is not None else "n/a"
        sizes = ["/".join(str(s[k]) for k in ("text", "data", "bss")) if s else "n/a"
                 for s in (r["arm-O2"], r["arm-Os"])]
        print(f"| {r['net']} | {r['variant']} | {r['c_ir_per_step']:.1f} | {rust} | "
              f"{sizes[0]} | {sizes[1]} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
