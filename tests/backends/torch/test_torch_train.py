"""Gradients through the closed loop, and training that reduces the loss."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PLANT_5HZ, make_genome, make_net

import snnir
from snnir import episode as E
from snnir.episode import Scenario
from snnir.genome import layout

torch = pytest.importorskip("torch")
from backends.torch.episode import closed_loop  # noqa: E402
from backends.torch.modules import Surrogate, from_networks  # noqa: E402
from backends.torch.train import TrainConfig, train  # noqa: E402

SMALL = {"episodes": 2, "final_episodes": 2, "n_setpoints": 3, "hold_s": 8.0}


@pytest.mark.parametrize("kind", ["snn", "ann", "pid"])
@pytest.mark.parametrize("truncate", [0, 10])
def test_gradients_flow_through_the_closed_loop(kind: str, truncate: int) -> None:
    nets = {"snn": make_net("snn", 11), "pid": snnir.pid(1.0, 0.2, 2.0),
            # small weights: an ANN saturated at +-u_max all episode has no gradient
            "ann": snnir.from_genome("ann", 0.3 * make_genome("ann", 11))}
    net = nets[kind]
    pop = from_networks([net], surrogate=Surrogate())
    refs = E.training_references(1, n_setpoints=3, hold_s=8.0)
    rmsae = closed_loop(pop, PLANT_5HZ, refs, np.zeros_like(refs), truncate=truncate)["rmsae"]
    rmsae.sum().backward()
    grad = pop.genome.grad
    assert grad is not None and torch.isfinite(grad).all()
    for name, sl in layout(kind).slices().items():
        assert grad[0, sl].abs().sum() > 0, name


def test_gradient_reaches_back_through_the_plant() -> None:
    """Without truncation, the error of the last steps depends on the first outputs."""
    pop = from_networks([snnir.pid(1.0, 0.0, 0.0)], surrogate=Surrogate())
    refs = np.full((1, 40), 1.0)
    h0 = torch.zeros(1, requires_grad=True)
    # a controller whose first output is scaled by h0 + 1 shows d(late error)/d(early u)
    orig = pop.step
    calls = {"k": 0}

    def step(p, s, e):  # noqa: ANN001, ANN202
        u, s = orig(p, s, e)
        calls["k"] += 1
        return (u * (h0 + 1.0) if calls["k"] == 1 else u), s

    pop.step = step  # type: ignore[method-assign]
    out = closed_loop(pop, PLANT_5HZ, refs, np.zeros_like(refs), record=True)
    (g,) = torch.autograd.grad(out["h"][0, 0, -1], h0)
    assert torch.isfinite(g).all() and g.abs().item() > 0


@pytest.mark.parametrize("kind", ["snn", "ann"])
def test_training_reduces_the_loss(kind: str) -> None:
    cfg = TrainConfig(controller=kind, epochs=12, restarts=3, seed=1, **SMALL)
    res = train(cfg, plant=PLANT_5HZ)
    assert res.fitness < res.initial_fitness
    assert len(res.logbook) == 13 and res.logbook[-1]["best"] == res.fitness
    lay = layout(kind)
    g = snnir.to_genome(res.best_net)
    assert np.all(g >= lay.low) and np.all(g <= lay.high)
    # the reported fitness is the numpy reference's on the final episodes
    from backends.torch.train import FINAL, derived_seed

    fin = derived_seed(1, FINAL)
    refs = E.training_references(fin, n_setpoints=3, hold_s=8.0, n_episodes=2)
    ref = E.evaluate_population(layout(kind), g,
                                Scenario(PLANT_5HZ, refs, 0.1, derived_seed(fin, 0)))[0]
    assert res.fitness == pytest.approx(ref, abs=1e-9)


def test_fine_tuning_starts_at_the_network(tmp_path) -> None:  # noqa: ANN001
    net = make_net("ann", 5)
    path = tmp_path / "net.json"
    snnir.save(net, path)
    cfg = TrainConfig(controller="ann", epochs=3, restarts=1, lr=0.002, init=str(path),
                      **SMALL)
    res = train(cfg, plant=PLANT_5HZ)
    assert res.logbook[0]["fitness_min"] == res.initial_fitness
    assert res.fitness <= res.initial_fitness
    assert res.best_net.meta["init"] == str(path)


def test_bad_settings() -> None:
    from nbcore.errors import UserError

    with pytest.raises(UserError, match="epochs"):
        train(TrainConfig(epochs=-1), plant=PLANT_5HZ)
    with pytest.raises(UserError, match="lr"):
        train(TrainConfig(lr=float("nan")), plant=PLANT_5HZ)
