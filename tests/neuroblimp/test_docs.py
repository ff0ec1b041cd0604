"""Documentation that cannot drift: the CLI reference and the runnable examples."""

from __future__ import annotations

import doctest
import subprocess
import sys

from conftest import ROOT

import snnir


def test_cli_reference_is_current() -> None:
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "cli_reference.py"), "--check"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_snnir_docstring_examples_run() -> None:
    failures, tried = doctest.testmod(snnir, verbose=False)
    assert tried > 0 and failures == 0


def test_readme_python_example_runs(tmp_path) -> None:
    text = (ROOT / "README.md").read_text()
    code = text.split("```python\n", 1)[1].split("```", 1)[0]
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_every_top_level_format_is_documented() -> None:
    formats = (ROOT / "FORMATS.md").read_text()
    for needle in ("snnir", "snnir-fixed", "plant.json", "trajectory.csv", "metrics.json",
                   "FRAMES.npz", "logbook.csv", "FLIGHT.csv", "blimp.toml", "graph.json",
                   "report.md"):
        assert needle in formats, needle
