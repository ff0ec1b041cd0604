"""Documentation that cannot drift: the CLI reference and the runnable examples."""

from __future__ import annotations

import doctest
import re
import subprocess
import sys

import pytest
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


# ------------------------------------------------------------------ references the repo holds

TEXT_SUFFIXES = {".py", ".md", ".rs", ".toml", ".txt", ".cff", ".service", ".sh", ".pyi", ".c",
                 ".h", ".json", ".yml", ".yaml", ".cfg", ".ini", ""}
#: path tokens that name the project's own source and docs: checked to exist
REPO_PATH = re.compile(r"(?<![\w./-])((?:nbcore|snnir|backends|radar|blimp|evolve|hardware|"
                       r"neuroblimp|tests|bench|docs|examples|scripts)/[\w./-]*\w\."
                       r"(?:py|md|rs|toml|service|sh|json|pyi))\b")
REFERENCE_ANCHOR = re.compile(r"REFERENCES\.md#([a-z0-9-]+)")
MD_LINK = re.compile(r"\]\(([^)\s]+)\)")
# Built from parts, so that this file does not match itself.
FOREIGN = [re.compile(p) for p in ("FACTS" + r"\.md", r"\.\./" + "shared", "shared/" + "paper",
                                   # /root/ is the Pi's (and the service's) home: not ours
                                   r"(?<![\w.])/(?:" + "work|home|Users|mnt" + r")/")]
# a placeholder in a command line (bench/results/FILE.json): a name, not a file
PLACEHOLDER = re.compile(r"/[^/]*\b[A-Z]{2,}[A-Z_]*\b[^/]*\.\w+$")


def _tracked() -> list:
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    out = subprocess.run(["git", "-C", str(ROOT), "ls-files"], capture_output=True, text=True,
                         check=True).stdout.split()
    files = []
    for rel in out:
        p = ROOT / rel
        if p.suffix in TEXT_SUFFIXES and p.is_file() and p.stat().st_size < 2_000_000:
            try:
                files.append((rel, p.read_text()))
            except UnicodeDecodeError:
                continue
    return files


def _anchors() -> set[str]:
    text = (ROOT / "docs" / "REFERENCES.md").read_text()
    return {m.group(1) for m in re.finditer(r"^## ([a-z0-9-]+)\s*$", text, flags=re.M)}


def test_no_reference_to_files_the_repository_does_not_hold() -> None:
    """Every file the project mentions is in the repository: no notes or folders of the
    sessions that wrote it, no absolute paths of a development machine, no link or source path
    that does not exist, no docs/REFERENCES.md anchor without its entry."""
    anchors = _anchors()
    assert {"paper", "authors-repository", "position2go", "lava", "energy-loihi",
            "energy-cmos", "pi-zero"} <= anchors
    bad = []
    for rel, text in _tracked():
        for n, line in enumerate(text.splitlines(), 1):
            where = f"{rel}:{n}"
            for pat in FOREIGN:
                if pat.search(line):
                    bad.append(f"{where}: names a file outside the repository: {line.strip()}")
            for m in REFERENCE_ANCHOR.finditer(line):
                if m.group(1) not in anchors:
                    bad.append(f"{where}: docs/REFERENCES.md has no entry #{m.group(1)}")
            for m in REPO_PATH.finditer(line):
                if not (ROOT / m.group(1)).exists() and not PLACEHOLDER.search(m.group(1)):
                    bad.append(f"{where}: no such file {m.group(1)}")
            if rel.endswith(".md"):
                for m in MD_LINK.finditer(line):
                    target = m.group(1).split("#", 1)[0]
                    if not target or re.match(r"[a-z]+:", target):
                        continue
                    if not ((ROOT / rel).parent / target).exists() and \
                            not target.startswith("figures/"):
                        bad.append(f"{where}: broken link {m.group(1)}")
    assert not bad, "\n".join(bad)
