"""The report of `make pi-check` (bench/pi_check.sh): checks, side-by-side costs, targets.

    python bench/pi_report.py OUT_DIR [--mode binfmt|qemu-L] [--wall S]

Reads what pi_check.sh left in OUT_DIR (steps.jsonl, the flights' JSON summaries `*.out`, the
flight logs `*.csv`, `arm-bench.json` and `x86-bench.json` from bench/onboard.py) and writes
report.md and report.json there. Exit 1 when a check fails.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

#: --backend c must step this many times faster than the reference under the emulation.
SPEEDUP_TARGET = 50.0


def data_rows(path: Path) -> list[str]:
    """The CSV rows of a flight log (no `#` lines): what must be identical across runs."""
    return [ln for ln in path.read_text().splitlines() if ln and not ln.startswith("#")]


def events(path: Path) -> list[str]:
    return [ln for ln in path.read_text().splitlines() if ln.startswith("# event")]


def summary(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Report of make pi-check.")
    ap.add_argument("out", type=Path)
    ap.add_argument("--mode", default="binfmt")
    ap.add_argument("--wall", type=float, default=float("nan"), help="the check's seconds")
    args = ap.parse_args(argv)
    out: Path = args.out
    steps = {}
    for line in (out / "steps.jsonl").read_text().splitlines():
        rec = json.loads(line)
        steps[rec["name"]] = rec
    checks: list[tuple[str, bool, str]] = []

    def check(name: str, ok: bool, detail: str = "") -> None:
        checks.append((name, bool(ok), detail))

    def text(name: str, ext: str) -> str:
        p = out / f"{name}.{ext}"
        return p.read_text() if p.exists() else ""

    arm = args.mode == "binfmt"
    if arm:
        check("emulated CPU is ARMv6 (uname -m, also under sudo)",
              text("uname", "out").split() == ["armv6l", "armv6l"], text("uname", "out").strip())
        check("an ARMv7 instruction (movw) is refused: SIGILL",
              "rc=132" in text("armv7_refused", "out"), text("armv7_refused", "out").strip())
        check("README install block, verbatim: exit 0", steps.get("install", {}).get("rc") == 0,
              f"{steps.get('install', {}).get('s', '?')} s; log install.log")
        readme_sim = out / "sim-check.csv"
        if readme_sim.exists():
            backend = (_last_summary(readme_sim) or {}).get("backend")
            check("README's fly --sim picks the C kernel on ARM (auto)", backend == "c",
                  f"backend {backend}")
    flights = {}
    for who in (("arm", "x86") if arm or (out / "arm-c.csv").exists() else ("x86",)):
        for b in ("c", "reference"):
            name = f"{who}_{b}"
            s = summary(out / f"{name}.out")
            log = out / f"{who}-{b}.csv"
            flights[name] = s
            rc = steps.get(name, {}).get("rc")
            ok = rc == 0 and s.get("exit_code") == 0 and s.get("deadline_misses") == 0 \
                and s.get("backend") == b and log.exists()
            wd = any("watchdog pid" in e for e in events(log)) if log.exists() else False
            check(f"fly --sim --backend {b} ({who}): exit 0, 0 deadline misses" +
                  (", watchdog running" if who == "arm" and arm else ""),
                  ok and (wd or who == "x86" or not arm),
                  f"exit {rc}, {s.get('ticks')} ticks, {steps.get(name, {}).get('s')} s wall")
    logs = {n: out / f"{n.replace('_', '-')}.csv" for n in flights}
    present = {n: p for n, p in logs.items() if p.exists()}
    if present:
        rows = {n: data_rows(p) for n, p in present.items()}
        first = next(iter(rows.values()))
        same = all(r == first for r in rows.values())
        check("flight logs identical, row for row (" + ", ".join(rows) + ")", same,
              f"{len(first)} rows each" if same else
              "; ".join(f"{n}: {len(r)} rows" for n, r in rows.items()))
    if arm:
        trip = [e for e in events(out / "arm-sigstop.csv")] if (out / "arm-sigstop.csv").exists() \
            else []
        tripped = [e for e in trip if "watchdog: tripped" in e]
        check("SIGSTOP of a real-clock flight: the watchdog trips and kills the loop",
              "rc=137" in text("arm_sigstop", "out") and bool(tripped),
              tripped[0][2:] if tripped else text("arm_sigstop", "out").strip()[-200:])
    bench = {w: summary(out / f"{w}-bench.json") for w in ("arm", "x86")}
    if bench["arm"]:
        eq = bench["arm"]["equality"]
        check("ARM: c bit-identical to the numpy reference (f64) and c-fixed to snnir.fixed",
              all(v["unequal_networks"] == 0 for v in eq.values()),
              ", ".join(f"{k} {v['networks'] - v['unequal_networks']}/{v['networks']}"
                        for k, v in eq.items()))
        sp = bench["arm"]["speedup_c_vs_reference"]
        check(f"ARM: --backend c >= {SPEEDUP_TARGET:g}x the reference per step",
              sp >= SPEEDUP_TARGET, f"{sp:.0f}x")
    if bench["x86"]:
        eq = bench["x86"]["equality"]
        libm = bench["x86"]["numpy_tanh_is_libm"]
        must = [k for k in eq if libm or k in ("pid", "snn-fixed")]
        check("x86: c equal to the references (" + ", ".join(must) + ")" +
              ("" if libm else "; numpy's SIMD tanh is not glibc's here: snn/ann to the last bits"),
              all(eq[k]["unequal_networks"] == 0 for k in must),
              ", ".join(f"{k} {v['networks'] - v['unequal_networks']}/{v['networks']}"
                        f" (max {v['max_ulp']:.0f} ulp)" for k, v in eq.items()))

    md = [f"# make pi-check ({args.mode}; {args.wall:.0f} s)", "", "| check | | detail |",
          "|---|---|---|"]
    md += [f"| {n} | {'ok' if ok else '**FAIL**'} | {d} |" for n, ok, d in checks]
    if bench["x86"]:
        md += ["", "| per step / per frame | x86 (this machine) | emulated Pi Zero | ratio |",
               "|---|---|---|---|"]
        a, x = bench["arm"] or {}, bench["x86"]

        def row(label: str, get: Any) -> str:
            xv = get(x)
            av = get(a) if a else None
            ratio = f"{av / xv:.0f}x" if av and xv else "-"
            return f"| {label} | {_us(xv)} | {_us(av)} | {ratio} |"

        md.append(row("SNN step, reference (numpy)", lambda b: b["step_us"]["reference"]))
        md.append(row("SNN step, c (ctypes)", lambda b: b["step_us"]["c"]))
        if "cpu" in x["step_us"]:
            md.append(f"| SNN step, cpu (Rust) | {_us(x['step_us']['cpu'])} | not built | - |")
        md.append(row("radar frame (pipeline + filter)", lambda b: b["radar_frame_us"]))
        md.append(row("mapping + log line", lambda b: b["mapping_and_log_us"]))
        md.append(row("one 200 ms tick (estimate)", lambda b: b["tick_us"]))
        md.append(f"| c / reference speed-up | {x['speedup_c_vs_reference']:.0f}x | "
                  f"{a.get('speedup_c_vs_reference', float('nan')):.0f}x | |")
        if a:
            md.append(f"| tick share of 200 ms | {100 * x['tick_share']:.2f} % | "
                      f"{100 * a['tick_share']:.2f} % | |")
            md.append(f"| first use: build + load of the kernel | {x['kernel_load_s']:.2f} s | "
                      f"{a['kernel_load_s']:.2f} s | |")
    (out / "report.md").write_text("\n".join(md) + "\n")
    (out / "report.json").write_text(json.dumps(
        {"mode": args.mode, "wall_s": args.wall, "steps": steps, "flights": flights,
         "bench": bench, "checks": [{"check": n, "ok": ok, "detail": d} for n, ok, d in checks]},
        indent=2) + "\n")
    print("\n".join(md))
    return 0 if all(ok for _, ok, _ in checks) else 1


def _us(v: float | None) -> str:
    if v is None:
        return "-"
    return f"{v / 1000:.2f} ms" if v >= 1000 else f"{v:.1f} us"


def _last_summary(path: Path) -> dict[str, Any] | None:
    for line in reversed(path.read_text().splitlines()):
        if line.startswith("# summary: "):
            try:
                return json.loads(line[len("# summary: "):])
            except ValueError:
                return None
    return None


if __name__ == "__main__":
    sys.exit(main())
