"""`neuroblimp identify` and `neuroblimp simulate` through the installed console script."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import snnir
from blimp.model import Plant, default_plant
from nbcore.fileio import read_csv, write_csv

from .conftest import synthetic_log

EXE = str(Path(sys.executable).with_name("neuroblimp"))


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([EXE, *args], capture_output=True, text=True, cwd=cwd, timeout=120)


def write_log(path: Path, t, u, h, col: str = "h") -> None:
    write_csv(path, ["t", "u", col], zip(t.tolist(), u.tolist(), h.tolist()))


def test_identify_writes_plant_json_and_png(tmp_path: Path) -> None:
    t, u, h = synthetic_log(default_plant(), seconds=400, noise=0.1, seed=8)
    write_log(tmp_path / "log.csv", t, u, h, col="altitude")
    r = run("identify", "log.csv", "-o", "plant.json", "--png", "fig.png", "--json",
            cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["full"]["stable"] and out["log"]["altitude_column"] == "altitude"
    assert abs(out["full"]["d1"] - default_plant().d1) < 3e-3
    assert out["paper"]["d1"] == -2.0
    p = Plant.load(tmp_path / "plant.json")
    assert p.dt == 0.2 and p.structure == "full" and p.provenance["command"]
    assert (tmp_path / "fig.png").read_bytes()[:4] == b"\x89PNG"
    # a 30 Hz request converts through the continuous model
    r = run("identify", "log.csv", "-o", "p30.json", "--dt", "0.0333333333333", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert Plant.load(tmp_path / "p30.json").dt == pytest.approx(1 / 30)


def test_identify_errors_are_one_line(tmp_path: Path) -> None:
    (tmp_path / "bad.csv").write_text("t,u\n0,1\n")
    r = run("identify", "bad.csv", cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "altitude" in r.stderr
    t, u, h = synthetic_log(default_plant(), seconds=100, seed=1)
    write_log(tmp_path / "flat.csv", t, np.zeros_like(u), h)
    r = run("identify", "flat.csv", cwd=tmp_path)
    assert r.returncode == 2 and "constant" in r.stderr and r.stderr.count("\n") == 1
    p = Plant(-2.0004, 1.0, 0.002, 0.001)
    t, u, h = synthetic_log(p, seconds=200, noise=0.05, seed=4)
    write_log(tmp_path / "unstable.csv", t, u, h)
    r = run("identify", "unstable.csv", cwd=tmp_path)
    assert r.returncode == 2 and "unstable" in r.stderr and r.stderr.count("\n") == 1
    r = run("identify", "unstable.csv", "--structure", "paper", "-o", "di.json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert Plant.load(tmp_path / "di.json").structure == "double_integrator"


def test_simulate(tmp_path: Path) -> None:
    net = snnir.from_genome("pid", [2.0, 0.05, 6.0])
    snnir.save(net, tmp_path / "pid.json")
    r = run("simulate", "pid.json", "--waypoints", "2,1", "--hold", "20", "--seed", "4",
            "--json", "-o", "out", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    for k in ("rmsae", "control_effort", "total_variation", "overshoot", "settling_time",
              "time_in_band"):
        assert isinstance(m[k], float)
    assert m == json.loads((tmp_path / "out" / "metrics.json").read_text())
    traj = read_csv(tmp_path / "out" / "trajectory.csv",
                    required=("t", "h_ref", "h_true", "altitude", "u"))
    assert traj["t"].size == 200 and traj["h_ref"][0] == 2.0
    # the file reproduces the in-process simulation (and so SPEC's episode) exactly
    from blimp.sim import simulate, waypoint_schedule
    from snnir.reference import compile as ref_compile

    res = simulate(ref_compile(net), default_plant(), waypoint_schedule([2, 1], 20), 0.1, 4)
    assert np.array_equal(traj["h_true"], res["h"][0])
    assert m["rmsae"] == pytest.approx(res["rmsae"][0], rel=1e-12)
    assert (tmp_path / "out" / "simulate.png").exists()
    r = run("simulate", "pid.json", "--training", "--actuator", "--duty-levels", "100",
            "--dropout", "0.1", "--no-png", "-o", "out2", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "u_applied" in read_csv(tmp_path / "out2" / "trajectory.csv")


def test_simulate_refusals(tmp_path: Path) -> None:
    snnir.save(snnir.from_genome("pid", [1.0, 0.1, 2.0], dt=0.1), tmp_path / "fast.json")
    r = run("simulate", "fast.json", "-o", "out", cwd=tmp_path)
    assert r.returncode == 2 and "differs from the plant" in r.stderr
    assert r.stderr.count("\n") == 1
    snnir.save(snnir.from_genome("pid", [1.0, 0.1, 2.0]), tmp_path / "pid.json")
    obj = default_plant().to_dict()
    del obj["d1"]
    (tmp_path / "p.json").write_text(json.dumps(obj))
    r = run("simulate", "pid.json", "--plant", "p.json", "-o", "out", cwd=tmp_path)
    assert r.returncode == 2 and "$.d1" in r.stderr and r.stderr.count("\n") == 1
    r = run("simulate", "pid.json", "--backend", "nope", "-o", "out", cwd=tmp_path)
    assert r.returncode == 2 and "invalid choice: 'nope'" in r.stderr
