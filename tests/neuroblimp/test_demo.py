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
    # the REFERENCES link resolves from OUT/report.md wherever OUT is
    import re

    link = re.search(r"\[docs/REFERENCES.md\]\(([^)]+)\)", text).group(1)
    assert (out / link).resolve().read_text().startswith("#")
    assert "at which `neuroblimp ir quantize` warns" in text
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


def test_report_reads_as_a_reproduction(demo) -> None:
    """The claims table (every row of neuroblimp.claims that the results can fill), the three
    RMSAEs of one SNN with their start altitudes, Fig. 6's seed and why, the command."""
    from neuroblimp.claims import CLAIMS, VERDICTS

    out, summary = demo
    text = (out / "report.md").read_text()
    assert "## Claims of the paper, and what this demo reproduces" in text
    keys = [r["key"] for r in summary["claims"]]
    assert keys == [c.key for c in CLAIMS]
    for r in summary["claims"]:
        assert r["reproduced"] in VERDICTS and r["why"]
        assert f"**{r['reproduced']}**" in text and r["claim"] in text
    # a simulation never reproduces a real-flight figure outright
    assert all(r["reproduced"] != "yes" for r in summary["claims"] if r["key"].endswith("rmsae"))
    results = json.loads((out / "results.json").read_text())
    three = {r["what"]: r for r in summary["snn_rmsaes"]}
    assert set(three) == {"evolution fitness", "SPEC episode on the waypoints", "`fly --sim`"}
    seed = min(results["runs"]["snn"], key=lambda r: r["fitness"])["seed"]
    assert three["evolution fitness"]["rmsae"] == pytest.approx(
        next(r["fitness"] for r in results["runs"]["snn"] if r["seed"] == seed))
    assert three["`fly --sim`"]["rmsae"] == pytest.approx(
        next(f["metrics"]["rmsae"] for f in results["flights"]["snn"] if f["seed"] == seed))
    assert three["`fly --sim`"]["start_m"] == 1.0 and three["evolution fitness"]["start_m"] == 0
    assert "## One SNN, three RMSAEs" in text and f"seed {seed}" in text
    assert f"seed {seed}: the run with the lowest evolution fitness" in text
    assert "Command: `neuroblimp demo --quick" in text
    assert "RMSAE [m], simulation (`fly --sim`)" in text and "paper (real flight)" in text


def test_claims_table_is_extensible() -> None:
    from neuroblimp import claims

    row = claims.Claim("x-test", "a claim", "a figure",
                       lambda r: claims.Finding("42 m", "partly", "because",
                                                columns={"here (recipe 2)": "41 m"}))
    claims.add_claim(row)
    try:
        with pytest.raises(ValueError, match="exists"):
            claims.add_claim(row)
        rows = claims.claims_table({})
        assert rows[-1] == {"key": "x-test", "claim": "a claim", "paper": "a figure",
                            "here": "42 m", "here (recipe 2)": "41 m", "reproduced": "partly",
                            "why": "because"}
        from neuroblimp.report import _claims

        table = "\n".join(_claims(rows))
        assert "| here (recipe 2) |" in table and "| **partly** |" in table
        with pytest.raises(ValueError):
            claims.Finding("x", "maybe", "y")
    finally:
        claims.CLAIMS.remove(row)


def test_force_replaces_out_whole_and_a_failed_demo_puts_it_back(tmp_path, monkeypatch,
                                                                 capsys) -> None:
    """`make demo` twice in a row: `--force` replaces OUT (no stale file stays), refusing
    without it; a demo that fails leaves OUT as it was. The stages are stubbed: this tests
    the folder handling, `test_report_and_figures_written` the stages."""
    from neuroblimp import demo as demo_mod
    from neuroblimp.cli import main

    runs: list[str] = []

    def fake(cfg):
        assert not cfg.out.exists() or not any(cfg.out.iterdir())
        cfg.out.mkdir(parents=True, exist_ok=True)
        (cfg.out / "report.md").write_text(f"run {len(runs)}\n")
        runs.append(str(cfg.out))
        if (tmp_path / "fail").exists():
            raise RuntimeError("stage failed")
        return {"summary": {}}

    monkeypatch.setattr(demo_mod, "run_demo", fake)
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    assert main(["demo", "--out", "out", "--force"]) == 0       # missing: no --force needed
    (out / "stale.csv").write_text("from an earlier run\n")
    assert main(["demo", "--out", "out", "--force"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["report.md"]
    assert (out / "report.md").read_text() == "run 1\n"
    assert not (tmp_path / "out.previous").exists()
    capsys.readouterr()
    assert main(["demo", "--out", "out"]) == 2
    assert "holds a report; use --force" in capsys.readouterr().err
    (tmp_path / "fail").touch()
    with pytest.raises(RuntimeError):
        main(["demo", "--out", "out", "--force"])
    assert (out / "report.md").read_text() == "run 1\n" and len(runs) == 3
    assert not (tmp_path / "out.previous").exists()
    assert "back as it was" in capsys.readouterr().err
    # refusals, one line each, nothing moved
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine\n")
    (tmp_path / "a-file").write_text("x\n")
    (tmp_path / "out.previous").mkdir()
    for argv, msg in ((["--out", "other"], "is not empty; use --force"),
                      (["--out", "a-file", "--force"], "not a folder"),
                      (["--out", ".", "--force"], "runs in"),
                      (["--out", "out", "--force"], "interrupted")):
        assert main(["demo", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and msg in err[0], err
    assert (tmp_path / "other" / "notes.txt").read_text() == "mine\n"
    assert (out / "report.md").read_text() == "run 1\n" and len(runs) == 3


def test_make_demo_passes_force() -> None:
    from conftest import ROOT

    recipe = (ROOT / "Makefile").read_text().split("\ndemo:", 1)[1].split("\n\n", 1)[0]
    assert "neuroblimp.cli demo --out out --force" in recipe
