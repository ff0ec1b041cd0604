"""The quantization pass: Lava's weight rules, bit widths, trace bounds, the tanh table,
JSON round trips and path errors, and the quantization error of u."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import snnir
from snnir import fixed, quantize, reference
from snnir.errors import IRError
from snnir.genome import layout, random_genomes


def nets(n: int = 20) -> list[snnir.Network]:
    lay = layout("snn")
    g = random_genomes(lay, n, np.random.default_rng(4))
    g[0], g[1] = lay.low, lay.high
    g[2, 55:60] = 1.0  # tau_v = 1: dv = 0
    g[3, 65:70] = 1.0  # tau_t = 1
    g[4, 70:75] = 0.0  # alpha_t = 0
    return [snnir.load("examples/snn.json")] + [snnir.from_genome("snn", x) for x in g]


def test_lava_weight_rules_are_ported() -> None:
    wu = pytest.importorskip("lava.utils.weightutils")
    rng = np.random.default_rng(0)
    modes = {"excitatory": wu.SignMode.EXCITATORY, "inhibitory": wu.SignMode.INHIBITORY,
             "mixed": wu.SignMode.MIXED}
    for _ in range(50):
        w = rng.integers(-400, 400, size=(4, 6))
        w = [w, np.abs(w), -np.abs(w)][rng.integers(3)]
        mode = quantize.determine_sign_mode(w)
        assert modes[mode] == wu.determine_sign_mode(w)
        np.testing.assert_array_equal(quantize.clip_weights(w, mode),
                                      wu.clip_weights(w, modes[mode], num_bits=8))
        np.testing.assert_array_equal(quantize.truncate_weights(w, mode, 8),
                                      wu.truncate_weights(w, modes[mode], 8))


def test_bit_widths_and_lava_fixpoint() -> None:
    for net in nets():
        q = quantize.quantize(net)
        assert sorted(i for g in q.hidden for i in g.neurons) == list(range(5))
        for g in q.hidden + q.traces:
            assert 0 <= g.du <= 4095 and 0 <= g.dv <= 4095 and 0 <= g.vth <= 2**17 - 1
            assert 0 <= g.weight_exp <= 7
            np.testing.assert_array_equal(quantize.lava_dense_weights(g.weights), g.weights)
            assert len(np.unique(g.dv)) == 1
        for g in q.traces:
            assert g.sign_mode == "excitatory" and g.vth == 2**17 - 1
        assert np.all(np.abs(q.w_out) <= 2**15 - 1) and 0 <= q.shift <= 62


def test_every_trace_driven_to_its_bound_never_spikes() -> None:
    """All traces of all test networks at once, a hidden spike every step, until the state
    stops changing: no trace spikes, and each ends exactly at its computed bound."""
    qs = [quantize.quantize(n) for n in nets()]
    flats = [q.flat() for q in qs]
    g = np.concatenate([f.traces for f in flats])
    a = fixed.weight_shift(np.concatenate([f.a_q for f in flats]), g[:, 4])
    bound = np.array([next(gr.bound for gr in q.traces if i in gr.neurons)
                      for q in qs for i in range(5)])
    u = np.zeros(len(a), dtype=np.int64)
    x = np.zeros(len(a), dtype=np.int64)
    for _ in range(200_000):
        u, x_new, z = fixed.compartment(u, x, a, g)
        assert not z.any()
        if np.array_equal(x_new, x):
            break
        x = x_new
    else:  # pragma: no cover
        raise AssertionError("traces did not settle")
    np.testing.assert_array_equal(x, np.where(a > 0, bound, 0))
    assert np.all(bound < (g[:, 2] << 6)) and np.all(bound < 2**23 - 1)


def test_tanh_table() -> None:
    lut = quantize.tanh_lut()
    assert lut.shape == (6145,) and lut[0] == 0 and lut[-1] == 32767
    want = [math.floor(32767 * math.tanh(i / 1024) + 0.5) for i in range(6145)]
    np.testing.assert_array_equal(lut, want)
    assert np.all(np.diff(lut) >= 0)


def test_json_round_trip_and_files(tmp_path) -> None:
    q = quantize.quantize(snnir.load("examples/snn.json"))
    assert quantize.loads(quantize.dumps(q)) == q
    p = tmp_path / "n.fixed.json"
    quantize.save(q, p)
    d = json.loads(p.read_text())
    assert d["format"] == "snnir-fixed" and d["version"] == 1 and "provenance" not in d
    quantize.save(q, p, provenance={"seed": 3})
    assert json.loads(p.read_text())["provenance"] == {"seed": 3}
    assert snnir.load(p, fixed=True) == q
    with pytest.raises(IRError, match="quantized"):
        snnir.load(p)
    with pytest.raises(IRError, match="file not found"):
        snnir.load(tmp_path / "missing.json", fixed=True)


@pytest.mark.parametrize("edit,path", [
    (lambda d: d["hidden"][0].update(dv=5000), "$.hidden[0].dv"),
    (lambda d: d["hidden"][0].update(weights=[[3, -3] * 5]), "$.hidden[0].weights"),
    (lambda d: d.update(version=2), "$.version"),
    (lambda d: d.update(extra=1), "$.extra"),
    (lambda d: d["readout"].update(shift=-1), "$.readout.shift"),
    (lambda d: d["trace"][0].update(neurons=[1]), "$.trace"),
    (lambda d: d["hidden"][0].update(sign_mode="inhibitory"), "$.hidden[0].sign_mode"),
])
def test_errors_name_the_json_path(edit, path) -> None:
    d = quantize.quantize(snnir.load("examples/snn.json")).to_dict()
    d["hidden"][0]["weights"] = [[2, 4, -6, 8, 10, 12, 14, 16, 18, 20]]
    quantize.from_dict(json.loads(json.dumps(d)))   # still valid
    edit(d)
    with pytest.raises(IRError) as info:
        quantize.from_dict(d)
    assert info.value.path == path


def test_only_snns_quantize() -> None:
    with pytest.raises(IRError, match="SNNs only"):
        quantize.quantize(snnir.load("examples/pid.json"))


def test_quantization_error_of_u_is_small_for_the_example() -> None:
    net = snnir.load("examples/snn.json")
    e = np.random.default_rng(0).normal(0, 0.4, 5000)
    d = fixed.compile(net).run(e) - reference.compile(net).run(e)
    assert np.sqrt(np.mean(d**2)) < 0.01 and np.max(np.abs(d)) < 0.05


def test_a_sign_below_the_resolution_makes_the_row_single_signed() -> None:
    """Regression (found by hypothesis): one tiny positive weight in a row of large negative
    ones rounds to zero; the row must then use the inhibitory grid, a fixpoint of Lava's rules."""
    import numpy as np

    import snnir
    from snnir.quantize import determine_sign_mode, lava_dense_weights, quantize

    g = np.full(80, -5.0)
    g[9] = 0.015625  # one small positive weight in hidden row 0
    g[50:55], g[55:60], g[60:65], g[65:70], g[70:75] = 0.001, 1.0, 1.0, 0.5, 1.0
    g[75:80] = 1.0
    q = quantize(snnir.from_genome("snn", g))
    for grp in q.hidden:
        m = np.asarray(grp.weights)
        assert np.array_equal(lava_dense_weights(m), m)
        assert determine_sign_mode(m) in ("inhibitory", "mixed")
