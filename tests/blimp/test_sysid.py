"""System identification: known coefficients recovered from noisy synthetic logs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from blimp import sysid
from blimp.model import ContinuousModel, Plant, authors_30hz, default_plant
from nbcore.errors import UserError

from .conftest import synthetic_log


def test_lfilter_simulation_matches_the_recursion() -> None:
    p = default_plant()
    u = np.random.default_rng(0).normal(size=40)
    x = np.empty(40)
    x[0], x[1] = 0.3, 0.2
    for k in range(1, 39):
        x[k + 1] = p.step(x[k], x[k - 1], u[k], u[k - 1])
    assert np.allclose(sysid._sim(p.d1, p.d2, p.n1, p.n2, u, 0.3, 0.2), x, atol=1e-13)


@pytest.mark.parametrize("plant, noise", [(default_plant(), 0.1), (default_plant(), 0.2),
                                          (authors_30hz("V"), 0.1)])
def test_full_model_recovered(plant: Plant, noise: float) -> None:
    t, u, h = synthetic_log(plant, noise=noise, seed=3)
    fits = sysid.identify(sysid.check_log(t, u, h))
    f = fits["full"]
    got, want = f.plant, plant
    assert got.is_stable()
    assert abs(got.d1 - want.d1) < 2e-3 * (plant.dt / 0.2) and abs(got.d2 - want.d2) < 2e-3
    assert got.operating_point == pytest.approx(1.5, abs=0.1)
    cg, cw = ContinuousModel.from_plant(got), ContinuousModel.from_plant(want)
    assert cg.gain == pytest.approx(cw.gain, rel=0.05)
    assert cg.tau1 == pytest.approx(cw.tau1, rel=0.1)
    assert cg.tau2 == pytest.approx(cw.tau2, rel=0.15)
    # the simulated output is as good as the noise allows, on the held-out tail too
    assert f.errors["rmsae_holdout"] < 1.3 * noise
    # plain least squares on the noisy altitude would be far off (the reason for the method)
    n = h.size
    a = np.column_stack([-h[1:-1], -h[:-2], u[1:-1], u[:-2], np.ones(n - 2)])
    naive = np.linalg.lstsq(a, h[2:], rcond=None)[0]
    assert abs(naive[0] - want.d1) > 10 * abs(got.d1 - want.d1)


def test_paper_structure_recovered() -> None:
    plant = Plant.double_integrator(0.002, 0.0015)
    t, u, h = synthetic_log(plant, seconds=300, noise=0.1, seed=5)
    f = sysid.identify(sysid.check_log(t, u, h))["paper"]
    assert (f.plant.d1, f.plant.d2) == (-2.0, 1.0)
    assert f.plant.n1 == pytest.approx(0.002, rel=0.05)
    assert f.plant.n2 == pytest.approx(0.0015, rel=0.07)
    assert f.errors["rmsae_fit"] < 0.12


def test_uneven_sampling_is_resampled_and_gaps_refused() -> None:
    t, u, h = synthetic_log(default_plant(), seconds=200, noise=0.05, seed=2)
    jitter = np.random.default_rng(0).uniform(-0.02, 0.02, t.size)
    jitter[0] = 0
    log = sysid.check_log(t + jitter, u, h)
    assert log.resampled and "resampled" in log.notes[0] and log.dt == pytest.approx(0.2, abs=0.01)
    with pytest.raises(UserError, match="refusing"):
        sysid.check_log(t + jitter, u, h, resample=False)
    tg = t.copy()
    tg[500:] += 5.0                                   # a gap: two segments, not a resampling
    log = sysid.check_log(tg, u, h)
    assert log.segments == [(0, 500), (500, 1000)] and not log.resampled
    assert any("2 segments" in n for n in log.notes)


def test_flight_log_invalid_readings_skipped_and_split_into_segments() -> None:
    """A teleop or fly log: rows with valid 0 or no altitude are skipped, the log splits at
    them, each segment has its own initial deviations, and the plant is still recovered."""
    plant = default_plant()
    t, u, h = synthetic_log(plant, seconds=600, noise=0.02, seed=3)
    valid = np.ones(t.size)
    valid[1000:1040] = 0                              # an 8 s radar outage
    h = h.copy()
    h[2000:2010] = np.nan                             # empty altitude cells
    h[10] = np.nan                                    # one early: a short first segment
    log = sysid.check_log(t, u, h, valid=valid, altitude_column="altitude")
    assert log.skipped_rows == 40 + 10 + 1
    assert [b - a for a, b in log.segments] == [1000 - 11, 2000 - 1040, 3000 - 2010]
    assert any("shorter than" in n for n in log.notes)       # the 10 samples before t[10]
    assert np.all(np.isfinite(log.h))
    fit = log.fit_mask(0.2)
    assert [int(fit[a:b].sum()) for a, b in log.segments] == \
        [round(0.8 * (b - a)) for a, b in log.segments]
    full = sysid.identify(log)["full"]
    assert full.plant.d1 == pytest.approx(plant.d1, abs=0.01)
    assert full.errors["rmsae_holdout"] < 0.05


def test_flight_log_read_from_csv(tmp_path) -> None:
    """`read_log` on the columns `fly` writes (h_ref, altitude, valid, ...)."""
    t, u, h = synthetic_log(default_plant(), seconds=120, noise=0.02, seed=5)
    valid = (np.arange(t.size) % 200 > 5).astype(int)
    lines = ["# neuroblimp_version: test", "t,h_ref,h_true,altitude,valid,u"]
    for ti, ui, hi, vi in zip(t, u, h, valid):
        alt = f"{hi:.4f}" if vi else ""
        lines.append(f"{ti:.3f},1.5,{hi:.4f},{alt},{vi},{ui:.4f}")
    path = tmp_path / "flight.csv"
    path.write_text("\n".join(lines) + "\n")
    log = sysid.read_log(path)
    assert log.altitude_column == "altitude" and len(log.segments) == 3
    assert log.skipped_rows == int((valid == 0).sum())


@pytest.mark.parametrize("mutate, message", [
    (lambda t, u, h: (t, np.where(np.arange(u.size) == 7, np.nan, u), h), "NaN"),
    (lambda t, u, h: (t, u, np.full_like(h, np.nan)), "no valid"),
    (lambda t, u, h: (np.r_[t[:10], t[9], t[11:]], u, h), "not increasing"),
    (lambda t, u, h: (t[:30], u[:30], h[:30]), "too short"),
    (lambda t, u, h: (t[:80], u[:80], h[:80]), "too short"),
    (lambda t, u, h: (t, np.full_like(u, 1.0), h), "constant"),
])
def test_bad_logs(mutate, message) -> None:
    t, u, h = synthetic_log(default_plant(), seconds=100, seed=1)
    with pytest.raises(UserError, match=message) as exc:
        sysid.check_log(*mutate(t, u, h))
    assert "\n" not in str(exc.value)


def test_unexciting_input() -> None:
    """u that moves once, at the very end, cannot identify anything."""
    t, _, h = synthetic_log(default_plant(), seconds=100, seed=1)
    u = np.zeros_like(t)
    u[-1] = 1.0
    with pytest.raises(UserError, match="excite"):
        sysid.identify(sysid.check_log(t, u, h))


def test_unstable_plant_is_identified_as_unstable() -> None:
    p = Plant(-2.0 - 0.0004, 1.0, 0.002, 0.001)          # a pole just outside the circle
    assert not p.is_stable()
    t, u, h = synthetic_log(p, seconds=200, noise=0.05, seed=4)
    f = sysid.identify(sysid.check_log(t, u, h))["full"]
    assert not f.plant.is_stable()
    with pytest.raises(UserError, match="unstable"):
        f.plant.check_stable("identified full model")
    assert math.isinf(Plant.double_integrator(1, 1).dc_gain())
