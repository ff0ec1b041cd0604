"""evolve.cmaes: pycma's constants, pycma-like convergence, restarts, bit-exact resume."""

from __future__ import annotations

import numpy as np
import pytest

from evolve.cmaes import CMAConfig, Constants, Restarts, from_domain, minimize, to_domain


def sphere(x, _i=0):
    return np.sum(x * x, axis=1)


def rosenbrock(x, _i=0):
    return np.sum(100 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (1 - x[:, :-1]) ** 2, axis=1)


@pytest.mark.parametrize("n", [3, 10, 80])
def test_constants_are_pycmas(n):
    cma = pytest.importorskip("cma")
    es = cma.CMAEvolutionStrategy(np.zeros(n), 0.5, {"verbose": -9, "CMA_active": False})
    c = Constants.of(n)
    assert c.lam == es.popsize and c.mu == es.sp.weights.mu
    assert np.allclose(c.weights, np.asarray(es.sp.weights)[: c.mu], rtol=1e-12)
    for ours, theirs in ((c.mueff, es.sp.weights.mueff), (c.cc, es.sp.cc), (c.c1, es.sp.c1),
                         (c.cmu, es.sp.cmu), (c.cs, es.adapt_sigma.cs),
                         (c.damps, es.adapt_sigma.damps)):
        assert ours == pytest.approx(theirs, rel=1e-12)


def _evals_to(f, x0, sigma0, target, seed):
    opt = Restarts.start(CMAConfig(sigma0=sigma0, budget=200_000, restarts="none",
                                   tolx=1e-14, tolfun=0, stagnation=0, seed=seed), x0)
    while opt.step(f) and opt.best_f > target:
        pass
    return opt.evals if opt.best_f <= target else np.inf


def _pycma_evals_to(f, x0, sigma0, target, seed):
    cma = pytest.importorskip("cma")
    rng = np.random.default_rng(seed)
    es = cma.CMAEvolutionStrategy(x0, sigma0, {"verbose": -9, "CMA_active": False,
                                               "randn": lambda *s: rng.standard_normal(s),
                                               "seed": seed + 1,
                                               "ftarget": target, "tolfun": 0, "tolx": 1e-14})
    while not es.stop():
        x = np.array(es.ask())
        es.tell(list(x), f(x).tolist())
    return es.result.evaluations if es.result.fbest <= target else np.inf


@pytest.mark.parametrize("fun,n,x0,sigma0", [(sphere, 10, 1.0, 0.5),
                                             (rosenbrock, 8, 0.0, 0.3)])
def test_converges_like_pycma(fun, n, x0, sigma0):
    ours = [_evals_to(fun, np.full(n, x0), sigma0, 1e-8, s) for s in range(5)]
    theirs = [_pycma_evals_to(fun, np.full(n, x0), sigma0, 1e-8, s) for s in range(5)]
    assert np.all(np.isfinite(ours)) and np.all(np.isfinite(theirs))
    ratio = np.median(ours) / np.median(theirs)
    assert 0.75 < ratio < 1.33, (ours, theirs)


def test_resume_is_bit_exact(tmp_path):
    cfg = CMAConfig(sigma0=0.3, budget=4000, restarts="bipop", flat=10, stagnation=8,
                    tolx=3e-2, seed=5)
    x0 = np.full(6, 0.5)

    def noisy(x, i):
        return rosenbrock(x) + 1e-3 * np.sin(i + np.arange(x.shape[0]))

    full = minimize(noisy, x0, cfg)
    ck = tmp_path / "ck"
    opt = Restarts.start(cfg, x0)
    for _ in range(37):
        opt.step(noisy)
    opt.save(ck)
    resumed = minimize(noisy, x0, cfg, checkpoint=ck)
    assert resumed.evals == full.evals and resumed.restart == full.restart
    assert resumed.best_f == full.best_f and np.array_equal(resumed.best_x, full.best_x)
    assert np.array_equal(resumed.run.C, full.run.C) and resumed.run.sigma == full.run.sigma
    assert resumed.log == full.log and resumed.rng_state == full.rng_state
    assert full.restart >= 2          # the restarts (and BIPOP's small regime) were exercised


def test_stagnation_restart_fires_with_dead_genes():
    """Half of the genes do nothing: tolx never fires, the stagnation criterion does."""
    cfg = CMAConfig(sigma0=0.3, budget=20_000, restarts="ipop", tolx=1e-9, flat=10_000,
                    stagnation=20, seed=1)
    opt = minimize(lambda x, i: sphere(x[:, :3]) + 1e-6 * np.cos(i), np.full(6, 0.5), cfg)
    assert opt.log and opt.log[0]["stop"] == "stagnation"


def test_boundary_transform():
    low, high = np.array([0.0, -5.0]), np.array([1.0, 5.0])
    s = np.array([[0.25, 0.5], [1.25, -0.25], [-0.5, 2.5]])
    x = to_domain(s, low, high)
    assert np.allclose(x, [[0.25, 0.0], [0.75, -2.5], [0.5, 0.0]])
    assert np.all(x >= low) and np.all(x <= high)
    assert np.allclose(to_domain(from_domain(x, low, high), low, high), x)
