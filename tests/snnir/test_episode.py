"""SPEC's closed-loop episode: order of events, RMSAE, noise, batch = single."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PLANT_5HZ, make_genome, make_net

import snnir
from snnir import episode as E
from snnir.episode import Scenario
from snnir.genome import layout
from snnir.noise import episode_noise


def manual_episode(net, plant, ref, noise):
    ctl = snnir.reference.compile(net)
    h, h_prev, u_prev, sq, us = 0.0, 0.0, 0.0, 0.0, []
    for k in range(ref.shape[0]):
        e = ref[k] - (h + noise[k])
        u = ctl.step(e)
        us.append(u)
        sq += (ref[k] - h) ** 2
        h, h_prev = -plant.d1 * h - plant.d2 * h_prev + plant.n1 * u + plant.n2 * u_prev, h
        u_prev = u
    return np.sqrt(sq / ref.shape[0]), np.array(us)


def test_episode_matches_written_loop(kind: str) -> None:
    import snnir.reference  # noqa: F401

    net = make_net(kind, seed=2)
    refs = E.training_references(5)
    res = E.run_episodes(net, PLANT_5HZ, refs, 0.1, seed=9)
    rmsae, us = manual_episode(net, PLANT_5HZ, refs[0], episode_noise(9, 1, 750, 0.1)[0])
    assert res["rmsae"][0] == pytest.approx(rmsae, rel=1e-12)
    np.testing.assert_allclose(res["u"][0], us, atol=1e-12)


def test_first_step_sees_zero_altitude_and_plant_delay() -> None:
    net = snnir.pid(1.0, 0.0, 0.0)
    res = E.run_episodes(net, E.LinearPlant(-1.0, 0.0, 1.0, 0.0), np.full((1, 3), 2.0))
    # h_0 = 0, u_0 = 2; h_1 = h_0 + u_0 = 2, u_1 = 0; h_2 = 2
    assert res["h"][0].tolist() == [0.0, 2.0, 2.0]
    assert res["u"][0].tolist() == [2.0, 0.0, 0.0]
    assert res["rmsae"][0] == pytest.approx(np.sqrt(4 / 3))


def test_population_is_mean_over_episodes() -> None:
    g = np.stack([make_genome("snn", s) for s in range(4)])
    refs = E.training_references(3, n_episodes=3)
    per = E.evaluate_population(layout("snn"), g,
                                Scenario(PLANT_5HZ, refs, 0.1, 4), per_episode=True)
    mean = E.evaluate_population(layout("snn"), g, Scenario(PLANT_5HZ, refs, 0.1, 4))
    assert per.shape == (4, 3)
    np.testing.assert_array_equal(mean, per.mean(axis=1))
    for i in range(4):
        single = E.run_episodes(snnir.from_genome("snn", g[i]), PLANT_5HZ, refs, 0.1, 4)
        np.testing.assert_array_equal(single["rmsae"], per[i])


def test_schedules() -> None:
    tr = E.training_references(1)
    assert tr.shape == (1, 750) and len(np.unique(tr)) == 10
    assert tr.min() >= 0 and tr.max() <= 3
    np.testing.assert_array_equal(tr, E.training_references(1))
    wp = E.waypoint_references()
    assert wp.shape == (1, 1500) and wp[0, 0] == 3.0 and wp[0, -1] == 1.5


def test_dt_mismatch_refused() -> None:
    net = snnir.pid(1, 0, 0, dt=0.1)
    with pytest.raises(ValueError, match="dt"):
        E.run_episodes(net, PLANT_5HZ, np.zeros((1, 5)))
