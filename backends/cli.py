"""`neuroblimp infer` and `neuroblimp compile`: run a network on a backend, or write an artefact."""

from __future__ import annotations

import argparse
from typing import Any

from nbcore.errors import UserError

FIXED_BACKENDS = ("reference-fixed", "cpu-fixed", "c-fixed", "lava-fixed")


def register(sub: argparse._SubParsersAction) -> None:
    from backends import BACKENDS, TARGETS

    p = sub.add_parser("infer", help="open-loop inference over a CSV of errors",
                       description="Run a network over the `error` column of a CSV and write "
                       "step,error,u (an SNN adds `spikes`, the step's hidden spikes as a 0/1 "
                       "string).")
    p.add_argument("network", help="network file (snnir or snnir-fixed JSON)")
    p.add_argument("--errors", required=True, help="CSV with an `error` column")
    p.add_argument("--backend", default="reference", choices=sorted(BACKENDS),
                   help="executor (default: reference, the numpy oracle)")
    p.add_argument("-o", "--output", required=True, help="CSV to write")
    p.add_argument("--json", action="store_true", help="print a summary as JSON")
    p.set_defaults(func=cmd_infer)

    p = sub.add_parser("compile", help="compile a network for a target (lava, nir, c)",
                       description="Compile a network into an artefact for another toolchain.")
    p.add_argument("network", help="network file (snnir JSON)")
    p.add_argument("--target", required=True, choices=sorted(TARGETS))
    p.add_argument("-o", "--output", required=True, help="file or folder to write")
    p.add_argument("--json", action="store_true", help="print a summary as JSON")
    p.set_defaults(func=cmd_compile)


def compile_backend(net: Any, backend: str) -> Any:
    """The controller of `net` on `backend` (a name of `backends.BACKENDS`)."""
    from backends import BACKENDS, resolve

    if backend not in BACKENDS:
        raise UserError(f"unknown backend {backend!r} (choose from {', '.join(sorted(BACKENDS))})")
    if _is_fixed(net) and backend not in FIXED_BACKENDS:
        raise UserError(f"a quantized (snnir-fixed) network runs only on "
                        f"{', '.join(FIXED_BACKENDS)}; got --backend {backend}")
    try:
        factory = resolve(BACKENDS[backend])
    except ModuleNotFoundError as exc:
        raise UserError(f"backend {backend!r} is not available in this install "
                        f"(missing module {exc.name})") from None
    return factory(net)


def _is_fixed(net: Any) -> bool:
    return getattr(net, "FORMAT", "snnir") != "snnir"


def cmd_infer(args: argparse.Namespace) -> int:
    import numpy as np

    from nbcore.console import print_json
    from nbcore.fileio import read_csv, write_csv
    from snnir.loader import load_any

    net = load_any(args.network)
    table = read_csv(args.errors, required=["error"])
    errors = table["error"]
    bad = np.flatnonzero(~np.isfinite(errors))
    if bad.size:
        raise UserError(f"column 'error' is not a finite number: {errors[bad[0]]!r}",
                        where=f"{args.errors}:{table['__line__'][bad[0]]}")
    controller = compile_backend(net, args.backend)
    if hasattr(controller, "run_record"):
        rec = controller.run_record(errors)
    else:
        rec = {"u": np.asarray(controller.run(errors))}
    u = np.asarray(rec["u"], dtype=np.float64)
    spikes = rec.get("spikes")
    header = ["step", "error", "u"] + (["spikes"] if spikes is not None else [])
    rows = []
    for k in range(errors.shape[0]):
        row: list[Any] = [k, float(errors[k]), float(u[k])]
        if spikes is not None:
            row.append("".join("1" if s else "0" for s in spikes[k]))
        rows.append(row)
    write_csv(args.output, header, rows, meta={"network": args.network, "backend": args.backend})
    summary = {"network": args.network, "backend": args.backend, "steps": int(errors.shape[0]),
               "output": args.output}
    if hasattr(controller, "counters"):
        summary["counters"] = {k: int(v) for k, v in controller.counters().items()}
    if args.json:
        print_json(summary)
    else:
        print(f"wrote {args.output} ({summary['steps']} steps, backend {args.backend})")
    return 0


def cmd_compile(args: argparse.Namespace) -> int:
    from backends import TARGETS, resolve
    from nbcore.console import print_json
    from snnir.loader import load_any

    net = load_any(args.network)
    try:
        writer = resolve(TARGETS[args.target])
    except ModuleNotFoundError as exc:
        raise UserError(f"target {args.target!r} is not available in this install "
                        f"(missing module {exc.name})") from None
    info = writer(net, args.output) or {}
    if args.json:
        print_json({"target": args.target, "output": args.output, **info})
    else:
        print(f"wrote {args.output} (target {args.target})")
    return 0
