"""The plant as a Lava process in the loop, against SPEC's episode with the pipeline's delay."""

from __future__ import annotations

import numpy as np
import pytest

from backends.loihi_stub import lower
from backends.loihi_stub.closed_loop import lava_episode, reference_episode
from snnir.episode import run_episodes, training_references
from snnir.fixed import compile as fixed_compile
from snnir.reference import compile as ref_compile


def test_reference_episode_without_delay_is_spec(make_nets, plant):
    (net,) = make_nets(1, 30)
    refs = training_references(1, hold_s=6.0)[0]
    spec = run_episodes(net, plant, refs[None], 0.1, 5)
    ours = reference_episode(ref_compile(net), plant, refs, noise_std=0.1, seed=5)
    np.testing.assert_array_equal(ours["h"], spec["h"][0])
    assert ours["rmsae"] == pytest.approx(float(spec["rmsae"][0]), abs=1e-12)


@pytest.mark.parametrize("mode", ["float", "fixed"])
def test_lava_loop_is_the_spec_loop_delayed_by_the_latency(make_nets, plant, mode):
    nets = make_nets(2, 31)
    refs = training_references(2, hold_s=4.0)[0]          # 200 steps, 10 set-points
    plan = lower(nets, mode)
    res = lava_episode(plan, plant, refs, noise_std=0.1, seed=3)
    assert res["latency"] == plan.latency == 2
    for b, net in enumerate(nets):
        ctrl = ref_compile(net) if mode == "float" else fixed_compile(net)
        delayed = reference_episode(ctrl, plant, refs, noise_std=0.1, seed=3,
                                    delay=plan.latency)
        now = reference_episode(ctrl, plant, refs, noise_std=0.1, seed=3)
        if mode == "fixed":
            np.testing.assert_array_equal(res["h"][b], delayed["h"])
        else:
            np.testing.assert_allclose(res["h"][b], delayed["h"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(res["u"][b, :-1], delayed["u"][:-1], rtol=0, atol=1e-9)
        assert res["rmsae"][b] == pytest.approx(delayed["rmsae"], abs=1e-9)
        # the CPU loop (no pipeline) is a different trajectory
        assert np.max(np.abs(res["h"][b] - now["h"])) > 1e-6
