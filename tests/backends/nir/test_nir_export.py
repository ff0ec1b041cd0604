"""NIR export/import: exact round trips through `nir.write`/`nir.read`, and the exported graph,
stepped from NIR's own definitions, against the reference (snnir/SPEC.md, NIR mapping)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import make_net, run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import snnir
from nbcore.errors import UserError
from snnir import reference

nir = pytest.importorskip("nir")
pytest.importorskip("h5py")

from backends import nir as bnir  # noqa: E402
from backends.nir.mapping import NO_LEAK, decay_to_tau, tau_to_decay  # noqa: E402
from backends.nir.simulate import NIRSimulator  # noqa: E402

#: Bound of the NIR simulation against the reference before any near tie (SPEC, NIR mapping).
U_TOL = 1e-9
#: A voltage this close to its threshold (relative) is a tie that rounding may decide.
TIE = 1e-9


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


def roundtrip(net: snnir.Network, tmp_path) -> snnir.Network:
    path = tmp_path / "net.nir"
    bnir.write_target(net, path)
    return bnir.import_(nir.read(path))


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(["snn", "ann"]), data=st.data())
def test_export_read_import_is_the_same_ir(tmp_path, kind: str, data: st.DataObject) -> None:
    net = snnir.from_genome(kind, data.draw(genomes(kind)))
    again = roundtrip(net, tmp_path)
    assert again == net
    assert again.dt == net.dt and again.u_max == net.u_max
    assert np.array_equal(snnir.to_genome(again), snnir.to_genome(net))


def test_meta_and_dt_travel(tmp_path) -> None:
    net = snnir.snn(*[make_net("snn").nodes[1].weights] +
                    [np.full(5, 0.5)] * 5 + [np.ones(5)], dt=0.1, meta={"name": "x", "fit": 0.3})
    again = roundtrip(net, tmp_path)
    assert again == net and again.dt == 0.1 and again.meta == {"name": "x", "fit": 0.3}


def _pre_reset_margin(net: snnir.Network, errors: np.ndarray) -> np.ndarray:
    """Per step, min_i |v_i - theta_i| / max(1, theta_i) before the reset (the reference)."""
    p = reference.snn_params([net])
    s = reference.SNNState(np.zeros((1, p.theta.shape[1])), np.zeros((1, p.theta.shape[1])))
    out = []
    for e in errors:
        j = reference.encode(p.edges, np.array([e]))
        w_j = np.take_along_axis(p.w, j[:, None, None], axis=2)[:, :, 0]
        v = p.tau_v * s.v + p.alpha_v * w_j
        out.append(float(np.min(np.abs(v - p.theta) / np.maximum(1.0, p.theta))))
        _, s, _ = reference.snn_step(p, s, np.array([e]))
    return np.array(out)


def check_against_reference(net: snnir.Network, errors: np.ndarray) -> int:
    """Compare until the first spike that differs, which must be a near tie; steps compared."""
    ref = reference.compile(net).run_record(errors)
    sim = NIRSimulator(nir_graph(net)).run_record(errors)
    n = errors.shape[0]
    if net.kind == "snn":
        diff = np.flatnonzero(np.any(ref["spikes"] != sim["spikes"], axis=1))
        if diff.size:
            n = int(diff[0])
            assert _pre_reset_margin(net, errors)[n] < TIE, f"spikes differ at step {n}"
    np.testing.assert_allclose(sim["u"][:n], ref["u"][:n], rtol=0, atol=U_TOL)
    return n


def nir_graph(net: snnir.Network):
    return bnir.export(net)


@settings(max_examples=30, deadline=None)
@given(kind=st.sampled_from(["snn", "ann"]), data=st.data(), seed=st.integers(0, 2**16))
def test_nir_simulation_matches_reference(kind: str, data: st.DataObject, seed: int) -> None:
    net = snnir.from_genome(kind, data.draw(genomes(kind)))
    check_against_reference(net, errors_for(seed))


def test_nir_simulation_of_the_file(tmp_path) -> None:
    """The graph read back from disk steps like the one exported (and like the reference)."""
    net = make_net("snn", seed=4)
    path = tmp_path / "n.nir"
    bnir.write_target(net, path)
    e = errors_for(1, 1500)
    u_file = NIRSimulator(nir.read(path)).run(e)
    np.testing.assert_allclose(u_file, reference.compile(net).run(e), rtol=0, atol=U_TOL)
    np.testing.assert_array_equal(u_file, bnir.compile(net).run(e))


def test_threshold_and_encoder_are_exact_at_equality() -> None:
    # tau_v = 0, alpha_v = 1, w = theta: v == theta exactly, and snnir spikes (>=).
    w = np.full((1, 10), 0.5)
    net = snnir.snn(w, [0.5], [0.0], [1.0], [0.5], [1.0], [1.0])
    e = np.array([-1.0, -0.4, 0.0, 0.1, 0.4, 0.39999999999999997])
    ref = reference.compile(net).run_record(e)
    sim = bnir.compile(net).run_record(e)
    assert ref["spikes"].all()
    np.testing.assert_array_equal(sim["spikes"], ref["spikes"])
    np.testing.assert_array_equal(sim["u"], ref["u"])


def test_time_constants() -> None:
    dt = 0.2
    decay = np.array([0.0, 0.5, 0.9, 1.0 - 2**-53, 1.0])
    tau, r = decay_to_tau(decay, dt)
    assert np.all(np.isfinite(tau)) and tau[0] == dt and tau[-1] == dt * NO_LEAK
    back, gain = tau_to_decay(tau, r, dt)
    np.testing.assert_allclose(back, decay, rtol=0, atol=1e-15)
    assert back[0] == 0.0 and back[-1] == 1.0
    np.testing.assert_allclose(gain, 1.0, rtol=0, atol=1e-15)


def test_import_without_metadata_is_equivalent() -> None:
    """A graph stripped of the neuroblimp node metadata imports from the NIR parameters."""
    net = make_net("snn", seed=2)
    g = bnir.export(net)
    for node in g.nodes.values():
        node.metadata = {}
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


def test_pid_is_refused() -> None:
    with pytest.raises(UserError, match="NIR has no primitive for a PID"):
        bnir.export(make_net("pid"))


def test_missing_dt_asks_for_it() -> None:
    g = bnir.export(make_net("ann"))
    del g.metadata["dt"]
    with pytest.raises(UserError, match="--dt"):
        bnir.import_(g)
    assert bnir.import_(g, dt=0.2) == make_net("ann")


def test_ann_graph_shape() -> None:
    g = bnir.export(make_net("ann"))
    assert [type(n).__name__ for n in g.nodes.values()] == \
        ["Input", "Affine", "Affine", "Affine", "Output"]
    assert g.nodes["layer1"].metadata["neuroblimp_activation"] == "tanh"


def test_cli_round_trip(tmp_path) -> None:
    src = tmp_path / "snn.json"
    snnir.save(make_net("snn", seed=9), src)
    r = run_cli("compile", str(src), "--target", "nir", "-o", str(tmp_path / "n.nir"))
    assert r.returncode == 0, r.stderr
    r = run_cli("ir", "from-nir", str(tmp_path / "n.nir"), "-o", str(tmp_path / "back.json"))
    assert r.returncode == 0, r.stderr
    assert snnir.load(tmp_path / "back.json") == snnir.load(src)
    (tmp_path / "bad.nir").write_text("not hdf5")
    r = run_cli("ir", "from-nir", str(tmp_path / "bad.nir"), "-o", str(tmp_path / "x.json"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
