"""`neuroblimp infer` with the reference backend."""

from __future__ import annotations

import numpy as np
from conftest import ROOT, run_cli

import snnir
from nbcore.fileio import read_csv


def test_infer_reference_snn(tmp_path) -> None:
    errors = np.linspace(-1, 1, 60)
    csv = tmp_path / "e.csv"
    csv.write_text("t,error\n" + "\n".join(f"{i * 0.2},{e!r}" for i, e in enumerate(errors)))
    out = tmp_path / "out.csv"
    r = run_cli("infer", str(ROOT / "examples" / "snn.json"), "--errors", str(csv),
                "-o", str(out))
    assert r.returncode == 0, r.stderr
    table = read_csv(out, numeric=False)
    assert list(table)[:4] == ["step", "error", "u", "spikes"]
    rec = snnir.reference.compile(snnir.load(ROOT / "examples" / "snn.json")).run_record(errors)
    np.testing.assert_array_equal(table["u"].astype(float), rec["u"])
    assert table["spikes"][0] == "".join("1" if s else "0" for s in rec["spikes"][0])
    assert all(len(s) == 5 for s in table["spikes"])
    assert out.read_text().startswith("# neuroblimp_version")


def test_infer_pid_has_no_spikes_column(tmp_path) -> None:
    csv = tmp_path / "e.csv"
    csv.write_text("error\n0.1\n0.2\n")
    out = tmp_path / "out.csv"
    r = run_cli("infer", str(ROOT / "examples" / "pid.json"), "--errors", str(csv), "-o",
                str(out), "--json")
    assert r.returncode == 0, r.stderr
    assert list(read_csv(out))[:3] == ["step", "error", "u"]
    assert "spikes" not in read_csv(out)


def test_infer_bad_csv(tmp_path) -> None:
    csv = tmp_path / "e.csv"
    csv.write_text("err\n0.1\n")
    r = run_cli("infer", str(ROOT / "examples" / "pid.json"), "--errors", str(csv), "-o",
                str(tmp_path / "o.csv"))
    assert r.returncode == 2 and "missing column(s) error" in r.stderr
    csv.write_text("error\n0.1\nnan\n")
    r = run_cli("infer", str(ROOT / "examples" / "pid.json"), "--errors", str(csv), "-o",
                str(tmp_path / "o.csv"))
    assert r.returncode == 2 and f"{csv}:3" in r.stderr and "Traceback" not in r.stderr
    csv.write_text("error\n0.1\nabc\n")
    r = run_cli("infer", str(ROOT / "examples" / "pid.json"), "--errors", str(csv), "-o",
                str(tmp_path / "o.csv"))
    assert r.returncode == 2 and f"{csv}:3" in r.stderr
    assert not (tmp_path / "o.csv").exists()
