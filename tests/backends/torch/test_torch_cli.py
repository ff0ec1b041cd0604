"""`neuroblimp train`, `ir from-torch` and `infer --backend torch` through the console script."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import make_net, run_cli

import snnir

torch = pytest.importorskip("torch")


def test_from_torch(tmp_path) -> None:  # noqa: ANN001
    layers = torch.nn.ModuleList([torch.nn.Linear(1, 3), torch.nn.Linear(3, 2),
                                  torch.nn.Linear(2, 1)])
    holder = torch.nn.Module()
    holder.layer = layers
    torch.save(holder.state_dict(), tmp_path / "ann.pth")
    torch.save(holder, tmp_path / "module.pth")
    r = run_cli("ir", "from-torch", "ann.pth", "-o", "ann.json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    net = snnir.load(tmp_path / "ann.json")
    np.testing.assert_array_equal(net.nodes[1].weights, layers[1].weight.detach().double())
    assert json.loads((tmp_path / "ann.json").read_text())["provenance"]["source"] == "ann.pth"
    r = run_cli("ir", "from-torch", "module.pth", "-o", "m.json", cwd=tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "torch.save(model.state_dict(), path)" in lines[0]
    assert not (tmp_path / "m.json").exists()


def test_train_and_infer(tmp_path) -> None:  # noqa: ANN001
    r = run_cli("train", "--controller", "ann", "--epochs", "3", "--restarts", "2",
                "--episodes", "1", "--final-episodes", "1", "--seed", "4", "--quiet",
                "--json", "-o", "run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    run = tmp_path / "run"
    assert {p.name for p in run.iterdir()} >= {"best.json", "logbook.csv", "loss.png",
                                               "run.json"}
    info = json.loads((run / "run.json").read_text())
    assert info["format"] == "neuroblimp-train-run" and info["provenance"]["seed"] == 4
    assert "train" in info["provenance"]["command"] and info["versions"]["torch"]
    assert info["result"]["fitness"] == summary["fitness"]
    best = snnir.load(run / "best.json")
    assert best.kind == "ann" and best.meta["fitness"] == summary["fitness"]
    lines = [ln for ln in (run / "logbook.csv").read_text().splitlines()
             if not ln.startswith("#")]
    assert lines[0].startswith("epoch,") and len(lines) == 1 + 4

    snnir.save(make_net("snn", 2), tmp_path / "snn.json")
    (tmp_path / "errors.csv").write_text("error\n0.5\n-0.2\n0.05\n1.0\n")
    r = run_cli("infer", "snn.json", "--errors", "errors.csv", "--backend", "torch", "-o",
                "u.csv", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    from nbcore.fileio import read_csv

    got = read_csv(tmp_path / "u.csv", required=["u"])["u"]
    want = snnir.reference.compile(make_net("snn", 2)).run([0.5, -0.2, 0.05, 1.0])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_train_refuses_bad_init(tmp_path) -> None:  # noqa: ANN001
    snnir.save(snnir.pid(1.0, 0.1, 2.0), tmp_path / "pid.json")
    r = run_cli("train", "--controller", "snn", "--init", "pid.json", "-o", "run",
                cwd=tmp_path)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "pid network" in r.stderr
