"""The fixed-point reference (`snnir.fixed`) and `cpu-fixed`, bit for bit; Lava's rules; the
fixed-point op counters by hand."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import snnir
from snnir import fixed, quantize
from snnir.genome import layout


def test_lava_rules() -> None:
    x = np.array([1000, -1000, 3, -3, 12345])
    np.testing.assert_array_equal(fixed.decay(x, np.array([1024, 1024, 2048, 2048, 4096])),
                                  [750, -750, 1, -1, 0])
    m = 2**23
    np.testing.assert_array_equal(fixed.wrap_u(np.array([m, m + 5, -m, -m - 5, 7])),
                                  [m, -m + 5, m, m - 5, 7])
    np.testing.assert_array_equal(fixed.weight_shift(np.array([-3, 3, 3]), np.array([-1, -1, 2])),
                                  [-2, 1, 12])


def test_lava_bit_accurate_lif_agrees_with_the_port() -> None:
    """Our compartment against the source of Lava's PyLifModelBitAcc.subthr_dynamics."""
    pytest.importorskip("lava")
    from backends.loihi_stub.lava_import import require_lava

    require_lava()  # Lava must be imported this way once another library fixed the mp method
    import lava.proc.lif.models as models

    class Probe:  # the attributes subthr_dynamics reads, as AbstractPyLifModelFixed sets them
        ds_offset, dm_offset, decay_shift, decay_unity = 1, 0, 12, 4096
        act_shift, max_uv_val = 6, 2**23

    rng = np.random.default_rng(0)
    for _ in range(200):
        p = Probe()
        p.du, p.dv = int(rng.integers(0, 4096)), int(rng.integers(0, 4096))
        p.u = rng.integers(-(2**23), 2**23, 8).astype(np.int32)
        p.v = rng.integers(-(2**23) + 1, 2**23, 8).astype(np.int32)
        p.effective_bias = 0
        a = rng.integers(-(2**15), 2**15, 8).astype(np.int32)
        g = np.tile([p.du, p.dv, 2**17 - 1, 0, 0], (8, 1)).astype(np.int64)
        u, v, z = fixed.compartment(p.u.astype(np.int64), p.v.astype(np.int64), a.astype(np.int64),
                                    g)
        models.AbstractPyLifModelFixed.subthr_dynamics(p, activation_in=a)
        np.testing.assert_array_equal(u, p.u)
        np.testing.assert_array_equal(v, np.where(z, 0, p.v))   # then the spike resets v


def test_counters_by_hand() -> None:
    c = fixed.fixed_counts(9, 5, 2)
    assert c == {"steps": 1, "input_spikes": 1, "synaptic_events": 7, "neuron_updates": 10,
                 "spikes": 2, "float_add": 0, "float_mul": 1, "int_add": 35, "int_mul": 25,
                 "int_shift": 35, "compare": 61, "transcendental": 0, "mem_reads": 73}


cpu = pytest.importorskip("backends.cpu")


def genomes() -> st.SearchStrategy[np.ndarray]:
    lay = layout("snn")
    return st.tuples(*[st.one_of(st.sampled_from([lo, hi]), st.floats(lo, hi))
                       for lo, hi in zip(lay.low, lay.high)]).map(np.array)


@pytest.mark.skipif(not cpu.AVAILABLE, reason="the CPU extension is not built")
@settings(max_examples=6, deadline=None)
@given(genomes(), st.integers(0, 2**32))
def test_cpu_fixed_is_bit_exact(g: np.ndarray, seed: int) -> None:
    net = snnir.from_genome("snn", g)
    rng = np.random.default_rng(seed)
    e = np.concatenate([rng.normal(0, 0.4, 5000), np.cumsum(rng.normal(0, 0.05, 5000))])
    ref = fixed.compile(net)
    want = ref.run_record(e)
    k = cpu.compile(net, "fixed")
    got = k.run_record(e)
    np.testing.assert_array_equal(got["u"], want["u"])
    np.testing.assert_array_equal(got["spikes"], want["spikes"])
    assert k.counters() == ref.counters()
    assert k.step_counters() == ref.step_counters()
    st_ = k.get_state()
    for name, v in ref.get_state().items():
        np.testing.assert_array_equal(st_[name], v)
    assert k.backend == "cpu-fixed"


@pytest.mark.skipif(not cpu.AVAILABLE, reason="the CPU extension is not built")
def test_compile_fixed_takes_a_quantized_network() -> None:
    q = quantize.quantize(snnir.load("examples/snn.json"))
    e = np.linspace(-1, 1, 500)
    np.testing.assert_array_equal(cpu.compile(q, mode="fixed").run(e), fixed.compile(q).run(e))
    from nbcore.errors import UserError

    with pytest.raises(UserError, match="SNNs only"):
        cpu.compile(snnir.load("examples/ann.json"), mode="fixed")
