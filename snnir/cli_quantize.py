"""`neuroblimp ir quantize NET.json -o NET.fixed.json`: the quantization pass (snnir.quantize)."""

from __future__ import annotations

import argparse


def register_ir(irs: argparse._SubParsersAction) -> None:
    p = irs.add_parser("quantize", help="quantize a float SNN to the fixed-point IR (snnir-fixed)",
                       description="Quantize a float SNN into the fixed-point IR read by "
                       "--backend cpu-fixed, c-fixed, reference-fixed and lava-fixed (Lava's "
                       "integer arithmetic; SPEC.md, 'Fixed point'; FORMATS.md, 'Quantized "
                       "networks').")
    p.add_argument("network", help="float SNN file (snnir JSON)")
    p.add_argument("-o", "--output", required=True, help="quantized network file to write")
    p.add_argument("--json", action="store_true",
                   help="print a JSON summary (groups, shifts, quantization error of u)")
    p.set_defaults(func=cmd_quantize)


def cmd_quantize(args: argparse.Namespace) -> int:
    import numpy as np

    import snnir
    from snnir import fixed, quantize, reference

    net = snnir.load(args.network)
    qnet = quantize.quantize(net)
    # Quantization error of u against float64 on a fixed error sequence (seeded, 5000 steps).
    errors = np.random.default_rng(0).normal(0.0, 0.4, 5000)
    du = fixed.compile(qnet).run(errors) - reference.compile(net).run(errors)
    err = {"rms": float(np.sqrt(np.mean(du**2))), "max": float(np.max(np.abs(du)))}
    qnet.meta["quantization_error_u"] = {**err, "steps": 5000, "errors": "N(0, 0.4), seed 0"}
    from nbcore.provenance import provenance

    quantize.save(qnet, args.output, provenance=provenance(quantized_from=args.network))
    if args.json:
        from nbcore.console import print_json

        print_json({"output": args.output, **qnet.summary(), "u_error": err})
    else:
        print(f"wrote {args.output} ({len(qnet.hidden)} hidden groups, {len(qnet.traces)} trace "
              f"groups; u error rms {err['rms']:.3g} V, max {err['max']:.3g} V)")
    return 0
