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
