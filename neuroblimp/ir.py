"""`neuroblimp ir ...`: create, check, inspect, quantize and convert networks in IR form.

The commands of the `snnir` library (which has no command line of its own: it is a library
on numpy and `nbcore`), and the `ir` subcommands the backends add (`from-nir`, `from-torch`).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from nbcore.errors import UserError
from nbcore.outputs import add_force, claim, is_stdout

#: Backends that add `ir` subcommands through a `register_ir(irs)` function: `ir from-nir`,
#: `ir from-torch`.
IR_COMMAND_MODULES = ("backends.nir.cli", "backends.torch.cli")


def register(sub: argparse._SubParsersAction) -> None:
    ir = sub.add_parser("ir", help="create, validate, inspect and convert IR networks",
                        description="Networks in IR form (snnir JSON): create, validate, "
                        "inspect, convert.")
    irs = ir.add_subparsers(dest="ir_command", metavar="IR_COMMAND", required=True)

    p = irs.add_parser("from-genome", help="build a network from a genome",
                       description="Build a network from a genome: one number per line, or a "
                       "JSON list. Layouts are in snnir/SPEC.md, section 8.")
    p.add_argument("genome", help="genome file ('-' for stdin)")
    p.add_argument("--kind", required=True, choices=["snn", "ann", "pid"])
    p.add_argument("--dt", type=float, default=0.2, help="control period [s] (default 0.2)")
    p.add_argument("--u-max", type=float, default=3.3, help="output limit [V] (default 3.3)")
    p.add_argument("--hidden", type=int, default=None,
                   help="SNN hidden neurons (default 5; the genome length must match)")
    p.add_argument("-o", "--output", required=True, help="network file to write ('-': stdout)")
    add_force(p, "output")
    p.set_defaults(func=cmd_from_genome)

    p = irs.add_parser("validate", help="check a network file",
                       description="Check a network file; prints 'ok' or the first problem "
                       "with its JSON path.")
    p.add_argument("network", nargs="+")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=cmd_validate)

    p = irs.add_parser("show", help="sizes, parameter ranges and op counts of a network",
                       description="Sizes, parameter ranges and SPEC's op counts per step.")
    p.add_argument("network")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_show)

    p = irs.add_parser("upgrade", help="rewrite a network in the newest format version",
                       description="Rewrite a network file in the newest format version "
                       "(version 1 files are validated and rewritten unchanged).")
    p.add_argument("network")
    p.add_argument("-o", "--output", required=True, help="network file to write ('-': stdout)")
    add_force(p, "output")
    p.set_defaults(func=cmd_upgrade)

    p = irs.add_parser("to-genome", help="print the genome of a network, one number per line",
                       description="Print the genome of a network (inverse of from-genome).")
    p.add_argument("network")
    p.add_argument("--json", action="store_true", help="print a JSON list")
    p.set_defaults(func=cmd_to_genome)

    _register_quantize(irs)
    for extra in IR_COMMAND_MODULES:
        _register_optional(extra, irs)


def _register_optional(module: str, irs: argparse._SubParsersAction) -> None:
    """Subcommands of `ir` that other packages contribute (quantize, from-nir, from-torch)."""
    import importlib

    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name is not None and module.startswith(exc.name):
            return
        raise
    mod.register_ir(irs)


def read_genome(path: str) -> list[float]:
    """A genome file: a JSON list, or one number per line (blank lines and # comments skipped)."""
    import sys

    from nbcore.fileio import loads_json, read_text

    text = sys.stdin.read() if path == "-" else read_text(path)
    stripped = text.strip()
    if stripped.startswith("["):
        values = loads_json(stripped, source=path)
        if not isinstance(values, list):
            raise UserError("expected a JSON list of numbers", where=path)
        out = []
        for i, v in enumerate(values):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise UserError(f"element {i} is not a number: {v!r}", where=path)
            out.append(float(v))
        return out
    out = []
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        try:
            value = float(line)
        except ValueError:
            raise UserError(f"not a number: {line[:40]!r}", where=f"{path}:{lineno}") from None
        if not math.isfinite(value):
            what = "is not finite" if line.lstrip("+-").lower() in ("inf", "infinity", "nan") \
                else "does not fit float64"
            raise UserError(f"number {what}: {line[:40]!r}", where=f"{path}:{lineno}")
        out.append(value)
    if not out:
        raise UserError("the genome is empty", where=path)
    return out


def cmd_from_genome(args: argparse.Namespace) -> int:
    import snnir
    from snnir.errors import IRError

    claim([args.output], force=args.force, inputs=[args.genome], stdout=True)
    genome = read_genome(args.genome)
    hidden = args.hidden
    if args.kind == "snn" and hidden is None:
        n_in = len(snnir.PAPER_EDGES) + 1
        # H*N + 6H numbers: infer H from the length so other sizes work without a flag.
        hidden = len(genome) // (n_in + 6) if len(genome) % (n_in + 6) == 0 else 5
    try:
        net = snnir.from_genome(args.kind, genome, dt=args.dt, u_max=args.u_max, hidden=hidden)
    except IRError as exc:
        raise UserError(exc.message, where=f"{args.genome}: {exc.path}") from None
    from nbcore.provenance import provenance

    snnir.save(net, args.output, provenance=provenance())
    _wrote(args.output, f"{args.kind}, {len(genome)} genes")
    return 0


def _wrote(output: str, what: str) -> None:
    """'wrote OUT (...)' on stdout, unless the output itself went there."""
    if not is_stdout(output):
        print(f"wrote {output} ({what})")


def cmd_validate(args: argparse.Namespace) -> int:
    import snnir
    from nbcore.console import print_json
    from snnir.errors import IRError

    results = []
    for path in args.network:
        try:
            net = snnir.load(path, fixed=True)
            results.append({"file": path, "valid": True, "format": _format_of(net),
                            "kind": net.kind})
        except IRError as exc:
            results.append({"file": path, "valid": False, "path": exc.path, "error": exc.message})
    if args.json:
        print_json(results if len(results) > 1 else results[0])
    else:
        for r in results:
            if r["valid"]:
                print(f"{r['file']}: ok ({r['format']}, {r['kind']})")
    bad = [r for r in results if not r["valid"]]
    if bad and not args.json:
        r = bad[0]
        raise IRError(r["error"], r["path"], source=r["file"])
    return 2 if bad else 0


def _format_of(net: Any) -> str:
    return getattr(net, "FORMAT", "snnir")


def summary(net: Any) -> dict[str, Any]:
    """What `ir show` prints: sizes, parameter ranges, op counts per step."""
    import numpy as np

    from snnir.reference import OpCounts

    params: dict[str, Any] = {}
    for i, node in enumerate(net.nodes):
        for name, value in node.to_dict().items():
            if name == "type":
                continue
            a = np.asarray(value, dtype=float)
            key = f"{node.TYPE}.{name}" if f"{node.TYPE}.{name}" not in params else \
                f"{node.TYPE}[{i}].{name}"
            params[key] = {"shape": list(a.shape), "min": float(a.min()), "max": float(a.max())}
    counts: dict[str, Any] = {}
    if net.kind == "snn":
        h = net.nodes[1].n_out
        counts = {"no_spikes": OpCounts(net).per_step(0), "all_spike": OpCounts(net).per_step(h)}
    else:
        counts = {"per_step": OpCounts(net).per_step()}
    from snnir.genome import layout_of

    return {"kind": net.kind, "dt": net.dt, "u_max": net.u_max, "sizes": net.sizes,
            "genome_size": layout_of(net).size, "parameters": params, "op_counts": counts,
            "meta": net.meta}


def cmd_show(args: argparse.Namespace) -> int:
    import snnir
    from nbcore.console import print_json

    net = snnir.load(args.network, fixed=True)
    if not hasattr(net, "to_dict") or _format_of(net) != "snnir":
        info = net.summary() if hasattr(net, "summary") else {"format": _format_of(net)}
        print_json(info) if args.json else print(json.dumps(info, indent=2))
        return 0
    info = summary(net)
    if args.json:
        print_json(info)
        return 0
    sizes = " ".join(f"{k}={v}" for k, v in info["sizes"].items())
    print(f"{args.network}: {net.kind} network, dt={net.dt} s, u_max={net.u_max} V")
    print(f"  sizes: {sizes}; genome: {info['genome_size']} numbers")
    print("  parameters:")
    for name, p in info["parameters"].items():
        shape = "x".join(map(str, p["shape"])) or "scalar"
        print(f"    {name:<24} {shape:>6}  [{p['min']:.6g}, {p['max']:.6g}]")
    print("  op counts per step (SPEC.md section 7):")
    for label, c in info["op_counts"].items():
        nz = ", ".join(f"{k}={v}" for k, v in c.items() if v and k != "steps")
        print(f"    {label}: {nz}")
    return 0


def cmd_upgrade(args: argparse.Namespace) -> int:
    import snnir

    claim([args.output], force=args.force, inputs=[args.network], stdout=True)
    net = snnir.load(args.network)
    from nbcore.provenance import provenance

    snnir.save(net, args.output, provenance=provenance(upgraded_from=args.network))
    _wrote(args.output, f"format snnir, version {snnir.VERSION}")
    return 0


def cmd_to_genome(args: argparse.Namespace) -> int:
    import snnir

    g = snnir.to_genome(snnir.load(args.network))
    if args.json:
        print(json.dumps([float(x) for x in g]))
    else:
        print("\n".join(repr(float(x)) for x in g))
    return 0


#: `ir quantize` warns above this max |u_fixed - u_float| [V] on its test sequence
MAX_DU = 0.1


def _register_quantize(irs: argparse._SubParsersAction) -> None:
    p = irs.add_parser("quantize", help="quantize a float SNN to the fixed-point IR (snnir-fixed)",
                       description="Quantize a float SNN into the fixed-point IR read by "
                       "--backend cpu-fixed, c-fixed, reference-fixed and lava-fixed (Lava's "
                       "integer arithmetic; SPEC.md, 'Fixed point'; FORMATS.md, 'Quantized "
                       "networks').")
    p.add_argument("network", help="float SNN file (snnir JSON)")
    p.add_argument("-o", "--output", required=True,
                   help="quantized network file to write ('-': stdout)")
    add_force(p, "output")
    p.add_argument("--max-du", type=float, default=MAX_DU, metavar="V",
                   help=f"warn when quantization changes u by more than this (default "
                   f"{MAX_DU:g} V, 3 %% of u_max 3.3 V: a spike that flips near its threshold)")
    p.add_argument("--json", action="store_true",
                   help="print a JSON summary (groups, shifts, quantization error of u)")
    p.set_defaults(func=cmd_quantize)


def cmd_quantize(args: argparse.Namespace) -> int:
    import numpy as np

    import snnir
    from snnir import fixed, quantize, reference

    if is_stdout(args.output) and args.json:
        raise UserError("-o - and --json both write on stdout: choose one")
    claim([args.output], force=args.force, inputs=[args.network], stdout=True)
    from snnir.errors import IRError

    net = snnir.load(args.network)
    try:
        qnet = quantize.quantize(net)
    except IRError as exc:
        raise exc.located(args.network) from None
    # Quantization error of u against float64 on a fixed error sequence (seeded, 5000 steps).
    errors = np.random.default_rng(0).normal(0.0, 0.4, 5000)
    du = fixed.compile(qnet).run(errors) - reference.compile(net).run(errors)
    err = {"rms": float(np.sqrt(np.mean(du**2))), "max": float(np.max(np.abs(du)))}
    qnet.meta["quantization_error_u"] = {**err, "steps": 5000, "errors": "N(0, 0.4), seed 0"}
    from nbcore.provenance import provenance

    if not args.max_du > 0:
        raise UserError(f"--max-du must be > 0 V, got {args.max_du}")
    quantize.save(qnet, args.output, provenance=provenance(quantized_from=args.network))
    warning = None
    if err["max"] > args.max_du:
        warning = (f"quantization changes u by up to {err['max']:.3g} V (more than --max-du "
                   f"{args.max_du:g} V) on 5000 steps of N(0, 0.4) errors (rms "
                   f"{err['rms']:.3g} V): a spike flips near its threshold; compare the "
                   f"closed loop: neuroblimp simulate {args.network} --backend cpu-fixed, "
                   "and --backend cpu")
        import sys

        print(f"neuroblimp: warning: {warning}", file=sys.stderr)
    if args.json:
        from nbcore.console import print_json

        print_json({"output": args.output, **qnet.summary(), "u_error": err,
                    "max_du": args.max_du, "warning": warning})
    else:
        _wrote(args.output, f"{len(qnet.hidden)} hidden groups, {len(qnet.traces)} trace "
               f"groups; u error rms {err['rms']:.3g} V, max {err['max']:.3g} V")
    return 0
