"""`neuroblimp ir ...` through the real console script."""

from __future__ import annotations

import json

import numpy as np
from conftest import ROOT, make_genome, run_cli

import snnir


def test_from_genome_lines_and_json(tmp_path) -> None:
    g = make_genome("snn", 4)
    lines = tmp_path / "g.txt"
    lines.write_text("# an SNN genome\n" + "\n".join(repr(x) for x in g) + "\n")
    out = tmp_path / "net.json"
    r = run_cli("ir", "from-genome", "--kind", "snn", str(lines), "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert np.array_equal(snnir.to_genome(snnir.load(out)), g)
    js = tmp_path / "g.json"
    js.write_text(json.dumps([1.0, 0.2, 3.0]))
    r = run_cli("ir", "from-genome", "--kind", "pid", str(js), "-o", str(tmp_path / "p.json"))
    assert r.returncode == 0, r.stderr
    assert snnir.load(tmp_path / "p.json").nodes[0].kd == 3.0
    prov = json.loads((tmp_path / "p.json").read_text())["provenance"]
    assert "from-genome" in prov["command"]


def test_from_genome_errors_are_one_line(tmp_path) -> None:
    bad = tmp_path / "g.txt"
    bad.write_text("0.5\nzero\n")
    r = run_cli("ir", "from-genome", "--kind", "pid", str(bad), "-o", str(tmp_path / "x.json"))
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and f"{bad}:2" in r.stderr
    assert "Traceback" not in r.stderr
    short = tmp_path / "s.txt"
    short.write_text("1\n2\n")
    r = run_cli("ir", "from-genome", "--kind", "pid", str(short), "-o", str(tmp_path / "x.json"))
    assert r.returncode == 2 and "3 numbers" in r.stderr
    assert not (tmp_path / "x.json").exists()


def test_validate_ok_and_bad(tmp_path) -> None:
    r = run_cli("ir", "validate", str(ROOT / "examples" / "snn.json"))
    assert r.returncode == 0 and "ok" in r.stdout
    d = json.loads((ROOT / "examples" / "snn.json").read_text())
    d["nodes"][1]["tau_v"][2] = 2.0
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(d))
    r = run_cli("ir", "validate", str(bad))
    assert r.returncode == 2
    assert r.stderr.strip() == (f"neuroblimp: error: {bad}: $.nodes[1].tau_v[2]: decay must be "
                                "in [0, 1], got 2.0")
    r = run_cli("ir", "validate", "--json", str(bad))
    assert r.returncode == 2 and json.loads(r.stdout)["path"] == "$.nodes[1].tau_v[2]"
    r = run_cli("ir", "validate", str(tmp_path / "missing.json"))
    assert r.returncode == 2 and "file not found" in r.stderr and "Traceback" not in r.stderr


def test_show_json_and_text() -> None:
    r = run_cli("ir", "show", "--json", str(ROOT / "examples" / "snn.json"))
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["sizes"] == {"inputs": 10, "hidden": 5, "outputs": 1}
    assert info["genome_size"] == 80
    assert info["op_counts"]["no_spikes"]["float_mul"] == 16
    r = run_cli("ir", "show", str(ROOT / "examples" / "ann.json"))
    assert r.returncode == 0 and "hidden1=3" in r.stdout


def test_upgrade_and_to_genome(tmp_path) -> None:
    out = tmp_path / "up.json"
    r = run_cli("ir", "upgrade", str(ROOT / "examples" / "pid.json"), "-o", str(out))
    assert r.returncode == 0
    assert snnir.load(out) == snnir.load(ROOT / "examples" / "pid.json")
    r = run_cli("ir", "to-genome", "--json", str(out))
    assert json.loads(r.stdout) == snnir.to_genome(snnir.load(out)).tolist()


def test_quantize_warns_above_the_stated_max_du(tmp_path) -> None:
    snn = str(ROOT / "examples" / "snn.json")
    r = run_cli("ir", "quantize", snn, "-o", str(tmp_path / "a.json"), "--json")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
    ok = json.loads(r.stdout)
    assert ok["max_du"] == 0.1 and ok["warning"] is None and ok["u_error"]["max"] < 0.1
    r = run_cli("ir", "quantize", snn, "-o", str(tmp_path / "b.json"), "--max-du", "1e-6",
                "--json")
    assert r.returncode == 0, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("neuroblimp: warning: quantization changes")
    assert "--max-du 1e-06 V" in lines[0] and "--backend cpu-fixed" in lines[0]
    assert json.loads(r.stdout)["warning"] in lines[0]
    r = run_cli("ir", "quantize", snn, "-o", str(tmp_path / "c.json"), "--max-du", "0")
    assert r.returncode == 2 and "--max-du" in r.stderr
