"""NIR export/import: exact round trips through `nir.write`/`nir.read` for every export form,
version-1 files still read, the importer's grammar and its one-line refusals, and the graph
stepped from NIR's own definitions against the reference (snnir/SPEC.md, NIR mapping)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import make_net, run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import snnir
from nbcore.errors import UserError
from snnir import reference
from snnir.nodes import PAPER_EDGES

nir = pytest.importorskip("nir")
pytest.importorskip("h5py")

from backends import nir as bnir  # noqa: E402
from backends.nir.mapping import NO_LEAK, below_f32, input_spikes, leaky_node, tau_to_decay  # noqa: E402
from backends.nir.simulate import NIRSimulator  # noqa: E402

DATA = Path(__file__).parent / "data"
#: Bound of the NIR simulation against the reference before any near tie (SPEC, NIR mapping).
U_TOL = 1e-9
#: Ties: a voltage within one float32 ulp of theta (the band where `>` and `>=` differ).
TIE = 2.0**-23
FORMS = [{}, {"with_encoder": True}, {"decay_one": "split"},
         {"decay_one": "split", "with_encoder": True},
         {"nir_dt": 1e-4, "normalize_thresholds": True, "nir_r": "tau/dt"}]


def genomes(kind: str) -> st.SearchStrategy[np.ndarray]:
    """Genomes over the search domain, bounds included (tau = 0 and 1, alpha = 0, ...)."""
    lay = snnir.layout(kind)
    return st.tuples(*[st.floats(float(lo), float(hi), allow_nan=False)
                       for lo, hi in zip(lay.low, lay.high)]).map(np.array)


def errors_for(seed: int, n: int = 1000) -> np.ndarray:
    rng = np.random.default_rng(seed)
    e = rng.normal(0.0, 0.6, n)
    e[::37] = 0.1          # exactly on an edge
    e[5::41] = -0.4
    return e


def roundtrip(net: snnir.Network, tmp_path, **opts) -> snnir.Network:
    path = tmp_path / "net.nir"
    bnir.write_target(net, path, **opts)
    return bnir.import_(nir.read(path))


@settings(max_examples=20, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(form=st.sampled_from(range(len(FORMS))), data=st.data())
def test_export_read_import_is_the_same_ir(tmp_path, form: int, data: st.DataObject) -> None:
    net = snnir.from_genome("snn", data.draw(genomes("snn")))
    again = roundtrip(net, tmp_path, **FORMS[form])
    assert again == net and again.dt == net.dt and again.u_max == net.u_max
    assert np.array_equal(snnir.to_genome(again), snnir.to_genome(net))


def test_ann_is_refused_unless_asked(tmp_path) -> None:
    net = make_net("ann")
    with pytest.raises(UserError, match="no tanh node"):
        bnir.export(net)
    assert roundtrip(net, tmp_path, ann_affine_metadata=True) == net


@pytest.mark.parametrize("kind", ["snn", "ann"])
def test_version_1_files_still_import(kind: str) -> None:
    """Files written by the version-1 exporter (stored before the format changed)."""
    g = nir.read(DATA / f"v1_{kind}.nir")
    assert g.metadata["neuroblimp_version"] == 1
    assert bnir.import_(g) == snnir.load(DATA / f"v1_{kind}.json")


def test_default_graph_shape_and_metadata() -> None:
    net = make_net("snn", seed=3)
    g = bnir.export(net, nir_dt=0.05)
    assert [type(n).__name__ for n in g.nodes.values()] == \
        ["Input", "LIF", "Linear", "LI", "Linear", "Output"]
    assert set(g.edges) == {("input", "synapses"), ("synapses", "lif"), ("lif", "trace"),
                            ("trace", "readout"), ("readout", "output")}
    m = g.metadata
    assert m["neuroblimp_version"] == 2 and m["dt"] == 0.05
    assert m["neuroblimp_export"]["control_dt"] == net.dt
    assert np.array_equal(m["encoder_edges"], net.nodes[0].edges)
    lif = g.nodes["lif"]
    assert np.all(lif.r == 1.0) and np.all(lif.v_reset == 0) and np.all(lif.v_leak == 0)
    # float32-exact thresholds; the float64-exact one in metadata
    assert np.array_equal(lif.v_threshold, below_f32(net.nodes[1].theta))
    assert np.array_equal(lif.metadata["neuroblimp_v_threshold_f64"],
                          np.nextafter(net.nodes[1].theta, -np.inf))


@given(theta=st.floats(1e-3, 10.0), v=st.floats(float(np.float32(1e-3)), 10.0, width=32))
def test_float32_thresholds_are_exact(theta: float, v: float) -> None:
    """For every float32 v: v > below_f32(theta) exactly when v >= theta."""
    t = float(below_f32(theta))
    assert np.float32(t) == t
    assert (np.float32(v) > np.float32(t)) == (v >= theta)


def test_normalized_thresholds() -> None:
    net = make_net("snn", seed=5)
    g = bnir.export(net, normalize_thresholds=True)
    lif = net.nodes[1]
    assert np.all(g.nodes["lif"].v_threshold == below_f32(1.0))
    gain = g.nodes["lif"].tau ** -1 * net.dt
    np.testing.assert_allclose(g.nodes["synapses"].weight * gain[:, None],
                               lif.alpha_v[:, None] * lif.weights / lif.theta[:, None],
                               rtol=1e-15)


def test_split_writes_if_and_i_for_decay_one() -> None:
    net = snnir.snn(make_net("snn").nodes[1].weights, [0.5] * 5, [1.0, 0.2, 1.0, 0.0, 0.5],
                    [1.0] * 5, [0.3, 1.0, 1.0, 0.0, 0.2], [1.0] * 5, [1.0] * 5)
    g = bnir.export(net, decay_one="split")
    kinds = {k: type(n).__name__ for k, n in g.nodes.items()}
    assert kinds["hidden_if_i"] == "IF" and kinds["trace_if_i"] == "I"
    assert kinds["hidden_lif_li"] == "LIF" and kinds["trace_lif_li"] == "LI"
    assert g.nodes["hidden_if_i"].r[0] * net.dt == 1.0
    assert {tuple(v) for v in g.metadata["neuroblimp_neurons"].values()} == \
        {(0,), (1,), (2,), (3, 4)}
    f = bnir.export(net)            # finite: one LIF, tau = dt * 2^60 where the decay is 1
    assert f.nodes["lif"].tau[0] == net.dt * NO_LEAK


def test_meta_and_dt_travel(tmp_path) -> None:
    net = snnir.snn(*[make_net("snn").nodes[1].weights] +
                    [np.full(5, 0.5)] * 5 + [np.ones(5)], dt=0.1, meta={"name": "x", "fit": 0.3})
    again = roundtrip(net, tmp_path, nir_dt=1e-4)
    assert again == net and again.dt == 0.1 and again.meta == {"name": "x", "fit": 0.3}


def _pre_reset_margin(net: snnir.Network, errors: np.ndarray) -> np.ndarray:
    """Per step, min_i |v_i - theta_i| / theta_i before the reset (the reference)."""
    p = reference.snn_params([net])
    s = reference.SNNState(np.zeros((1, p.theta.shape[1])), np.zeros((1, p.theta.shape[1])))
    out = []
    for e in errors:
        j = reference.encode(p.edges, np.array([e]))
        w_j = np.take_along_axis(p.w, j[:, None, None], axis=2)[:, :, 0]
        v = p.tau_v * s.v + p.alpha_v * w_j
        out.append(float(np.min(np.abs(v - p.theta) / p.theta)))
        _, s, _ = reference.snn_step(p, s, np.array([e]))
    return np.array(out)


def check_against_reference(net: snnir.Network, errors: np.ndarray, **opts) -> int:
    """Compare until the first spike that differs, which must be a near tie; steps compared."""
    ref = reference.compile(net).run_record(errors)
    sim = bnir.compile(net, **opts).run_record(errors)
    n = errors.shape[0]
    if net.kind == "snn":
        diff = np.flatnonzero(np.any(ref["spikes"] != sim["spikes"], axis=1))
        if diff.size:
            n = int(diff[0])
            assert _pre_reset_margin(net, errors)[n] < TIE, f"spikes differ at step {n}"
    np.testing.assert_allclose(sim["u"][:n], ref["u"][:n], rtol=0, atol=U_TOL)
    return n


@settings(max_examples=12, deadline=None)
@given(form=st.sampled_from(range(len(FORMS))), data=st.data(), seed=st.integers(0, 2**16))
def test_nir_simulation_matches_reference(form: int, data: st.DataObject, seed: int) -> None:
    net = snnir.from_genome("snn", data.draw(genomes("snn")))
    check_against_reference(net, errors_for(seed, 400), **FORMS[form])


@pytest.mark.parametrize("opts", [{"core": True}, {"core": True, "decay_one": "split"}])
def test_core_graph_steps_the_hidden_spikes(opts) -> None:
    net = snnir.snn(make_net("snn", 6).nodes[1].weights, [0.3] * 5, [1.0, 0.2, 1.0, 0.0, 0.5],
                    [1.0] * 5, [0.5] * 5, [1.0] * 5, [1.0] * 5)
    e = errors_for(6, 300)
    sim = bnir.compile(net, **opts)
    z = []
    for s in input_spikes(e, PAPER_EDGES, dtype=np.float64):
        out = sim.step_input(s)
        assert np.array_equal(out.astype(bool), sim.last_spikes)
        z.append(sim.last_spikes)
    np.testing.assert_array_equal(np.array(z), reference.compile(net).run_record(e)["spikes"])
    with pytest.raises(UserError, match="spiking core"):
        sim.step(0.0)


def test_ann_simulation_matches_reference() -> None:
    check_against_reference(make_net("ann", seed=2), errors_for(2))


def test_nir_simulation_of_the_file(tmp_path) -> None:
    """The graph read back from disk steps like the one exported (and like the reference)."""
    net = make_net("snn", seed=4)
    path = tmp_path / "n.nir"
    bnir.write_target(net, path)
    e = errors_for(1, 1500)
    u_file = NIRSimulator(nir.read(path)).run(e)
    np.testing.assert_allclose(u_file, reference.compile(net).run(e), rtol=0, atol=U_TOL)
    np.testing.assert_array_equal(u_file, bnir.compile(net).run(e))


@pytest.mark.parametrize("opts", [{}, {"with_encoder": True}, {"normalize_thresholds": True}])
def test_threshold_and_encoder_are_exact_at_equality(opts) -> None:
    # tau_v = 0, alpha_v = 1, w = theta: v == theta exactly, and snnir spikes (>=).
    w = np.full((1, 10), 0.5)
    net = snnir.snn(w, [0.5], [0.0], [1.0], [0.5], [1.0], [1.0])
    e = np.array([-1.0, -0.4, 0.0, 0.1, 0.4, 0.39999999999999997])
    ref = reference.compile(net).run_record(e)
    sim = bnir.compile(net, **opts).run_record(e)
    assert ref["spikes"].all()
    np.testing.assert_array_equal(sim["spikes"], ref["spikes"])
    np.testing.assert_array_equal(sim["u"], ref["u"])


def test_input_spikes() -> None:
    e = np.array([-1.0, -0.4, 0.0, 0.39999999999999997, 0.4, 7.0])
    s = input_spikes(e, PAPER_EDGES)
    assert s.dtype == np.float32 and s.shape == (6, 10) and np.all(s.sum(axis=1) == 1)
    assert list(np.argmax(s, axis=1)) == [0, 1, 5, 8, 9, 9]
    net = make_net("snn")
    assert np.array_equal(input_spikes(e, bnir.export(net)), s)
    with pytest.raises(ValueError):
        input_spikes([np.nan], PAPER_EDGES)


def test_time_constants() -> None:
    dt = 0.2
    decay = np.array([0.0, 0.5, 0.9, 1.0 - 2**-53, 1.0])
    for mode in ("1", "tau/dt"):
        tau, r, g = leaky_node(decay, dt, mode)
        assert np.all(np.isfinite(tau)) and tau[0] == dt and tau[-1] == dt * NO_LEAK
        back, gain = tau_to_decay(tau, r, dt)
        np.testing.assert_allclose(back, decay, rtol=0, atol=1e-15)
        assert back[0] == 0.0 and back[-1] == 1.0
        np.testing.assert_allclose(gain, g, rtol=0, atol=0)
        if mode == "1":
            assert np.all(r == 1) and gain[-1] == 2.0**-60
        else:
            np.testing.assert_allclose(gain, 1.0, rtol=0, atol=1e-15)


def test_import_without_metadata_is_equivalent() -> None:
    """A graph without the exact network imports from its NIR parameters: the same dynamics."""
    net = make_net("snn", seed=2)
    for opts in ({}, {"decay_one": "split", "with_encoder": True}):
        g = bnir.export(net, **opts)
        g.metadata = {k: v for k, v in g.metadata.items()
                      if k in ("dt", "encoder_edges", "u_max")}
        back = bnir.import_(g)
        e = errors_for(3)
        np.testing.assert_allclose(reference.compile(back).run(e), reference.compile(net).run(e),
                                   rtol=0, atol=1e-9)
    np.testing.assert_allclose(back.nodes[1].tau_v, net.nodes[1].tau_v, rtol=0, atol=1e-15)


def test_edited_graph_uses_the_nir_parameters() -> None:
    net = make_net("snn", seed=2)
    g = bnir.export(net)
    g.nodes["lif"].tau = g.nodes["lif"].tau * 2.0   # edited in a NIR tool: metadata is stale
    back = bnir.import_(g)
    want = 1.0 - net.dt / (g.nodes["lif"].tau)
    np.testing.assert_allclose(back.nodes[1].tau_v, want, rtol=0, atol=1e-15)


def _peer_graph(hidden=None, trace=None, *, syn=None, extra=None) -> object:
    """Input(3) -> synapses -> hidden -> trace -> readout -> Output, as a peer writes it."""
    h = 2
    nodes = {"input": nir.Input(input_type={"input": np.array([3])}),
             "fc": syn if syn is not None else nir.Affine(weight=np.ones((h, 3)),
                                                          bias=np.zeros(h)),
             "lif": hidden if hidden is not None else nir.LIF(
                 tau=np.full(h, 0.5), r=np.ones(h), v_leak=np.zeros(h),
                 v_threshold=np.ones(h), v_reset=np.zeros(h)),
             "li": trace if trace is not None else nir.LI(tau=np.full(h, 0.4), r=np.ones(h),
                                                          v_leak=np.zeros(h)),
             "out_fc": nir.Linear(weight=np.ones((1, h))),
             "output": nir.Output(output_type={"output": np.array([1])})}
    edges = [("input", "fc"), ("fc", "lif"), ("lif", "li"), ("li", "out_fc"),
             ("out_fc", "output")]
    for name, node, after in extra or []:
        nodes[name] = node
        edges = [(a, name if b == after[1] and a == after[0] else b) for a, b in edges] + \
            [(name, after[1])]
    return nir.NIRGraph(nodes=nodes, edges=edges, metadata={})


def test_peer_graphs_import() -> None:
    """Affine with bias 0, IF, I and an optional Scale import."""
    net = bnir.import_(_peer_graph(), dt=0.1, edges=[0.0, 1.0])
    assert np.allclose(net.nodes[1].tau_v, 0.8) and np.allclose(net.nodes[2].tau_t, 0.75)
    assert np.allclose(net.nodes[1].alpha_v, 0.2) and np.allclose(net.nodes[2].alpha_t, 0.25)
    assert np.all(net.nodes[1].theta == np.nextafter(1.0, np.inf))
    g = _peer_graph(nir.IF(r=np.full(2, 10.0), v_threshold=np.ones(2)), nir.I(r=np.ones(2)),
                    extra=[("gain", nir.Scale(scale=np.array([2.0, 3.0])), ("lif", "li"))])
    net = bnir.import_(g, dt=0.1, edges=[0.0, 1.0])
    assert np.all(net.nodes[1].tau_v == 1) and np.allclose(net.nodes[1].alpha_v, 1.0)
    assert np.all(net.nodes[2].tau_t == 1) and np.allclose(net.nodes[2].alpha_t, [0.2, 0.3])


@pytest.mark.parametrize("graph, match", [
    (lambda: _peer_graph(nir.CubaLIF(tau_syn=np.ones(2), tau_mem=np.ones(2), r=np.ones(2),
                                     v_leak=np.zeros(2), v_threshold=np.ones(2))),
     "node 'lif' \\(CubaLIF\\)"),
    (lambda: _peer_graph(nir.LIF(tau=np.ones(2), r=np.ones(2), v_leak=np.zeros(2),
                                 v_threshold=np.ones(2), v_reset=np.full(2, 0.1))),
     "node 'lif' \\(LIF\\).*v_reset"),
    (lambda: _peer_graph(nir.LIF(tau=np.full(2, 0.05), r=np.ones(2), v_leak=np.zeros(2),
                                 v_threshold=np.ones(2))), "node 'lif'.*unstable Euler step"),
    (lambda: _peer_graph(trace=nir.LI(tau=np.full(2, 0.05), r=np.ones(2), v_leak=np.zeros(2))),
     "node 'li'.*unstable Euler step"),
    (lambda: _peer_graph(syn=nir.Affine(weight=np.ones((2, 3)), bias=np.ones(2))),
     "node 'fc' \\(Affine\\).*nonzero bias"),
    (lambda: _peer_graph(trace=nir.Linear(weight=np.eye(2))), "node 'li' \\(Linear\\).*trace"),
])
def test_other_graphs_are_refused_naming_the_node(graph, match) -> None:
    with pytest.raises(UserError, match=match):
        bnir.import_(graph(), dt=0.1, edges=[0.0, 1.0])


def test_plain_affine_chain_is_not_an_ann() -> None:
    """No tanh is inserted: an Affine -> Affine chain without metadata is refused."""
    g = bnir.export(make_net("ann"), ann_affine_metadata=True)
    for node in g.nodes.values():
        node.metadata = {}
    with pytest.raises(UserError, match="node 'layer1' \\(Affine\\)"):
        bnir.import_(g)
    del g.metadata["kind"]
    with pytest.raises(UserError, match="node 'layer1' \\(Affine\\).*bias"):
        bnir.import_(g)


def test_edges_come_from_metadata_or_the_caller() -> None:
    with pytest.raises(UserError, match="--edges"):
        bnir.import_(_peer_graph(), dt=0.1)
    with pytest.raises(UserError, match="1 encoder edges for 3 inputs"):
        bnir.import_(_peer_graph(), dt=0.1, edges=[0.0])


def test_core_graph_is_refused() -> None:
    with pytest.raises(UserError, match="node 'output' \\(Output\\).*spiking core"):
        bnir.import_(bnir.export(make_net("snn"), core=True))


def test_pid_is_refused() -> None:
    with pytest.raises(UserError, match="NIR has no primitive for a PID"):
        bnir.export(make_net("pid"))


def test_missing_dt_asks_for_it() -> None:
    g = bnir.export(make_net("ann"), ann_affine_metadata=True)
    del g.metadata["dt"]
    with pytest.raises(UserError, match="--dt"):
        bnir.import_(g)
    assert bnir.import_(g, dt=0.2) == make_net("ann")


def test_cli_round_trip(tmp_path) -> None:
    src = tmp_path / "snn.json"
    snnir.save(make_net("snn", seed=9), src)
    out = tmp_path / "n.nir"
    r = run_cli("compile", str(src), "--target", "nir", "-o", str(out), "--nir-dt", "1e-4",
                "--normalize-thresholds", "--nir-r", "tau/dt", "--json")
    assert r.returncode == 0, r.stderr
    assert nir.read(out).metadata["dt"] == 1e-4
    r = run_cli("ir", "from-nir", str(out), "-o", str(tmp_path / "back.json"))
    assert r.returncode == 0, r.stderr
    assert snnir.load(tmp_path / "back.json") == snnir.load(src)
    (tmp_path / "bad.nir").write_text("not hdf5")
    r = run_cli("ir", "from-nir", str(tmp_path / "bad.nir"), "-o", str(tmp_path / "x.json"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1


def test_cli_refusals_are_one_line(tmp_path) -> None:
    src, ann = tmp_path / "snn.json", tmp_path / "ann.json"
    snnir.save(make_net("snn"), src)
    snnir.save(make_net("ann"), ann)
    for args in (["--target", "c", "--with-encoder"], ["--target", "lava", "--nir-dt", "0.1"],
                 ["--target", "nir", "--nir-dt", "-1"]):
        r = run_cli("compile", str(src), *args, "-o", str(tmp_path / "x"))
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = run_cli("compile", str(ann), "--target", "nir", "-o", str(tmp_path / "a.nir"))
    assert r.returncode == 2 and "--ann-affine-metadata" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = run_cli("compile", str(ann), "--target", "nir", "--ann-affine-metadata",
                "-o", str(tmp_path / "a.nir"))
    assert r.returncode == 0, r.stderr


def test_cli_edges_for_a_peer_graph(tmp_path) -> None:
    path = tmp_path / "peer.nir"
    nir.write(path, _peer_graph())
    r = run_cli("ir", "from-nir", str(path), "-o", str(tmp_path / "p.json"), "--dt", "0.1")
    assert r.returncode == 2 and "--edges" in r.stderr
    r = run_cli("ir", "from-nir", str(path), "-o", str(tmp_path / "p.json"), "--dt", "0.1",
                "--edges", "0,1")
    assert r.returncode == 0, r.stderr
    assert snnir.load(tmp_path / "p.json").sizes == {"inputs": 3, "hidden": 2, "outputs": 1}
