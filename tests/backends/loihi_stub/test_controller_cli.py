"""The controller protocol, `neuroblimp infer --backend lava|lava-fixed`, the compile target,
the hardware stub and the Lava-only-here rule."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import snnir
from backends import registry
from backends.loihi_stub import compile as lava_compile
from backends.loihi_stub.export import write_target
from backends.loihi_stub.graph import LOIHI_NOT_INSTALLED, lava_loihi_available
from nbcore.errors import UserError
from snnir.fixed import compile as fixed_compile
from snnir.reference import compile as ref_compile

ROOT = Path(__file__).resolve().parents[3]


def run_cli(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    """The `neuroblimp` command of this checkout."""
    return subprocess.run([sys.executable, "-m", "neuroblimp.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def test_registry_points_here():
    for name, mode in (("lava", "float"), ("lava-fixed", "fixed")):
        entry = registry.get(registry.EXECUTOR, name)
        assert entry.resolve().__module__ == "backends.loihi_stub"
        assert dict(entry.options) == {"mode": mode}
    assert registry.get(registry.TARGET, "lava").resolve() is write_target


def test_run_record_is_aligned_and_step_lags_by_latency(make_nets, make_errors):
    (net,) = make_nets(1, 40)
    e = make_errors(1, 25, 40)[0]
    c = registry.compile(net, "lava")
    assert c.latency == 2 and c.backend == "lava"
    rec = c.run_record(e)
    ref = ref_compile(net).run_record(e)
    np.testing.assert_allclose(rec["u"], ref["u"], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(rec["spikes"], ref["spikes"])
    r = ref_compile(net)
    r.run(e)
    assert c.counters() == r.counters()
    c.reset()
    stepped = np.array([c.step(x) for x in e])
    c.close()
    np.testing.assert_array_equal(stepped[:2], 0.0)
    np.testing.assert_allclose(stepped[2:], rec["u"][:-2], rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="finite"):
        c.run([0.1, float("nan")])


def test_fixed_controller_takes_a_quantized_network(make_nets, make_errors):
    from snnir.quantize import quantize

    (net,) = make_nets(1, 41)
    e = make_errors(1, 30, 41)[0]
    q = quantize(net)
    u = registry.compile(q, "lava-fixed").run(e)
    np.testing.assert_array_equal(u, fixed_compile(q).run(e))


def test_non_snn_and_hardware_errors(make_nets):
    with pytest.raises(UserError, match="SNNs only"):
        lava_compile(snnir.from_genome("pid", [1.0, 0.1, 0.5]))
    (net,) = make_nets(1, 42)
    if not lava_loihi_available():
        with pytest.raises(UserError) as exc:
            lava_compile(net, "fixed", hardware=True)
        assert str(exc.value) == LOIHI_NOT_INSTALLED
        assert "\n" not in str(exc.value)


def test_infer_cli_outputs_are_aligned(make_nets, make_errors, tmp_path):
    (net,) = make_nets(1, 43)
    path = tmp_path / "net.json"
    path.write_text(json.dumps(net.to_dict()))
    e = make_errors(1, 20, 43)[0]
    csv = tmp_path / "e.csv"
    csv.write_text("error\n" + "\n".join(repr(float(x)) for x in e) + "\n")
    want = {"lava": ref_compile(net).run(e), "lava-fixed": fixed_compile(net).run(e)}
    for backend, u_ref in want.items():
        out = tmp_path / f"{backend}.csv"
        p = run_cli("infer", str(path), "--errors", str(csv), "--backend", backend, "-o",
                    str(out), "--json", cwd=ROOT)
        assert p.returncode == 0, p.stderr
        rows = [ln.split(",") for ln in out.read_text().splitlines()
                if ln and not ln.startswith("#")]
        u = np.array([float(r[2]) for r in rows[1:]])
        if backend == "lava":
            np.testing.assert_allclose(u, u_ref, rtol=0, atol=1e-9)
        else:
            np.testing.assert_array_equal(u, u_ref)


def test_compile_cli_writes_graph_and_report(make_nets, tmp_path):
    (net,) = make_nets(1, 44)
    path = tmp_path / "net.json"
    path.write_text(json.dumps(net.to_dict()))
    out = tmp_path / "lava"
    p = run_cli("compile", str(path), "--target", "lava", "-o", str(out), "--json", cwd=ROOT)
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert summary["latency"] == {"float": 2, "fixed": 2}
    graph = json.loads((out / "graph.json").read_text())
    assert graph["format"] == "neuroblimp-lava-graph" and graph["version"] == 1
    fixed = graph["graphs"]["fixed"]
    names = {q["name"] for q in fixed["processes"]}
    for c in fixed["connections"]:
        assert c["src"].split(".")[0] in names and c["dst"].split(".")[0] in names
    lif = [q for q in fixed["processes"] if q["type"] == "LIF"]
    assert all(isinstance(q["params"]["vth"], int) for q in lif)
    res = json.loads((out / "resources.json").read_text())["reports"]
    for mode in ("float", "fixed"):
        r = res[mode]
        assert r["neurons"] == 10 and r["neuro_cores"] == r["lif_processes"]
        assert r["synapses"] <= 5 * 10 + 5
        assert r["synaptic_memory_bits"] == 8 * r["synapses"]
        assert r["spikes"]["spikes_per_step_mean"] >= 1.0
    bad = tmp_path / "pid.json"
    bad.write_text(json.dumps(snnir.from_genome("pid", [1.0, 0.1, 0.5]).to_dict()))
    p = run_cli("compile", str(bad), "--target", "lava", "-o", str(out), "--force")
    assert p.returncode == 2 and "SNNs only" in p.stderr and "Traceback" not in p.stderr


def test_lava_is_imported_only_inside_the_backend():
    code = ("import sys, backends, backends.loihi_stub, backends.loihi_stub.passes, "
            "backends.loihi_stub.export, backends.loihi_stub.resources, snnir, neuroblimp.cli;"
            "neuroblimp.cli.build_parser();"
            "print(any(m == 'lava' or m.startswith('lava.') for m in sys.modules))")
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "False"
