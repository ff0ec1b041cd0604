"""The CPU kernel against the numpy reference: f64 to 1e-9, f32 within its bound, counters,
state, bad input, and the extension-not-built message."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import snnir
from snnir import reference
from snnir.genome import layout

cpu = pytest.importorskip("backends.cpu")
if not cpu.AVAILABLE:  # pragma: no cover
    pytest.skip("the CPU extension is not built (make native)", allow_module_level=True)
from backends.cpu import _native  # noqa: E402

#: f32 mode: |u_f32 - u_f64| stays below this while both runs have the same spike trains.
F32_BOUND = 1e-4  # [V]


def genomes(kind: str) -> st.SearchStrategy[np.ndarray]:
    """Genomes of the search domain, with its boundary values (0, 1) drawn often."""
    lay = layout(kind)
    lo, hi = lay.low, lay.high

    def gene(i: int) -> st.SearchStrategy[float]:
        return st.one_of(st.sampled_from([lo[i], hi[i]]),
                         st.floats(lo[i], hi[i], allow_nan=False))

    return st.tuples(*[gene(i) for i in range(lay.size)]).map(np.array)


def errors(seed: int, n: int = 10_000) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.normal(0, 0.4, n // 2), np.cumsum(rng.normal(0, 0.05, n - n // 2))])


def test_node_types_and_counter_names_match_snnir() -> None:
    assert sorted(_native.NODE_TYPES) == sorted(snnir.REGISTRY)
    assert set(_native.NODE_TYPES) == cpu.SUPPORTED
    assert tuple(_native.COUNTERS) == reference.COUNTERS


SETTINGS = settings(max_examples=12, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(genomes("snn"), st.integers(0, 2**32))
def test_snn_f64_equals_reference(g: np.ndarray, seed: int) -> None:
    net = snnir.from_genome("snn", g)
    # 2000 steps: the reference is stepped in Python here (0.15 ms a step); both halves of
    # errors() (noise, then a walk across every encoder bin) are still in the run
    e = errors(seed, 2000)
    ref = reference.Batch([net])
    want, spikes, counts = [], [], dict.fromkeys(reference.COUNTERS, 0)
    for x in e:
        want.append(ref.step(np.array([x]))[0])
        spikes.append(ref.spikes[0])
    k = cpu.compile(net)
    rec = k.run_record(e)
    np.testing.assert_allclose(rec["u"], want, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(rec["spikes"], np.array(spikes))
    s = np.array(spikes).sum()
    for name, v in reference.snn_counts(9, 5, 0).items():
        per_spike = reference.snn_counts(9, 5, 1)[name] - v
        counts[name] = len(e) * v + int(s) * per_spike
    assert k.counters() == counts
    assert k.step_counters() == reference.snn_counts(9, 5, int(np.array(spikes)[-1].sum()))


@settings(max_examples=5, deadline=None)
@given(genomes("ann"), st.integers(0, 2**32))
def test_ann_f64_equals_reference(g: np.ndarray, seed: int) -> None:
    net = snnir.from_genome("ann", g)
    e = errors(seed)
    r = reference.compile(net)
    np.testing.assert_allclose(cpu.compile(net).run(e), r.run(e), rtol=0, atol=1e-9)
    k = cpu.compile(net)
    k.run(e[:10])
    assert k.counters() == {n: 10 * v for n, v in reference.ann_counts(net).items()}


@settings(max_examples=5, deadline=None)
@given(genomes("pid"), st.integers(0, 2**32))
def test_pid_f64_equals_reference(g: np.ndarray, seed: int) -> None:
    net = snnir.from_genome("pid", g)
    e = errors(seed)
    k = cpu.compile(net)
    np.testing.assert_allclose(k.run(e), reference.compile(net).run(e), rtol=0, atol=1e-9)
    assert k.step_counters() == reference.PID_COUNTS


@SETTINGS
@given(genomes("snn"), st.integers(0, 2**32))
def test_snn_f32_within_bound(g: np.ndarray, seed: int) -> None:
    net = snnir.from_genome("snn", g)
    e = errors(seed)
    a = cpu.compile(net, "f64").run_record(e)
    b = cpu.compile(net, "f32").run_record(e)
    differ = np.flatnonzero(np.any(a["spikes"] != b["spikes"], axis=1))
    same = differ[0] if differ.size else len(e)   # a near-threshold v may flip a spike
    # float32 rounds each trace update and the readout sum: relative 2^-24 per operation, so
    # an accumulating trace (tau_t = 1) of step k carries up to k roundings of its size.
    _, _, tr, out = net.nodes
    x = np.zeros(tr.tau_t.shape[0])
    bound = np.empty(same)
    for k in range(same):
        x = tr.tau_t * x + tr.alpha_t * a["spikes"][k]
        bound[k] = F32_BOUND + out.u_max * 2.0**-23 * (k + 2) * np.sum(np.abs(out.weights * x))
    assert np.all(np.abs(a["u"][:same] - b["u"][:same]) <= bound)


@pytest.mark.parametrize("kind", ["ann", "pid"])
def test_f32_ann_pid_within_bound(kind: str) -> None:
    for seed in range(5):
        net = snnir.from_genome(kind, snnir.genome.random_genomes(
            layout(kind), 1, np.random.default_rng(seed))[0])
        e = errors(seed, 2000)
        d = cpu.compile(net, "f32").run(e) - cpu.compile(net, "f64").run(e)
        assert np.max(np.abs(d)) <= F32_BOUND * 10 if kind == "pid" else F32_BOUND


def test_protocol_attributes_state_and_reset() -> None:
    net = snnir.load("examples/snn.json")
    k = cpu.compile(net)
    assert (k.latency, k.backend, k.kind, k.mode) == (0, "cpu", "snn", "f64")
    assert cpu.compile(net, mode="f32").backend == "cpu-f32"
    e = errors(1, 300)
    u1 = k.run(e[:150])
    state = k.get_state()
    rest = k.run(e[150:])
    k2 = cpu.compile(net)
    k2.set_state(state)
    np.testing.assert_array_equal(k2.run(e[150:]), rest)
    k.reset()
    np.testing.assert_array_equal(k.run(e[:150]), u1)
    assert k.counters()["steps"] == 150
    assert isinstance(k.step(0.1), float)
    assert k.last_spikes.dtype == bool and k.last_spikes.shape == (5,)
    p = cpu.compile(snnir.load("examples/pid.json"))
    p.step(0.3)
    assert p.get_state()["started"] is True


def test_bad_input_raises_value_error() -> None:
    k = cpu.compile(snnir.load("examples/snn.json"))
    with pytest.raises(ValueError, match="finite"):
        k.step(float("nan"))
    with pytest.raises(ValueError, match="index 2"):
        k.run(np.array([0.0, 0.1, np.inf]))
    assert k.counters()["steps"] == 0
    with pytest.raises(ValueError, match="dtype"):
        k.run(np.array([1 + 2j]))
    with pytest.raises(ValueError, match="1-d"):
        k.run(np.zeros((2, 3)))
    with pytest.raises(ValueError):
        k.run(["a", "b"])
    with pytest.raises(ValueError, match="unknown state"):
        k.set_state({"nope": np.zeros(5)})
    with pytest.raises(ValueError, match="threshold"):
        _native.Kernel.snn(snnir.PAPER_EDGES, np.ones((5, 10)), -np.ones(5), np.ones(5),
                           np.ones(5), np.ones(5), np.ones(5), np.ones(5), 3.3)
    with pytest.raises(ValueError, match="mode"):
        _native.Kernel.pid(1, 0, 0, 0.2, 3.3, "f16")


def test_a_panic_becomes_a_python_exception() -> None:
    for in_pool in (False, True):
        with pytest.raises(BaseException, match="deliberate panic") as info:
            _native._panic_for_tests(in_pool)
        assert type(info.value).__name__ == "PanicException"
    assert cpu.compile(snnir.load("examples/pid.json")).step(0.1) == pytest.approx(
        reference.compile(snnir.load("examples/pid.json")).step(0.1))


def test_without_the_extension_compile_says_so_in_one_line() -> None:
    code = ("import sys; sys.modules['backends.cpu._native'] = None\n"
            "import backends.cpu as c, snnir\n"
            "assert not c.AVAILABLE\n"
            "from nbcore.errors import UserError\n"
            "try:\n    c.compile(snnir.load('examples/pid.json'))\n"
            "except UserError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    msg = out.stdout.strip()
    assert "\n" not in msg and "not built" in msg and "--backend reference" in msg
