"""The demo end to end in its reduced configuration (same stages, small numbers), and the
consistency of the report's numbers with the files it was made from."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import run_cli

from blimp import metrics
from nbcore.fileio import read_csv


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    r = run_cli("demo", "--quick", "--out", str(out), "--json", timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    return out, json.loads(r.stdout)


def test_report_and_figures_written(demo) -> None:
    out, summary = demo
    text = (out / "report.md").read_text()
    for section in ("## Tracking", "## Op counts per control step", "## Energy per control step",
                    "## Latency per step", "## Lava equivalence and quantization", "## Figures"):
        assert section in text
    assert "0.29" in text and "0.27" in text  # the paper's real-flight figures beside ours
    assert "pre-silicon" in text
    for rel in summary["figures"]:
        assert (out / rel).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "build" / "snn.fixed.json").exists()


def test_rmsae_recomputed_from_the_flight_logs(demo) -> None:
    out, summary = demo
    results = json.loads((out / "results.json").read_text())
    for kind, flights in results["flights"].items():
        vals = []
        for f in flights:
            t = read_csv(out / f["log"])
            vals.append(metrics.rmsae(t["h_ref"], t["h_true"]))
            assert f["metrics"]["rmsae"] == pytest.approx(vals[-1], rel=1e-12)
        assert summary["tracking"][kind]["rmsae"]["mean"] == pytest.approx(np.mean(vals))


def test_op_counts_equal_the_flight_counters(demo) -> None:
    out, summary = demo
    results = json.loads((out / "results.json").read_text())
    for kind, flights in results["flights"].items():
        total: dict[str, float] = {}
        for f in flights:
            c = f["summary"]["counters"]
            assert c["steps"] == f["summary"]["controller_steps"] > 0
            for k, v in c.items():
                total[k] = total.get(k, 0) + v
        for k, v in summary["ops_per_step"][kind].items():
            assert v == pytest.approx(total[k] / total["steps"])
    snn = summary["ops_per_step"]["snn"]
    # SPEC section 7 for the 10-5-1 SNN: 16 multiplications and 14 comparisons every step.
    assert snn["float_mul"] == pytest.approx(16) and snn["compare"] == pytest.approx(14)
    assert snn["float_add"] == pytest.approx(9 + snn["spikes"])


def test_lava_equivalence_in_the_report(demo) -> None:
    out, _ = demo
    lava = json.loads((out / "results.json").read_text())["lava"]
    assert lava["lava"]["equal"] and lava["lava-fixed"]["equal"]
    assert lava["lava-fixed"]["max_abs_u_diff"] == 0.0


def test_existing_report_needs_force(demo) -> None:
    out, _ = demo
    r = run_cli("demo", "--quick", "--out", str(out))
    assert r.returncode == 2 and "--force" in r.stderr and "Traceback" not in r.stderr
