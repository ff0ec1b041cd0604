"""Each compiler pass on its own (no Lava run)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from backends.loihi_stub.passes import (
    FLOAT_TRACE_VTH,
    fixed_hidden_groups,
    fixed_trace_groups,
    float_decay,
    float_hidden_groups,
    float_trace_groups,
    float_vth,
    gather_index,
    group_by,
    input_weights,
    lower_fixed,
    lower_float,
    trace_weights,
)
from backends.loihi_stub.plan import pipeline_latency, stage_depths
from snnir.quantize import MAX_UV, VTH_SHIFT, lava_dense_weights, quantize

unit = st.floats(0.0, 1.0, allow_nan=False)


def test_group_by_is_stable():
    assert group_by(["a", "b", "a", "c", "b"]) == [[0, 2], [1, 4], [3]]
    assert group_by([]) == []


@given(theta=st.floats(1e-3, 10.0), dv=st.integers(-3, 3))
def test_vth_makes_strict_gt_equal_to_spec_ge(theta, dv):
    # every float v near theta: Lava's v > vth is SPEC's v >= theta
    v = theta
    for _ in range(abs(dv)):
        v = float(np.nextafter(v, np.inf if dv > 0 else -np.inf))
    assert (v > float_vth(theta)) == (v >= theta)


@given(tau=unit)
def test_float_decay_reproduces_tau(tau):
    d = float_decay(tau)
    got = 1.0 - d                                 # what Lava's float model multiplies by
    if tau >= 0.5:
        assert got == tau
    # never worse than the naive 1 - tau
    assert abs(got - tau) <= abs((1.0 - (1.0 - tau)) - tau)
    assert abs(got - tau) <= 2.0**-53


def test_hidden_groups_by_tau_v_and_theta(make_nets):
    nets = make_nets(3, 0, tied=True)
    groups = float_hidden_groups(nets)
    assert len(groups) == 5
    assert groups[0] == [(0, 0), (1, 0), (2, 0)]
    # a different theta splits a group
    free = make_nets(2, 1)
    assert len(float_hidden_groups(free)) == 10
    assert len(float_trace_groups(free)) == 10


def test_input_weights_layout():
    w = np.arange(2 * 3 * 4, dtype=float).reshape(2, 3, 4)     # B=2, H=3, N=4
    m = input_weights([(1, 2), (0, 0)], w)
    assert m.shape == (2, 8)
    np.testing.assert_array_equal(m[0, 4:], w[1, 2])
    np.testing.assert_array_equal(m[0, :4], 0)
    np.testing.assert_array_equal(m[1, :4], w[0, 0])


def test_trace_weights_diagonal_and_missing():
    alpha = {(0, 0): 0.5, (0, 1): 0.25, (1, 0): 2.0}
    m = trace_weights([(0, 0), (1, 0)], [(1, 0), (0, 1)], alpha)
    np.testing.assert_array_equal(m, [[0.0, 2.0], [0.0, 0.0]])
    assert trace_weights([(0, 0)], [(0, 1)], alpha) is None


def test_gather_index_covers_every_neuron():
    idx = gather_index([[(0, 1), (1, 0)], [(0, 0), (1, 1)]], 2, 2)
    np.testing.assert_array_equal(idx, [[2, 0], [1, 3]])
    with pytest.raises(ValueError):
        gather_index([[(0, 0)]], 1, 2)


def test_lower_float_graph(make_nets):
    (net,) = make_nets(1, 3)
    plan = lower_float([net])
    lif = net.nodes[1]
    hidden = plan.by_role("hidden")
    assert len(hidden) == 5 and len(plan.by_role("trace")) == 5
    for p in hidden:
        (_, i), = p.members
        assert p.params["du"] == 1.0
        assert p.params["vth"] == float(np.nextafter(lif.theta[i], -np.inf))
        assert 1.0 - p.params["dv"] == pytest.approx(lif.tau_v[i], abs=1e-16)
    for p in plan.by_role("trace"):
        assert p.params["vth"] == FLOAT_TRACE_VTH
    dense = [p for p in plan.procs if p.lava_type == "Dense"]
    assert len(dense) == 10
    depths = stage_depths(plan)
    assert depths["encoder"] == 0 and depths["hidden_0"] == 1 and depths["trace_0"] == 2
    assert pipeline_latency(plan) == plan.latency == 2
    d = plan.to_dict()
    json.dumps(d, allow_nan=False)
    kinds = {c["kind"] for c in d["connections"]}
    assert kinds == {"spike", "value", "ref"}
    placements = {p["name"]: p["placement"] for p in d["processes"]}
    assert placements["encoder"] == "embedded_cpu" and placements["hidden_0"] == "neuro_core"


def test_lower_float_refuses_mixed_batches(make_nets):
    import snnir
    from snnir.genome import layout, random_genomes

    a = make_nets(1, 0)[0]
    g = random_genomes(layout("snn", edges=(-0.4, 0.0, 0.4)), 1, np.random.default_rng(0))[0]
    b = snnir.from_genome("snn", g, edges=(-0.4, 0.0, 0.4))
    with pytest.raises(ValueError, match="encoder edges"):
        lower_float([a, b])
    with pytest.raises(ValueError, match="SNNs only"):
        lower_float([snnir.from_genome("pid", [1.0, 0.1, 0.5])])


def test_fixed_groups_follow_the_quantized_ir(make_nets):
    nets = make_nets(4, 5, tied=True)
    q = [quantize(n) for n in nets]
    hidden = fixed_hidden_groups(q)
    assert len(hidden) == len(q[0].hidden) == 5         # merged across the 4 networks
    for members, p, denses in hidden:
        assert len(members) == 4 and len(denses) == 1
        b, i = members[0]
        g = next(g for g in q[b].hidden if i in g.neurons)
        assert (p["du"], p["dv"], p["vth"]) == (g.du, g.dv, g.vth)
    traces = fixed_trace_groups(q)
    assert sum(len(m) for m, _, _ in traces) == 20


def test_lower_fixed_weights_are_lava_fixpoints_and_traces_never_spike(make_nets):
    nets = make_nets(3, 6)
    q = [quantize(n) for n in nets]
    plan = lower_fixed(q)
    for p in plan.procs:
        if p.lava_type == "Dense":
            w = np.asarray(p.params["weights"])
            np.testing.assert_array_equal(lava_dense_weights(w), w)
            assert 0 <= p.params["weight_exp"] <= 7
    bounds = {(b, i): g.bound for b, qq in enumerate(q) for g in qq.traces for i in g.neurons}
    for p in plan.by_role("trace"):
        for m in p.members:
            assert bounds[m] < (p.params["vth"] << VTH_SHIFT) < MAX_UV
    assert plan.latency == 2
    json.dumps(plan.to_dict(), allow_nan=False)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_lower_fixed_covers_every_neuron_once(seed):
    import snnir
    from snnir.genome import layout, random_genomes

    g = random_genomes(layout("snn"), 2, np.random.default_rng(seed))
    q = [quantize(snnir.from_genome("snn", row)) for row in g]
    plan = lower_fixed(q)
    for role in ("hidden", "trace"):
        members = sorted(m for p in plan.by_role(role) for m in p.members)
        assert members == [(b, i) for b in range(2) for i in range(5)]
