"""Genome <-> IR layouts and search domains."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import snnir
from snnir.errors import IRError
from snnir.genome import layout


def genomes(kind: str):
    lay = layout(kind)
    return arrays(np.float64, lay.size, elements=st.floats(0, 1)).map(
        lambda u: lay.low + u * (lay.high - lay.low))


@pytest.mark.parametrize("kind,size", [("snn", 80), ("ann", 17), ("pid", 3)])
def test_sizes(kind: str, size: int) -> None:
    assert layout(kind).size == size


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(["snn", "ann", "pid"]).flatmap(lambda k: st.tuples(st.just(k), genomes(k))))
def test_round_trip_genome_ir_json(kg) -> None:
    kind, g = kg
    net = snnir.from_genome(kind, g)
    again = snnir.loads(snnir.dumps(net))
    assert np.array_equal(snnir.to_genome(again), g)


def test_snn_layout_order() -> None:
    g = np.arange(80, dtype=float) / 100.0
    net = snnir.from_genome("snn", g)
    lif = net.nodes[1]
    assert lif.weights[0, 0] == 0.0 and lif.weights[0, 9] == 0.09 and lif.weights[1, 0] == 0.10
    assert lif.theta.tolist() == [0.50, 0.51, 0.52, 0.53, 0.54]
    assert net.nodes[3].weights.tolist() == [0.75, 0.76, 0.77, 0.78, 0.79]


def test_ann_layout_order() -> None:
    g = np.arange(17, dtype=float) / 10
    net = snnir.from_genome("ann", g)
    assert net.nodes[0].weights[:, 0].tolist() == [0.0, 0.1, 0.2]
    assert net.nodes[0].bias.tolist() == [0.3, 0.4, 0.5]
    assert net.nodes[1].weights.tolist() == [[0.6, 0.7, 0.8], [0.9, 1.0, 1.1]]
    assert net.nodes[2].bias.tolist() == [1.6]


def test_domains() -> None:
    lay = layout("snn")
    s = lay.slices()
    assert lay.low[s["theta"]].min() == 0.001 and lay.high[s["alpha_v"]].max() == 2.0
    assert lay.mutation[s["w_in"]].max() == 2.5 and lay.mutation[s["tau_t"]].max() == 0.5
    pid = layout("pid")
    assert pid.high.tolist() == [10.0, 2.0, 20.0]


@pytest.mark.parametrize("genome,words", [
    ([1.0] * 79, "80 numbers"), ([float("nan")] + [0.5] * 79, "not finite"),
])
def test_bad_genomes(genome, words: str) -> None:
    with pytest.raises(IRError, match=words):
        snnir.from_genome("snn", genome)


def test_invalid_genome_value_is_caught() -> None:
    g = np.full(80, 0.5)
    g[50] = 0.0  # theta[0] = 0 is outside validity
    with pytest.raises(IRError) as info:
        snnir.from_genome("snn", g)
    assert info.value.path == "$.nodes[1].theta[0]"
    json.dumps(str(info.value))
