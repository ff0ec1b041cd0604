"""What NIR peers do with the graphs `compile --target nir` writes: one row per peer and graph
form, each the peer's own public calls (docs/NIR_PEERS.md), against the reference.

    .venv/bin/python bench/nir_peers.py                 # markdown table on stdout
    .venv/bin/python bench/nir_peers.py --nets 200 --steps 1000 --json

N random networks (`snnir.genome`, seed 15) plus one network with decays 0, 1 and between in
one layer run side by side (`backends.nir.peers.stack`), over errors uniform in +-2 m (every
7th exactly on an encoder edge). "identical" means every hidden spike equals the reference's
except at counted ties (pre-reset v within 1e-5 of theta, relative), with the reference
following the peer there; dy is max |y_peer - y_ref| / max(1, |y_ref|) up to each network's
first tie. A row that raises shows the peer's exception.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
import warnings
from pathlib import Path
from typing import Any, Callable

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import snnir  # noqa: E402
from backends import nir as bnir  # noqa: E402
from backends.nir.peers import forced_reference, stack, stacked_input  # noqa: E402
from snnir.genome import layout, random_genomes  # noqa: E402
from snnir.nodes import PAPER_EDGES  # noqa: E402

SNNTORCH = {"core": True, "nir_dt": 1e-4, "normalize_thresholds": True, "nir_r": "tau/dt"}


def networks(n: int) -> list[snnir.Network]:
    nets = [snnir.from_genome("snn", g)
            for g in random_genomes(layout("snn"), n, np.random.default_rng(15))]
    base = snnir.from_genome("snn", random_genomes(layout("snn"), 1,
                                                   np.random.default_rng(8))[0])
    lif, tr, out = base.nodes[1], base.nodes[2], base.nodes[3]
    return nets + [snnir.snn(lif.weights, lif.theta, [0.0, 1.0, 0.5, 1.0, 0.3], lif.alpha_v,
                             [1.0, 0.0, 1.0, 0.7, 0.0], tr.alpha_t, out.weights)]


def errors(steps: int) -> np.ndarray:
    rng = np.random.default_rng(1)
    e = rng.uniform(-2.0, 2.0, steps)
    e[::7] = np.array(PAPER_EDGES)[rng.integers(0, len(PAPER_EDGES), e[::7].shape[0])]
    return e


def step(module: Any, x: Any, *, state: bool = True, probe: Callable | None = None):
    import torch

    outs, probes, s = [], [], None
    with torch.no_grad():
        for k in range(x.shape[0]):
            o, s = module(x[k:k + 1], s) if state else (module(x[k:k + 1])[0], None)
            outs.append(o.numpy()[0].copy())
            if probe is not None:
                probes.append(probe())
    return np.array(outs), (np.array(probes) if probe is not None else None)


def judge(nets, e, z, y=None) -> str:
    b = len(nets)
    if z.shape[1] != b * nets[0].nodes[1].n_out:
        return f"output has {z.shape[1]} values per step, not the {b * 5} hidden spikes"
    ref = forced_reference(nets, e, z)
    if ref["mismatch"] is not None:
        k, i, n, v, th = ref["mismatch"]
        return f"wrong: a spike differs off a tie (step {k}, v = {v:.6g}, theta = {th:.6g})"
    out = f"identical, ties {ref['ties']} of {ref['steps']}"
    if y is not None:
        ok = np.arange(y.shape[0])[:, None] < ref["first_tie"][None, :]
        dy = np.abs(y - ref["y"]) / np.maximum(1.0, np.abs(ref["y"]))
        out += f"; dy {float(np.max(np.where(ok, dy, 0.0))):.1e}"
    return out


def rows(nets: list[snnir.Network], e: np.ndarray) -> list[dict[str, Any]]:
    import nir
    import nirtorch
    import norse.torch as nt
    import torch
    from rockpool.nn.modules.torch import from_nir as rockpool_from_nir
    from snntorch.import_nir import import_from_nir

    from backends.nir.torch_nodes import node_map

    x = torch.from_numpy(stacked_input(nets, e))
    mixed = nets[-1:]
    xm = torch.from_numpy(stacked_input(mixed, e))

    def g(ns, **opts):
        return stack([bnir.export(n, **opts) for n in ns])

    def norse(ns, xx, **opts):
        graph = g(ns, **opts)
        return judge(ns, e, step(nt.from_nir(graph, dt=float(graph.metadata["dt"]),
                                             ignore_warnings=True), xx)[0])

    def snntorch(ns, xx, **opts):
        return judge(ns, e, step(import_from_nir(g(ns, **opts)), xx, state=False)[0])

    def nirt(ns, xx, dtype, **opts):
        graph = g(ns, **opts)
        module = nirtorch.nir_to_torch(graph, node_map(float(graph.metadata["dt"])),
                                       dtype=dtype)
        hidden = graph.metadata["neuroblimp_neurons"]
        h = 5 * len(ns)

        def spikes():
            z = np.zeros(h, dtype=bool)
            for k, idx in hidden.items():
                z[np.asarray(idx) if len(ns) == 1 else slice(None)] = \
                    getattr(module, k).z.numpy()[0]
            return z
        inp = xx.to(dtype)
        if opts.get("with_encoder"):
            inp = torch.from_numpy(e[:, None]).to(dtype)
        y, z = step(module, inp, probe=spikes)
        return judge(ns, e, z, y)

    def rockpool_li():
        li = nir.NIRGraph(nodes={"input": nir.Input(input_type={"input": np.array([2])}),
                                 "li": nir.LI(tau=np.array([0.4, 2.5]), r=np.ones(2),
                                              v_leak=np.zeros(2)),
                                 "output": nir.Output(output_type={"output": np.array([2])})},
                          edges=[("input", "li"), ("li", "output")], metadata={})
        y = rockpool_from_nir(li)(torch.ones(1, 1, 2))[0].detach().numpy().ravel()
        want = np.array([0.2 / 0.4, 0.2 / 2.5])   # Euler of dt = 0.2 from 0, input 1
        return f"runs, but y = {y.round(4).tolist()} where NIR's Euler step gives " \
               f"{want.tolist()} (tau cast to int, exp decay)"

    def nirtorch_affine():
        aff = nir.NIRGraph(nodes={"input": nir.Input(input_type={"input": np.array([1])}),
                                  "a": nir.Affine(weight=np.ones((1, 1)), bias=np.array([7.0])),
                                  "output": nir.Output(output_type={"output": np.array([1])})},
                           edges=[("input", "a"), ("a", "output")], metadata={})
        y = float(nirtorch.nir_to_torch(aff, {})(torch.zeros(1, 1))[0])
        return f"bias 7 gives y = {y:.4g} (default map leaves the bias unset); with " \
               "node_map's Affine: 7"

    split = {"decay_one": "split"}
    return [
        ("Norse 1.1", "default, --nir-core", "Linear, LIF", lambda: norse(nets, x, core=True)),
        ("Norse 1.1", "default (full graph)", "LI", lambda: norse(nets, x)),
        ("Norse 1.1", "--nir-core --nir-decay-one split", "IF, Linear join",
         lambda: norse(mixed, xm, core=True, **split)),
        ("snnTorch 1.0", "--nir-core --nir-dt 1e-4 --normalize-thresholds --nir-r tau/dt",
         "Linear, LIF", lambda: snntorch(nets, x, **SNNTORCH)),
        ("snnTorch 1.0", "--nir-core --nir-dt 1e-4 --normalize-thresholds (r = 1)", "LIF",
         lambda: snntorch(nets, x, core=True, nir_dt=1e-4, normalize_thresholds=True)),
        ("snnTorch 1.0", "--nir-core --nir-dt 1e-4", "LIF (per-neuron theta)",
         lambda: snntorch(nets, x, core=True, nir_dt=1e-4, nir_r="tau/dt")),
        ("snnTorch 1.0", "full graph, snnTorch options", "LI",
         lambda: snntorch(nets, x, **{**SNNTORCH, "core": False})),
        ("snnTorch 1.0", "snnTorch options + --nir-decay-one split", "IF",
         lambda: snntorch(mixed, xm, **SNNTORCH, **split)),
        ("nirtorch 2.6 + node_map, float32", "default", "Linear, LIF, LI",
         lambda: nirt(nets, x, torch.float32)),
        ("nirtorch 2.6 + node_map, float64", "default", "Linear, LIF, LI",
         lambda: nirt(nets, x, torch.float64)),
        ("nirtorch 2.6 + node_map, float64", "--nir-decay-one split", "IF, I, Linear join",
         lambda: nirt(mixed, xm, torch.float64, **split)),
        ("nirtorch 2.6 + node_map, float64", "--with-encoder", "Threshold, Affine, Scale",
         lambda: nirt(nets, x, torch.float64, with_encoder=True)),
        ("nirtorch 2.6 + node_map, float32", "--with-encoder", "Threshold, Affine, Scale",
         lambda: nirt(nets, x, torch.float32, with_encoder=True)),
        ("nirtorch 2.6, default map", "an Affine", "Affine", nirtorch_affine),
        ("rockpool 3.1", "default, --nir-core", "LIF",
         lambda: rockpool_from_nir(g(nets, core=True)) and "runs"),
        ("rockpool 3.1", "an LI graph", "LI", rockpool_li),
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nets", type=int, default=200)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    warnings.simplefilter("ignore")
    logging.disable(logging.WARNING)
    nets, e = networks(args.nets), errors(args.steps)
    out = []
    for peer, form, nodes, fn in rows(nets, e):
        t0 = time.perf_counter()
        try:
            result = fn()
        except Exception as exc:  # a peer's refusal is a result
            result = f"refused: {type(exc).__name__}: {str(exc).splitlines()[0][:90]}"
        out.append({"peer": peer, "graph": form, "nodes": nodes, "result": result,
                    "seconds": round(time.perf_counter() - t0, 2)})
    if args.json:
        print(json.dumps({"nets": len(nets), "steps": args.steps, "rows": out}, indent=1))
        return 0
    print(f"{len(nets)} networks x {args.steps} steps\n")
    print("| peer | graph | node types | result |\n|---|---|---|---|")
    for r in out:
        print(f"| {r['peer']} | {r['graph']} | {r['nodes']} | {r['result']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
