"""`neuroblimp bench`: the energy family end to end, and the Markdown rendering."""

from __future__ import annotations

import json

from conftest import run_cli

from neuroblimp.bench import FAMILIES, ROOT, flatten, markdown


def test_energy_family_writes_json_and_markdown(tmp_path) -> None:
    r = run_cli("bench", "energy", "-o", str(tmp_path))
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "energy.json").read_text())
    snn = res["snn"]
    # SPEC section 7: 16 multiplications per SNN step, whatever the spikes.
    assert snn["ops_per_step"]["float_mul"] == 16
    assert snn["loihi"]["picojoules_per_step"] > 0 and snn["cmos"]["picojoules_per_step"] > 0
    assert "| `snn.rmsae` |" in (tmp_path / "energy.md").read_text()


def test_every_family_script_exists() -> None:
    for family, (script, mode) in FAMILIES.items():
        if mode != "builtin":
            assert (ROOT / "bench" / script).exists(), family


def test_markdown_flattens_nested_results() -> None:
    rows = flatten({"a": {"b": 1.5, "c": [{"d": 2}]}, "e": "x"})
    assert rows == [("a.b", 1.5), ("a.c[0].d", 2), ("e", "x")]
    assert "| `a.b` | 1.5 |" in markdown("t", {"a": {"b": 1.5}})
