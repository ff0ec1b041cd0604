"""The plant model: default coefficients, conversions, plant.json, domain randomization."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from blimp import model as M
from blimp.model import ContinuousModel, Plant, authors_30hz, default_plant, randomized_plants
from nbcore.errors import UserError


def test_default_literals_recomputed_with_scipy() -> None:
    p30 = authors_30hz("speed")
    (b1, b0), (a1, a0) = p30.continuous_tf()
    for got, want in ((b1, M.AUTHORS_CONT_B1), (b0, M.AUTHORS_CONT_B0),
                      (a1, M.AUTHORS_CONT_A1), (a0, M.AUTHORS_CONT_A0)):
        assert got == pytest.approx(want, rel=1e-9, abs=0)
    d1, d2, n1, n2 = M.zoh(b1, b0, a1, a0, 0.2)
    d = default_plant()
    assert d.d1 == pytest.approx(d1, abs=1e-12)
    assert d.d2 == pytest.approx(d2, abs=1e-12)
    assert d.n1 == pytest.approx(n1 * M.SPEED_PER_VOLT, abs=1e-12)
    assert d.n2 == pytest.approx(n2 * M.SPEED_PER_VOLT, abs=1e-12)
    # and through the public resampling path
    r = p30.resample(0.2).in_volts()
    assert np.allclose([r.d1, r.d2, r.n1, r.n2], [d.d1, d.d2, d.n1, d.n2], atol=1e-12, rtol=0)


def test_default_matches_the_issue_and_facts() -> None:
    d = default_plant()
    assert np.round([d.n1, d.n2], 6).tolist() == [-0.014989, 0.020243]
    assert np.round([d.d1, d.d2], 6).tolist() == [-1.942617, 0.943260]
    assert d.dt == 0.2 and d.input_unit == "V" and d.is_stable()
    # docs/REFERENCES.md's rounded continuous model
    assert M.AUTHORS_CONT_B1 == pytest.approx(-0.02997, abs=5e-6)
    assert M.AUTHORS_CONT_B0 == pytest.approx(0.04463, abs=5e-6)
    assert M.AUTHORS_CONT_A1 == pytest.approx(0.29207, abs=5e-6)
    assert M.AUTHORS_CONT_A0 == pytest.approx(0.016530, abs=5e-7)
    c = M.AUTHORS_CONTINUOUS
    assert c.gain == pytest.approx(2.70, abs=0.01)
    assert c.tau1 == pytest.approx(13.0, abs=0.1) and c.tau2 == pytest.approx(4.64, abs=0.02)
    assert c.zero == pytest.approx(1.489, abs=0.001)
    assert np.sort(authors_30hz().poles().real) == pytest.approx([0.99285, 0.99744], abs=1e-5)


@pytest.mark.parametrize("u", [1.0, -2.5])
def test_30hz_and_5hz_step_responses_agree(u: float) -> None:
    """A held step: the 5 Hz ZOH model equals the 30 Hz one at every 6th sample."""
    p30, p5 = authors_30hz("V"), default_plant()
    n5 = 300                                  # 60 s
    y30 = p30.simulate(np.full(6 * n5, u))
    y5 = p5.simulate(np.full(n5, u))
    assert np.allclose(y30[::6], y5, rtol=1e-7, atol=1e-9)
    assert abs(y5[-1]) > 1.0                  # it moved: not a trivially zero comparison


def test_double_integrator_and_linear() -> None:
    p = Plant.double_integrator(0.01, 0.012)
    assert p.structure == "double_integrator" and not p.is_stable()
    lin = p.linear()
    from snnir.episode import LinearPlant

    assert lin == LinearPlant.double_integrator(0.01, 0.012)
    r = p.resample(1 / 30).resample(0.2)
    assert r.structure == "double_integrator"
    assert (r.n1, r.n2) == pytest.approx((0.01, 0.012), rel=1e-9)
    sp = authors_30hz("speed")
    assert sp.linear().n1 == pytest.approx(sp.n1 * 10 / 3.3)


def test_plant_json_roundtrip(tmp_path) -> None:
    p = default_plant()
    path = tmp_path / "plant.json"
    p.save(path, seed=3)
    q = Plant.load(path)
    assert q == p and q.provenance["seed"] == 3
    obj = json.loads(path.read_text())
    assert obj["format"] == "neuroblimp-plant" and obj["structure"] == "full"


@pytest.mark.parametrize("patch, where", [
    ({"d1": None}, "$.d1"), ({"d2": "x"}, "$.d2"), ({"dt": -1}, "$.dt"),
    ({"input_unit": "A"}, "$.input_unit"), ({"bogus": 1}, "$.bogus"),
    ({"structure": "double_integrator"}, "$.structure"), ({"version": 9}, "$.version"),
])
def test_plant_json_errors_name_the_path(tmp_path, patch, where) -> None:
    obj = default_plant().to_dict()
    obj.update(patch)
    obj = {k: v for k, v in obj.items() if v is not None}
    path = tmp_path / "p.json"
    path.write_text(json.dumps(obj))
    with pytest.raises(UserError) as exc:
        Plant.load(path)
    assert exc.value.where == f"{path}: {where}" or (where == "$.d1" and "$.d1" in str(exc.value))
    assert "\n" not in str(exc.value)


def test_plant_json_bad_text(tmp_path) -> None:
    path = tmp_path / "p.json"
    path.write_text('{"d1": NaN}')
    with pytest.raises(UserError, match="NaN"):
        Plant.load(path)
    path.write_text("{")
    with pytest.raises(UserError, match="invalid JSON"):
        Plant.load(path)
    with pytest.raises(UserError, match="not found"):
        Plant.load(tmp_path / "missing.json")


@settings(max_examples=200, deadline=None)
@given(st.floats(-2.5, 2.5), st.floats(-1.5, 1.5))
def test_stability_is_roots_inside_unit_circle(d1: float, d2: float) -> None:
    p = Plant(d1, d2, 0.0, 1.0)
    radius = float(np.max(np.abs(p.poles())))
    if abs(radius - 1.0) > 1e-6:
        assert p.is_stable() == (radius < 1.0)


@settings(max_examples=15, deadline=None)
@given(st.floats(0.0, 40.0), st.integers(0, 2**31))
def test_randomized_plants_perturb_the_continuous_model(pct: float, seed: int) -> None:
    """Each continuous parameter moves by at most pct %; (up to 40 % the two time constants
    cannot swap places, so they can be compared in order)."""
    plants = randomized_plants(8, pct, seed, unit="speed")
    base = M.AUTHORS_CONTINUOUS
    for p in plants:
        assert p.is_stable() and p.dt == 0.2 and p.input_unit == "speed"
        c = ContinuousModel.from_plant(p)
        for name in ("gain", "tau1", "tau2", "zero"):
            ratio = getattr(c, name) / getattr(base, name)
            assert abs(ratio - 1) <= pct / 100 + 1e-6, name
            assert getattr(c, name) == pytest.approx(p.meta[name], rel=1e-6)
    assert randomized_plants(3, pct, seed, unit="speed") == plants[:3]       # reproducible
    v = randomized_plants(1, pct, seed)[0]
    assert v.input_unit == "V" and v.n1 == pytest.approx(plants[0].n1 * M.SPEED_PER_VOLT)


def test_zero_perturbation_is_the_default() -> None:
    (p,) = randomized_plants(1, 0.0, 0)
    d = default_plant()
    assert np.allclose([p.d1, p.d2, p.n1, p.n2], [d.d1, d.d2, d.n1, d.n2], atol=1e-13)
    with pytest.raises(UserError):
        randomized_plants(1, 100.0, 0)


def test_default_plant_needs_only_numpy() -> None:
    code = ("import sys; sys.modules['scipy'] = None; sys.modules['matplotlib'] = None\n"
            "from blimp.model import default_plant, authors_30hz\n"
            "from blimp.sim import BlimpSimulator\n"
            "from blimp.actuator import ActuatorMapping\n"
            "p = default_plant(); s = BlimpSimulator(); s.advance(1.0, 0.2)\n"
            "print(p.linear().d1, ActuatorMapping().command(1.0).duty[0])\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.startswith("-1.94")
