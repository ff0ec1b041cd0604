"""The exported graphs run in NIR peers (snnTorch 1.0, Norse 1.1, nirtorch 2.6, rockpool 3.1)
as docs/NIR_PEERS.md says, with exactly the calls it gives; peer-built networks import here.

200 random networks (seeded, `snnir.genome`) plus fixed cases run side by side as one stacked
graph per peer, 1000 steps of errors in +-2 m; hidden spikes must be the reference's except at
counted ties, the readout y within the stated tolerance (snnir/SPEC.md, section 11)."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from peer_util import check_readout, check_spikes, errors_pm2, peer

import snnir
from snnir.genome import layout, random_genomes
from snnir.nodes import PAPER_EDGES

peer("nir")
peer("h5py")

from backends import nir as bnir  # noqa: E402
from backends.nir.peers import forced_reference, stack, stacked_input  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore")
STEPS = 1000
#: The export options each peer is documented with (docs/NIR_PEERS.md).
NORSE = {"core": True}
SNNTORCH = {"core": True, "nir_dt": 1e-4, "normalize_thresholds": True, "nir_r": "tau/dt"}


def fixed_nets() -> list[snnir.Network]:
    """Decays exactly 0 and 1, both in one layer, alpha_t = 0, per-neuron theta, theta reached
    exactly (float32 numbers, so the equality is exact in every precision)."""
    base = snnir.from_genome("snn", random_genomes(layout("snn"), 1,
                                                   np.random.default_rng(7))[0])
    lif, tr, out = base.nodes[1], base.nodes[2], base.nodes[3]
    w, th, tv, av = lif.weights.copy(), lif.theta.copy(), lif.tau_v.copy(), lif.alpha_v.copy()
    tt, at = tr.tau_t.copy(), tr.alpha_t.copy()

    def net(**kw: np.ndarray) -> snnir.Network:
        p = {"w": w, "th": th, "tv": tv, "av": av, "tt": tt, "at": at, **kw}
        return snnir.snn(p["w"], p["th"], p["tv"], p["av"], p["tt"], p["at"], out.weights)

    exact_w = w.copy()
    exact_w[0], exact_w[1] = 0.5, 0.25
    return [net(tv=np.zeros(5), tt=np.zeros(5)), net(tv=np.ones(5), tt=np.ones(5)),
            mixed_net(), net(at=np.zeros(5)),
            net(th=np.array([0.001, 0.01, 0.2, 0.7, 1.0])),
            net(w=exact_w, th=np.array([0.5, 0.25, *th[2:]]),
                tv=np.array([0.0, 0.0, *tv[2:]]), av=np.array([1.0, 1.0, *av[2:]]))]


def mixed_net() -> snnir.Network:
    """Decays 0, 1 and between in one layer, for the hidden neurons and the traces."""
    base = snnir.from_genome("snn", random_genomes(layout("snn"), 1,
                                                   np.random.default_rng(8))[0])
    lif, tr, out = base.nodes[1], base.nodes[2], base.nodes[3]
    return snnir.snn(lif.weights, lif.theta, [0.0, 1.0, 0.5, 1.0, 0.3], lif.alpha_v,
                     [1.0, 0.0, 1.0, 0.7, 0.0], tr.alpha_t, out.weights)


@pytest.fixture(scope="module", autouse=True)
def peer_env():
    """One torch thread: a step is a few small ops, and on a loaded machine idle OpenMP
    threads cost milliseconds per op (measured: 10.7 s against 1.5 s for 1000 steps). The
    peers log warnings on every import of a graph: the root logger is quieted meanwhile."""
    torch = peer("torch")
    n, root = torch.get_num_threads(), logging.getLogger()
    level = root.level
    torch.set_num_threads(1)
    root.setLevel(logging.ERROR)
    yield
    torch.set_num_threads(n)
    root.setLevel(level)


@pytest.fixture(scope="module")
def case() -> tuple[list[snnir.Network], np.ndarray]:
    genomes = random_genomes(layout("snn"), 200, np.random.default_rng(15))
    return [snnir.from_genome("snn", g) for g in genomes] + fixed_nets(), errors_pm2(1, STEPS)


def step_all(module, x, *, state: bool = True, probe=None) -> tuple[np.ndarray, np.ndarray]:
    """Step a peer module over x (T, N), one call per step; its outputs and probe() per step."""
    torch = peer("torch")
    outs, probes, s = [], [], None
    with torch.no_grad():
        for k in range(x.shape[0]):
            if state:
                o, s = module(x[k:k + 1], s)
            else:
                o, _ = module(x[k:k + 1])
            outs.append(o.numpy()[0].copy())
            if probe is not None:
                probes.append(probe())
    return np.array(outs), np.array(probes)


def test_norse_runs_the_spiking_core(case) -> None:
    torch, norse = peer("torch"), peer("norse.torch")
    nets, e = case
    graph = stack([bnir.export(n, **NORSE) for n in nets])
    module = norse.from_nir(graph, dt=float(graph.metadata["dt"]))
    z, _ = step_all(module, torch.from_numpy(stacked_input(nets, e)))
    ref = check_spikes(nets, e, z)
    assert ref["ties"] == 0            # measured: no tie in 208 000 network-steps


def test_snntorch_runs_the_spiking_core(case) -> None:
    torch, _ = peer("torch"), peer("snntorch")
    from snntorch.import_nir import import_from_nir

    nets, e = case
    graph = stack([bnir.export(n, **SNNTORCH) for n in nets])
    module = import_from_nir(graph)
    z, _ = step_all(module, torch.from_numpy(stacked_input(nets, e)), state=False)
    ref = check_spikes(nets, e, z)
    assert ref["ties"] == 0


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_nirtorch_runs_the_full_graph(case, precision: str) -> None:
    torch, nirtorch = peer("torch"), peer("nirtorch")
    from backends.nir.torch_nodes import node_map

    nets, e = case
    graph = stack([bnir.export(n) for n in nets])
    dtype = getattr(torch, precision)
    module = nirtorch.nir_to_torch(graph, node_map(float(graph.metadata["dt"])), dtype=dtype)
    x = torch.from_numpy(stacked_input(nets, e)).to(dtype)
    y, z = step_all(module, x, probe=lambda: module.lif.z.numpy()[0].copy())
    ref = check_spikes(nets, e, z)
    check_readout(ref, y, 1e-5 if precision == "float32" else 1e-9)


def _run_split(name: str, net: snnir.Network, e: np.ndarray):
    """The split graph of `net` in peer `name`: (spikes, y or None)."""
    torch = peer("torch")
    x = torch.from_numpy(bnir.input_spikes(e, net.nodes[0].edges))
    if name == "norse":
        graph = bnir.export(net, core=True, decay_one="split")
        module = peer("norse.torch").from_nir(graph, dt=float(graph.metadata["dt"]),
                                              ignore_warnings=True)
        return step_all(module, x)[0], None
    if name == "snntorch":
        peer("snntorch")
        from snntorch.import_nir import import_from_nir

        return step_all(import_from_nir(bnir.export(net, decay_one="split", **{
            **SNNTORCH, "core": True})), x, state=False)[0], None
    from backends.nir.torch_nodes import node_map

    graph = bnir.export(net, decay_one="split")
    module = peer("nirtorch").nir_to_torch(graph, node_map(float(graph.metadata["dt"])),
                                           dtype=torch.float64)
    hidden = graph.metadata["neuroblimp_neurons"]

    def spikes() -> np.ndarray:
        z = np.zeros(5, dtype=bool)
        for k, idx in hidden.items():
            z[idx] = getattr(module, k).z.numpy()[0]
        return z
    y, z = step_all(module, x.double(), probe=spikes)
    return z, y


def test_split_decay_one_in_each_peer() -> None:
    """IF/I branches (`--nir-decay-one split`): nirtorch runs them; Norse's from_nir keeps one
    input of a node with two (a branch is lost); snnTorch refuses IF with r != 1."""
    net, e = mixed_net(), errors_pm2(2, 300)
    z, y = _run_split("nirtorch", net, e)
    check_readout(check_spikes([net], e, z), y, 1e-9)
    z, _ = _run_split("norse", net, e)
    assert forced_reference([net], e, z)["mismatch"] is not None
    with pytest.raises(AssertionError, match="r != 1"):
        _run_split("snntorch", net, e)


def test_peers_refuse_what_they_cannot_map() -> None:
    """Measured limits the docs state: snnTorch has no LI, rockpool reads a LIF field nir.LIF
    lacks (`tau_mem`), nirtorch's own Affine leaves the bias unset."""
    torch = peer("torch")
    net = mixed_net()
    peer("snntorch")
    from snntorch.import_nir import import_from_nir

    with pytest.raises(ValueError, match="LI"):
        import_from_nir(bnir.export(net, **{**SNNTORCH, "core": False}))
    rockpool = peer("rockpool.nn.modules.torch")
    with pytest.raises(AttributeError, match="tau_mem"):
        rockpool.from_nir(bnir.export(net, core=True))
    nirtorch = peer("nirtorch")
    import nir

    g = nir.NIRGraph(nodes={"input": nir.Input(input_type={"input": np.array([1])}),
                            "a": nir.Affine(weight=np.ones((1, 1)), bias=np.array([7.0])),
                            "output": nir.Output(output_type={"output": np.array([1])})},
                     edges=[("input", "a"), ("a", "output")], metadata={})
    plain = nirtorch.nir_to_torch(g, {})(torch.zeros(1, 1))[0]
    from backends.nir.torch_nodes import node_map

    fixed = nirtorch.nir_to_torch(g, node_map(0.2))(torch.zeros(1, 1))[0]
    assert float(fixed) == 7.0 and float(plain) != 7.0


def _norse_net(h: int, n: int, dt: float):
    torch, nt = peer("torch"), peer("norse.torch")
    torch.manual_seed(0)
    lin, ro = torch.nn.Linear(n, h, bias=False), torch.nn.Linear(h, 1, bias=False)
    lif = nt.LIFBoxCell(nt.LIFBoxParameters(
        tau_mem_inv=torch.tensor([50.0, 20.0, 100.0, 10.0, 40.0]),
        v_th=torch.tensor([0.05, 0.1, 0.02, 0.2, 0.08]), v_leak=torch.zeros(h)), dt=dt)
    li = nt.LIBoxCell(nt.LIBoxParameters(tau_mem_inv=torch.tensor([20.0, 5.0, 50.0, 10.0, 8.0]),
                                         v_leak=torch.zeros(h)), dt=dt)
    return nt.SequentialState(lin, lif, li, ro), (lin, lif, li, ro)


def test_norse_built_network_imports_and_runs_here() -> None:
    torch, nt = peer("torch"), peer("norse.torch")
    dt, e = 0.005, errors_pm2(3, STEPS)
    model, (lin, lif, li, ro) = _norse_net(5, 10, dt)
    graph = nt.to_nir(model, torch.zeros(1, 10), dt=1.0)   # dt=1: tau = 1/tau_mem_inv
    net = bnir.import_(graph, dt=dt, edges=PAPER_EDGES)
    x = torch.from_numpy(bnir.input_spikes(e, PAPER_EDGES))
    zs, ys, s1, s2 = [], [], None, None
    with torch.no_grad():
        for k in range(STEPS):
            z, s1 = lif(lin(x[k:k + 1]), s1)
            v, s2 = li(z, s2)
            zs.append(z.numpy()[0])
            ys.append(ro(v).numpy()[0])
    ref = check_spikes([net], e, np.array(zs))
    assert ref["steps"] == STEPS and np.array(zs).any()
    check_readout(ref, np.array(ys), 1e-5)


def _snntorch_graph(reset: str):
    torch, snn = peer("torch"), peer("snntorch")
    from snntorch.export_nir import export_to_nir

    torch.manual_seed(1)
    lin = torch.nn.Linear(10, 5, bias=False)
    leaky = snn.Leaky(beta=torch.tensor([0.0, 0.5, 0.9, 0.99, 0.7]),
                      threshold=torch.full((5,), 0.3), reset_mechanism=reset, init_hidden=True)
    graph = export_to_nir(torch.nn.Sequential(lin, leaky), torch.zeros(1, 10), ignore_dims=[0])
    return graph, lin, leaky


def _with_readout(graph, w_out: np.ndarray):
    """A spiking core plus an LI trace and a Linear readout (nir's own API)."""
    import nir

    out = next(k for k, v in graph.nodes.items() if isinstance(v, nir.Output))
    last = next(a for a, b in graph.edges if b == out)
    h = w_out.shape[0]
    nodes = {k: v for k, v in graph.nodes.items() if k != out}
    nodes.update({"trace": nir.LI(tau=np.full(h, 5e-4), r=np.ones(h), v_leak=np.zeros(h)),
                  "readout": nir.Linear(weight=w_out[None, :]),
                  "output": nir.Output(output_type={"output": np.array([1])})})
    edges = [(a, b) for a, b in graph.edges if b != out] + [
        (last, "trace"), ("trace", "readout"), ("readout", "output")]
    return nir.NIRGraph(nodes=nodes, edges=edges, metadata={})


@pytest.mark.parametrize("reset", ["zero", "subtract"])
def test_snntorch_built_network_imports_and_runs_here(reset: str) -> None:
    """reset "zero" is what snnTorch's NIR LIF states (v_reset = 0); its default "subtract"
    exports the same graph but runs differently."""
    torch = peer("torch")
    from nbcore.errors import UserError

    graph, lin, leaky = _snntorch_graph(reset)
    with pytest.raises(UserError, match="node 'output' .*spiking core"):
        bnir.import_(graph, dt=1e-4, edges=PAPER_EDGES)
    net = bnir.import_(_with_readout(graph, np.ones(5)), dt=1e-4, edges=PAPER_EDGES)
    e = errors_pm2(4, STEPS)
    x = torch.from_numpy(bnir.input_spikes(e, PAPER_EDGES))
    with torch.no_grad():
        z = np.array([leaky(lin(x[k:k + 1])).numpy()[0] for k in range(STEPS)])
    ref = forced_reference([net], e, z)
    if reset == "zero":
        assert ref["mismatch"] is None and ref["ties"] == 0 and z.any()
    else:
        assert ref["mismatch"] is not None


def test_missing_peer_fails_under_ci(monkeypatch) -> None:
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="missing under CI"):
        peer("no_such_nir_peer")
    monkeypatch.delenv("CI")
    with pytest.raises(pytest.skip.Exception):
        peer("no_such_nir_peer")
