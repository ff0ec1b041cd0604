"""snnir.templates: each template does what it says, in float and after quantization."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from snnir import fixed, quantize
from snnir.genome import layout_of, to_genome
from snnir.nodes import PAPER_EDGES
from snnir.reference import compile as ref_compile
from snnir.templates import template

WIDE = (-1.6, -0.8, -0.4, -0.2, 0.0, 0.2, 0.4, 0.8, 1.6)


def _inside_domains(net):
    g = to_genome(net)
    lay = layout_of(net)
    return np.all(g >= lay.low) and np.all(g <= lay.high)


def _static(net, e):
    c = ref_compile(net)
    return float(c.step(e))


@settings(max_examples=25, deadline=None)
@given(st.sampled_from([PAPER_EDGES, WIDE]), st.integers(1, 12), st.floats(0.5, 8.0))
def test_p_is_a_monotone_staircase_with_a_dead_zone(edges, h, kp):
    net = template("p", edges, h, kp=kp)
    assert net.nodes[1].n_out == h and _inside_domains(net)
    es = np.linspace(-2.5, 2.5, 201)
    u = np.array([_static(net, e) for e in es])
    assert np.all(np.diff(u) >= -1e-12)                  # monotone
    dead = (es >= max(b for b in edges if b < 0)) & (es < min(b for b in edges if b > 0))
    assert np.all(u[dead] == 0.0)
    assert np.all(u[es > 0] >= 0) and np.all(u[es < 0] <= 0)
    if h >= 2:
        assert u[-1] > 0 and u[0] < 0


def test_p_levels_follow_kp_inside_the_window():
    net = template("p", WIDE, 8, kp=3.0)
    # e = 0.3: the step [0.2, 0.4) whose midpoint is 0.3 -> u = 3 * 0.3
    assert _static(net, 0.3) == pytest.approx(0.9, rel=1e-12)
    assert _static(net, -0.3) == pytest.approx(-0.9, rel=1e-12)


def test_pd_adds_a_decaying_kick_on_a_step():
    lam, g = 0.8, 1.5
    net = template("pd", WIDE, 8, kp=1.0, kd_gain=g, slow=lam)
    assert _inside_domains(net)
    c = ref_compile(net)
    u = np.array([c.step(0.3) for _ in range(60)])
    p = _static(template("p", WIDE, 4, kp=1.0), 0.3)     # the same thresholds, no slow pair
    assert u[0] > p * 1.5                                 # the lead kick
    assert u[-1] == pytest.approx(p, rel=1e-4)            # the P law at DC
    y = np.arctanh(u / 3.3)
    y_p = np.arctanh(p / 3.3)
    # y_k - y_p = g y_p lam^(k+1): the slow trace's geometric approach
    k = np.arange(0, 10)
    assert np.allclose(y[k] - y_p, g * y_p * lam ** (k + 1), rtol=1e-9)


def test_pi_integrates_the_relay_and_holds_it():
    ki, dt = 0.2, 0.2
    net = template("pi", WIDE, 6, kp=2.0, ki=ki)
    assert _inside_domains(net)
    c = ref_compile(net)
    y = np.arctanh(np.array([c.step(0.5) for _ in range(50)]) / 3.3)
    # y grows by w_I = ki dt r1 / u_max per step (r1 = 0.2, the dead-zone edge)
    assert np.allclose(np.diff(y), ki * dt * 0.2 / 3.3, rtol=1e-9)
    held = [c.step(0.0) for _ in range(100)]              # inside the dead zone: the integral
    assert np.allclose(held, held[0], rtol=0, atol=0)     # stays (float: no leak)
    assert held[0] > 0


def test_quantized_pi_leaks_with_4096_steps():
    """Fixed point: decay 1 -> 4095/4096. Measured: the held integral after 1500 steps (300 s)
    in the dead zone is (4095/4096)^1500 = 0.69 of its value; float holds it exactly."""
    net = template("pi", WIDE, 6, kp=2.0, ki=0.2)
    fc = fixed.compile(quantize.quantize(net))
    for _ in range(400):
        fc.step(0.5)
    i = int(np.flatnonzero((net.nodes[2].tau_t == 1.0) & (net.nodes[3].weights > 0))[0])
    b = int(fc.get_state()["x"][i])
    for _ in range(1500):
        fc.step(0.0)
    a = int(fc.get_state()["x"][i])
    ratio = a / b
    assert ratio == pytest.approx((4095 / 4096) ** 1500, rel=0.01)   # 0.693: 31 % lost
    # float holds it exactly
    c = ref_compile(net)
    for _ in range(400):
        c.step(0.5)
    u0 = c.step(0.0)
    assert all(c.step(0.0) == u0 for _ in range(1500))


DENSE = (-1.6, -1.2, -0.8, -0.6, -0.4, -0.3, -0.2, -0.15, -0.1, -0.05, -0.025, 0.0, 0.025,
         0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.6, 0.8, 1.2, 1.6)


@settings(max_examples=20, deadline=None)
@given(st.sampled_from([WIDE, DENSE]), st.integers(2, 8), st.floats(0.01, 1.0),
       st.floats(-2.5, 2.5))
def test_pid_integrates_the_inner_staircase(edges, n_i, ki, e):
    """The integrator neurons' share of tanh's argument grows by Ki dt r / u_max per step, r
    the level of the error's step clipped to the outermost integrator threshold's level (no
    wind-up beyond it), and holds in the dead zone."""
    h = 20 + n_i
    net = template("pid", edges, h, kp=1.0, kd_gain=2.0, slow=0.7, ki=ki, integrators=n_i)
    assert net.nodes[1].n_out == h and _inside_domains(net)
    integ = np.flatnonzero(net.nodes[2].tau_t == 1.0)
    assert len(integ) == n_i
    w = net.nodes[3].weights[integ]
    side = [b for b in edges if b > 0] if e >= 0 else [-b for b in edges if b < 0][::-1]
    k = (n_i + 1) // 2 if e >= 0 else n_i // 2
    mids = [0.5 * (side[m] + (side[m + 1] if m + 1 < len(side) else 2 * side[m]))
            for m in range(k)]
    inside = [m for m in range(k) if abs(e) >= side[m]]
    r = np.sign(e) * (mids[inside[-1]] if inside else 0.0)
    c = ref_compile(net)
    prev = 0.0
    for _ in range(5):
        c.step(e)
        now = float(w @ c.get_state()["x"][integ])
        assert now - prev == pytest.approx(ki * 0.2 * r / 3.3, rel=1e-9, abs=1e-15)
        prev = now
    held = [float(w @ (c.step(0.0), c.get_state()["x"])[1][integ]) for _ in range(5)]
    assert held == [prev] * 5


def test_from_gains_uses_the_defaults_and_the_kind_s_gains_only():
    from snnir.templates import DEFAULTS, GAINS, from_gains

    a = from_gains("pid", DENSE, 30, {"kp": 1.5, "zeta": 9.0})
    b = template("pid", DENSE, 30, **{**DEFAULTS["pid"], "kp": 1.5})
    assert np.array_equal(to_genome(a), to_genome(b))
    for kind, box in GAINS.items():
        assert set(box) == set(DEFAULTS[kind])
        assert all(lo <= DEFAULTS[kind][g] <= hi for g, (lo, hi) in box.items())
    with pytest.raises(ValueError, match="at least 7 neurons"):
        template("pid", DENSE, 6)
