"""`neuroblimp ir from-nir`: a NIR graph (HDF5) back to an snnir network."""

from __future__ import annotations

import argparse

from nbcore.outputs import add_force


def register_ir(irs: argparse._SubParsersAction) -> None:
    p = irs.add_parser("from-nir", help="convert a NIR graph (HDF5) into an snnir network",
                       description="Read a NIR graph written by `neuroblimp compile --target "
                       "nir` or by a peer (Input(N) -> Linear -> LIF|IF -> [Scale] -> LI|I -> "
                       "Linear -> Output) and write it as snnir JSON; any other graph is "
                       "refused naming the first node that does not fit. The mapping is in "
                       "snnir/SPEC.md, section NIR mapping.")
    p.add_argument("nir_file", metavar="NET.nir", help="NIR file (nir.write HDF5)")
    p.add_argument("-o", "--output", required=True, help="network file to write (snnir JSON; "
                   "'-': stdout)")
    add_force(p, "output")
    p.add_argument("--dt", type=float, default=None,
                   help="the graph step [s] its time constants are read with (and the "
                   "network's dt), for a graph without dt in its metadata: a peer's")
    p.add_argument("--u-max", type=float, default=None,
                   help="output limit [V], for a graph without u_max in its metadata")
    p.add_argument("--edges", default=None, metavar="B1,B2,...",
                   help="the position code's N-1 increasing edges, for a graph whose input is "
                   "N spikes and whose metadata has no encoder_edges (a peer's graph)")
    p.add_argument("--json", action="store_true", help="print a summary as JSON")
    p.set_defaults(func=cmd_from_nir)


def _edges(text: str | None) -> list[float] | None:
    from nbcore.errors import UserError

    if text is None:
        return None
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise UserError(f"--edges is a comma-separated list of numbers, got {text!r}") from None


def cmd_from_nir(args: argparse.Namespace) -> int:
    import snnir
    from backends.nir import read
    from nbcore.console import print_json
    from nbcore.errors import UserError
    from nbcore.outputs import claim, is_stdout

    if is_stdout(args.output) and args.json:
        raise UserError("-o - and --json both write on stdout: choose one")
    claim([args.output], force=args.force, inputs=[args.nir_file], stdout=True)
    net = read(args.nir_file, dt=args.dt, u_max=args.u_max, edges=_edges(args.edges))
    from nbcore.provenance import provenance

    snnir.save(net, args.output, provenance=provenance(converted_from=args.nir_file))
    if args.json:
        print_json({"input": args.nir_file, "output": args.output, "kind": net.kind,
                    "sizes": net.sizes})
    elif not is_stdout(args.output):
        print(f"wrote {args.output} ({net.kind}, from {args.nir_file})")
    return 0
