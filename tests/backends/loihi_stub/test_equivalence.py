"""Lava graphs against the oracles, 22 random genomes per mode.

- `lava` (floating_pt) equals the numpy reference and the CPU f64 kernel to 1e-9 after
  alignment (in fact bit for bit against the reference), spikes identical.
- `lava-fixed` (fixed_pt, bit-accurate) equals `snnir.fixed` and the CPU fixed kernel exactly:
  every spike, every trace value, every u.

Each mode runs one graph of 20 tied random genomes side by side (see conftest.py) and one of
2 fully random genomes, STEPS steps each: Lava costs about 50 ms a step for the 2 random
genomes here (one OS process per neuron), and 150 steps already hold thousands of spikes
(over 500 for the 2 random genomes) and visit every encoder bin; the CPU kernels are checked
against the same oracles over thousands of steps in tests/backends/cpu.
"""

from __future__ import annotations

import numpy as np
import pytest

import backends.cpu as cpu
from backends.loihi_stub.passes import lower_fixed, lower_float
from backends.loihi_stub.runtime import simulate
from snnir.fixed import FixedController
from snnir.quantize import quantize
from snnir.reference import Batch

STEPS = 150


def _reference_float(nets, errors):
    b = Batch(nets)
    us, zs, xs = [], [], []
    for k in range(errors.shape[1]):
        us.append(b.step(errors[:, k]))
        zs.append(b.spikes.copy())
        xs.append(b.state.x.copy())
    return (np.array(us).T, np.transpose(np.array(zs), (1, 0, 2)),
            np.transpose(np.array(xs), (1, 0, 2)))


def _reference_fixed(qnet, errors):
    c = FixedController(qnet)
    us, zs, xs = [], [], []
    for e in errors:
        us.append(c.step(e))
        zs.append(c.last_spikes.copy())
        xs.append(c.get_state()["x"])
    return np.array(us), np.array(zs), np.array(xs)


@pytest.mark.parametrize("n, tied, seed", [(20, True, 11), (2, False, 12)])
def test_float_graph_equals_reference_and_cpu(make_nets, make_errors, n, tied, seed):
    nets = make_nets(n, seed, tied=tied)
    errors = make_errors(n, STEPS, seed)
    plan = lower_float(nets)
    if tied:
        assert len(plan.by_role("hidden")) == 5      # 20 networks share 5 LIF processes
    res = simulate(plan, errors)
    u, z, x = _reference_float(nets, errors)
    assert res["u"].shape == (n, STEPS)
    assert z.sum() > 100                             # the networks do spike
    np.testing.assert_array_equal(res["spikes"], z)
    np.testing.assert_allclose(res["traces"], x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res["u"], u, rtol=0, atol=1e-9)
    for b, net in enumerate(nets):
        rec = cpu.compile(net, "f64").run_record(errors[b])
        np.testing.assert_allclose(res["u"][b], rec["u"], rtol=0, atol=1e-9)
        np.testing.assert_array_equal(res["spikes"][b], rec["spikes"])


@pytest.mark.parametrize("n, tied, seed", [(20, True, 21), (2, False, 22)])
def test_fixed_graph_equals_fixed_reference_and_cpu_bit_for_bit(make_nets, make_errors, n,
                                                                tied, seed):
    nets = make_nets(n, seed, tied=tied)
    qnets = [quantize(net) for net in nets]
    errors = make_errors(n, STEPS, seed)
    plan = lower_fixed(qnets)
    if tied:
        assert len(plan.by_role("hidden")) == 5
    res = simulate(plan, errors)
    total = 0
    for b, q in enumerate(qnets):
        u, z, x = _reference_fixed(q, errors[b])
        total += int(z.sum())
        np.testing.assert_array_equal(res["spikes"][b], z)
        np.testing.assert_array_equal(res["traces"][b], x)
        np.testing.assert_array_equal(res["u"][b], u)
        rec = cpu.compile(q, "fixed").run_record(errors[b])
        np.testing.assert_array_equal(res["u"][b], rec["u"])
        np.testing.assert_array_equal(res["spikes"][b], rec["spikes"])
    assert total > 100
