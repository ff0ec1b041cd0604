"""The README's workflow, steps 1 to 5, without hardware: the commands are read from README.md
and run as written, plus small settings (fewer generations, a shorter flight, no watchdog
process), so that the README cannot drift from what works."""

from __future__ import annotations

import json
import re
import shlex

import numpy as np
import pytest
from conftest import ROOT

from nbcore.fileio import read_csv
from neuroblimp.cli import main

#: what each command gets on top of the README's line, to run in seconds
SMALL = {
    "teleop": ["--no-watchdog"],
    "evolve": ["--populations", "1", "--population", "10", "--generations", "3",
               "--progress", "none"],
    "simulate": ["--hold", "5", "--no-png"],
    "fly": ["--duration", "30", "--no-watchdog"],
}


def readme_workflow() -> list[list[str]]:
    """The `neuroblimp` command lines of steps 1 to 5 that need no hardware, in order."""
    text = (ROOT / "README.md").read_text()
    section = text.split("## The workflow of a blimp builder", 1)[1].split("\n6. ", 1)[0]
    cmds = []
    for block in re.findall(r"```sh\n(.*?)```", section, flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            argv = shlex.split(line, comments=True)
            if not argv or argv[0] != "neuroblimp":
                continue
            argv = argv[1:]
            if argv[0] in ("teleop", "fly") and "--sim" not in argv:
                continue                                      # on the Pi
            if argv[0] == "teleop" and "--script" not in argv:
                continue              # the keyboard needs a terminal: test_teleop_tmux.py
            cmds.append(argv)
    return cmds


def test_readme_names_the_simulated_steps() -> None:
    cmds = readme_workflow()
    names = [c[0] if c[0] not in ("ir", "log") else " ".join(c[:2]) for c in cmds]
    assert names == ["teleop", "identify", "evolve", "evolve", "evolve", "ir show", "ir quantize",
                     "compile", "compile", "compile", "compile", "simulate", "fly", "log plot",
                     "log errors", "infer"]
    fly = next(c for c in cmds if c[0] == "fly")
    assert fly[fly.index("--plant") + 1] == "plant.json"


def test_readme_workflow_runs_without_hardware(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    for argv in readme_workflow():
        if argv[:3] == ["compile", "runs/snn/best.json", "--target"] and argv[3] == "lava":
            pytest.importorskip("lava")
        rc = main([*argv, *SMALL.get(argv[0], [])])
        out = capsys.readouterr()
        assert rc == 0, f"neuroblimp {' '.join(argv)}: {out.err[-2000:]}"
        if argv[0] == "identify":
            fit = json.loads(out.out)
            assert fit["log"]["skipped_rows"] >= 0 and fit["structure"] == "full"
            assert fit["full"]["rmsae_holdout"] < 0.1         # the simulated blimp, identified
        if argv[0] == "fly":
            assert "RMSAE" in out.err and "within +-0.2 m" in out.err
    plant = json.loads((tmp_path / "plant.json").read_text())
    assert plant["dt"] == 0.2 and plant["name"] == "identified-full"
    best = json.loads((tmp_path / "runs" / "snn" / "best.json").read_text())
    assert best["meta"]["generations"] == 3
    flight = (tmp_path / "sim-flight.csv").read_text()
    assert "# controller: runs/snn/best.json" in flight
    summary = json.loads(flight.rsplit("# summary: ", 1)[1])
    assert summary["exit_code"] == 0 and summary["rmsae_m"] is not None
    errors, u = read_csv(tmp_path / "errors.csv"), read_csv(tmp_path / "u.csv")
    assert errors["error"].size == u["u"].size > 0 and np.all(np.isfinite(u["u"]))
    for f in ("identify.png", "sim-flight.png", "snn.fixed.json", "sim/metrics.json"):
        assert (tmp_path / f).exists(), f
