"""Every file a command writes records where it came from (version, commit, command line).

`snnir` writes no provenance of its own (`snnir.save(..., provenance=...)` takes the caller's),
so this checks the callers: each writing command of the CLI, in process."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import snnir
from nbcore import __version__
from neuroblimp.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _json_provenance(path: Path) -> dict:
    prov = json.loads(path.read_text())["provenance"]
    assert prov["neuroblimp_version"] == __version__ and "command" in prov
    return prov


def _csv_provenance(path: Path) -> dict:
    lines = [ln[2:] for ln in path.read_text().splitlines() if ln.startswith("# ")]
    prov = dict(ln.split(": ", 1) for ln in lines if ": " in ln)
    assert prov["neuroblimp_version"] == __version__ and "command" in prov
    return prov


def test_network_files_written_by_commands_carry_provenance(tmp_path: Path) -> None:
    genome = tmp_path / "g.txt"
    genome.write_text("\n".join(str(x) for x in snnir.to_genome(snnir.load(ROOT / "examples"
                                                                            / "snn.json"))))
    assert main(["ir", "from-genome", str(genome), "--kind", "snn",
                 "-o", str(tmp_path / "a.json")]) == 0
    _json_provenance(tmp_path / "a.json")
    assert main(["ir", "upgrade", str(tmp_path / "a.json"), "-o", str(tmp_path / "b.json")]) == 0
    assert _json_provenance(tmp_path / "b.json")["upgraded_from"] == str(tmp_path / "a.json")
    assert main(["ir", "quantize", str(tmp_path / "a.json"), "-o", str(tmp_path / "q.json")]) == 0
    assert _json_provenance(tmp_path / "q.json")["quantized_from"] == str(tmp_path / "a.json")


def test_outputs_of_infer_simulate_and_compile_carry_provenance(tmp_path: Path) -> None:
    errors = tmp_path / "e.csv"
    errors.write_text("error\n" + "\n".join(str(x) for x in np.linspace(-1, 1, 20)) + "\n")
    net = str(ROOT / "examples" / "pid.json")
    assert main(["infer", net, "--errors", str(errors), "-o", str(tmp_path / "u.csv")]) == 0
    assert _csv_provenance(tmp_path / "u.csv")["network"] == net
    assert main(["simulate", net, "--hold", "4", "--no-png", "-o", str(tmp_path / "sim")]) == 0
    _csv_provenance(tmp_path / "sim" / "trajectory.csv")
    _json_provenance(tmp_path / "sim" / "metrics.json")
    snn = str(ROOT / "examples" / "snn.json")
    assert main(["compile", snn, "--target", "c", "-o", str(tmp_path / "c")]) == 0
    source = next((tmp_path / "c").glob("*.c")).read_text()
    assert f"neuroblimp {__version__}" in source


def test_command_line_is_the_command_that_ran(monkeypatch) -> None:
    """`python -m neuroblimp.cli demo` (make demo) and the console script record the same
    `neuroblimp ...` command; arguments a shell would split are quoted."""
    from nbcore.provenance import command_line

    monkeypatch.setattr("sys.argv", [str(ROOT / "neuroblimp" / "cli.py"), "demo", "--out", "out"])
    assert command_line() == "neuroblimp demo --out out"
    monkeypatch.setattr("sys.argv", ["/opt/venv/bin/neuroblimp", "fly", "--log", "my log.csv"])
    assert command_line() == "neuroblimp fly --log 'my log.csv'"
    monkeypatch.setattr("sys.argv", ["bench/soak.py", "--steps", "10"])
    assert command_line() == "soak.py --steps 10"
