"""The torch modules and controller against the numpy reference (float64, CPU)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import make_net
from hypothesis import given, settings
from hypothesis import strategies as st

import snnir
from snnir.genome import layout

torch = pytest.importorskip("torch")
import backends.torch as BT  # noqa: E402
from backends.torch.modules import Surrogate, from_genomes, from_networks  # noqa: E402


def genomes(kind: str) -> st.SearchStrategy[np.ndarray]:
    """Genomes anywhere in the search domain, edge values included."""
    lay = layout(kind)
    genes = [st.floats(float(lo), float(hi), allow_nan=False)
             for lo, hi in zip(lay.low, lay.high)]
    return st.tuples(*genes).map(lambda g: np.array(g, dtype=np.float64))


ERRORS = st.lists(st.floats(-3.0, 3.0, allow_nan=False), min_size=1, max_size=25)


@pytest.mark.parametrize("kind", ["snn", "ann", "pid"])
@settings(max_examples=30, deadline=None)
@given(data=st.data())
def test_controller_equals_reference(kind: str, data: st.DataObject) -> None:
    g = data.draw(genomes(kind))
    errors = np.array(data.draw(ERRORS))
    net = snnir.from_genome(kind, g)
    ref, tor = snnir.reference.compile(net), BT.compile(net)
    a, b = ref.run_record(errors), tor.run_record(errors)
    np.testing.assert_allclose(b["u"], a["u"], rtol=0, atol=1e-9)
    if kind == "snn":
        np.testing.assert_array_equal(b["spikes"], a["spikes"])
    assert tor.counters() == ref.counters()
    assert tor.step_counters() == ref.step_counters()
    tor.reset()
    assert tor.counters()["steps"] == 0
    np.testing.assert_allclose(tor.run(errors), a["u"], rtol=0, atol=1e-9)


def test_encoder_edges_closed_on_the_left() -> None:
    net = make_net("snn", 1)
    pop = from_networks([net])
    e = torch.tensor([[-0.41, -0.4, -0.3, 0.0, 0.39999, 0.4, 5.0]], dtype=torch.float64)
    assert pop.encode(e).tolist() == [[0, 1, 2, 5, 8, 9, 9]]


def test_nonfinite_error_raises() -> None:
    ctl = BT.compile(make_net("ann"))
    with pytest.raises(ValueError, match="finite"):
        ctl.step(float("nan"))


def test_batch_lanes_are_independent() -> None:
    """B genomes x R lanes step like B x R separate controllers."""
    g = np.stack([snnir.to_genome(make_net("snn", s)) for s in range(3)])
    pop = from_genomes(layout("snn"), g)
    rng = np.random.default_rng(0)
    e = rng.normal(0, 0.5, (20, 3, 4))
    p, s = pop.prepare(), pop.initial_state(4)
    us = []
    with torch.no_grad():
        for k in range(20):
            u, s = pop.step(p, s, torch.as_tensor(e[k]))
            us.append(u.numpy())
    us = np.array(us)                                     # (T, B, R)
    for b in range(3):
        for r in range(4):
            ref = snnir.reference.compile(snnir.from_genome("snn", g[b])).run(e[:, b, r])
            np.testing.assert_allclose(us[:, b, r], ref, rtol=0, atol=1e-9)


@pytest.mark.parametrize("spike", ["fast-sigmoid", "straight-through"])
def test_surrogate_keeps_forward_values(spike: str) -> None:
    g = np.stack([snnir.to_genome(make_net("snn", s)) for s in range(4)])
    lay = layout("snn")
    plain, sur = from_genomes(lay, g), from_genomes(lay, g, surrogate=Surrogate(spike))
    e = torch.as_tensor(np.random.default_rng(1).normal(0, 0.6, (30, 4, 2)))
    p1, s1 = plain.prepare(), plain.initial_state(2)
    p2, s2 = sur.prepare(), sur.initial_state(2)
    for k in range(30):
        with torch.no_grad():
            u1, s1 = plain.step(p1, s1, e[k])
        u2, s2 = sur.step(p2, s2, e[k])
        np.testing.assert_allclose(u2.detach().numpy(), u1.numpy(), rtol=0, atol=1e-12)


def test_encoder_surrogate_passes_a_gradient_to_the_error() -> None:
    pop = from_networks([make_net("snn", 3)], surrogate=Surrogate())
    e = torch.tensor([[0.05]], dtype=torch.float64, requires_grad=True)
    u, _ = pop.step(pop.prepare(), pop.initial_state(1), e)
    (grad,) = torch.autograd.grad(u.sum(), e)
    assert torch.isfinite(grad).all() and grad.abs().sum() > 0


def test_float32_is_close() -> None:
    net = make_net("snn", 4)
    e = np.random.default_rng(2).normal(0, 0.5, 50)
    a = snnir.reference.compile(net).run(e)
    b = BT.compile(net, dtype=torch.float32).run(e)
    assert np.mean(np.abs(a - b) < 1e-3) > 0.9   # f32 may flip a near-threshold spike
