"""Closed-loop simulation against SPEC's episode, schedules, and the HIL simulator."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import snnir
from blimp.actuator import ActuatorConfig
from blimp.model import Plant, authors_30hz, default_plant
from blimp.sensor import SensorConfig
from blimp.sim import (
    BlimpSimulator,
    check_dt,
    parse_waypoints,
    simulate,
    training_schedule,
    waypoint_schedule,
)
from nbcore.errors import UserError
from snnir.episode import run_episodes, training_references
from snnir.genome import layout, random_genomes
from snnir.reference import compile as ref_compile


@settings(max_examples=6, deadline=None)
@given(st.sampled_from(["snn", "ann", "pid"]), st.integers(0, 2**32 - 1),
       st.sampled_from([0.0, 0.1, 0.3]))
def test_reproduces_spec_episode_exactly(kind: str, seed: int, noise: float) -> None:
    rng = np.random.default_rng(seed)
    net = snnir.from_genome(kind, random_genomes(layout(kind), 1, rng)[0])
    plant = default_plant()
    refs = training_references(seed, n_episodes=2, n_setpoints=3)
    want = run_episodes(net, plant.linear(), refs, noise, seed)
    got = simulate(ref_compile(net), plant, refs, noise, seed)
    for k in ("rmsae", "h", "altitude", "u"):
        assert np.array_equal(got[k], want[k]), k
    assert np.array_equal(got["u_applied"], got["u"])


def test_double_integrator_plant_matches_too() -> None:
    net = snnir.from_genome("pid", [2.0, 0.1, 5.0])
    p = Plant.double_integrator(0.01, 0.01)
    refs = training_references(1)
    assert np.array_equal(simulate(ref_compile(net), p, refs, 0.1, 2)["h"],
                          run_episodes(net, p.linear(), refs, 0.1, 2)["h"])


def test_dt_mismatch_is_refused() -> None:
    net = snnir.from_genome("pid", [1.0, 0.1, 2.0], dt=0.1)
    with pytest.raises(UserError, match="differs from the plant"):
        check_dt(net, default_plant())
    with pytest.raises(TypeError, match="compile the network first"):
        simulate(net, default_plant(), np.ones((1, 10)))


def test_schedules() -> None:
    w = waypoint_schedule()
    assert w.shape == (1, 1500) and w[0, 0] == 3.0 and w[0, -1] == 1.5
    assert np.array_equal(training_schedule(4), training_references(4))
    assert parse_waypoints("3, 2,1") == (3.0, 2.0, 1.0)
    with pytest.raises(UserError):
        parse_waypoints("3,x")
    with pytest.raises(UserError):
        waypoint_schedule([1.0], hold_s=0.0)


def test_extras_change_the_run_but_not_the_noise() -> None:
    ctl = ref_compile(snnir.from_genome("pid", [2.0, 0.05, 6.0]))
    plant = default_plant()
    refs = waypoint_schedule([2.0, 1.0], 30.0)
    base = simulate(ctl, plant, refs, 0.1, 3)
    act = simulate(ctl, plant, refs, 0.1, 3, actuator=ActuatorConfig())
    assert not np.array_equal(act["h"], base["h"])
    assert np.all(np.abs(act["u_applied"]) <= 3.3 + 1e-12)
    # with dropouts the controller sees held readings, yet the first step is SPEC's
    sens = simulate(ctl, plant, refs, seed=3, sensor=SensorConfig(0.1, dropout_p=0.3))
    assert sens["altitude"][0, 0] == base["altitude"][0, 0]
    delayed = simulate(ctl, plant, refs, seed=3, sensor=SensorConfig(0.0, delay_steps=5))
    assert delayed["rmsae"][0] > 0


def test_hil_simulator_matches_the_5hz_model_at_ticks() -> None:
    """The 30 Hz model with u held 0.2 s equals the 5 Hz ZOH model at every tick."""
    sim = BlimpSimulator()
    assert sim.plant.dt == pytest.approx(1 / 30)
    rng = np.random.default_rng(0)
    u = rng.uniform(-3.3, 3.3, 150)
    ticks = [sim.advance(x, 0.2) for x in u]
    five = default_plant().simulate(u)
    assert np.allclose(ticks, np.r_[five[1:], default_plant().step(
        five[-1], five[-2], u[-1], u[-2])], atol=1e-8)
    assert sim.t == pytest.approx(30.0)


def test_hil_simulator_carries_fractional_time() -> None:
    a, b = BlimpSimulator(h0=1.0), BlimpSimulator(h0=1.0)
    for _ in range(30):
        a.advance(1.0, 0.25)
    for _ in range(15):
        b.advance(1.0, 0.5)
    assert a.altitude == b.altitude and a.t == pytest.approx(7.5)
    assert a.altitude > 1.0
    b.reset()
    assert b.altitude == 1.0 and b.t == 0.0


def test_hil_simulator_with_actuator_and_other_plants() -> None:
    s = BlimpSimulator(actuator=ActuatorConfig())
    s.advance(0.2, 5.0)
    assert s.altitude == 0.0                       # inside the dead zone
    s5 = BlimpSimulator(default_plant())            # a 5 Hz plant runs at its own step
    s5.advance(1.0, 1.0)
    assert s5.altitude == pytest.approx(default_plant().simulate(np.ones(6))[-1])
    fine = BlimpSimulator(default_plant(), dt=1 / 30)
    fine.advance(1.0, 1.0)
    assert fine.altitude == pytest.approx(s5.altitude, rel=1e-6)
    assert BlimpSimulator(authors_30hz("speed")).plant.input_unit == "V"
