"""One `--force` rule for every command that writes: an existing output is refused without it
(and left as it was), replaced with it; an input is never overwritten, even with --force."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest
from faults.faultkit import nb, one_line, snapshot, write_plant, writers

#: commands whose second run is cheap enough to repeat here (the rest: refusal only)
REPEAT = ("infer", "ir from-genome", "ir upgrade", "compile", "radar simulate",
          "radar calibrate", "radar altitude", "log compare")


@pytest.fixture(scope="module")
def written(tmp_path_factory, inputs):
    """Every writer's outputs already there (stand-ins: the refusal comes before any work)."""
    out = tmp_path_factory.mktemp("written")
    table = writers(inputs, out)
    for name, (_, outputs) in table.items():
        for p in outputs:
            if name in ("compile", "evolve"):          # folders: a file in them
                p.mkdir(parents=True, exist_ok=True)
                (p / "earlier.txt").write_text(f"{name} output\n")
            else:
                p.parent.mkdir(parents=True, exist_ok=True)
                p.write_text(f"{name} output\n")
    return out, table


@pytest.mark.parametrize("cmd", [
    "infer", "ir quantize", "ir from-genome", "ir upgrade", "simulate", "compile", "identify",
    "radar simulate", "radar calibrate", "radar altitude", "radar plot", "log plot",
    "log compare", "evolve"])
def test_an_existing_output_is_refused_without_force(written, cmd):
    out, table = written
    argv, _ = table[cmd]
    before = snapshot(out)
    one_line(nb(*argv), "--force")
    assert snapshot(out) == before                      # not one byte changed


@pytest.mark.parametrize("cmd", REPEAT)
def test_force_replaces(written, cmd):
    out, table = written
    argv, outputs = table[cmd]
    r = nb(*argv, "--force")
    assert r[0] == 0, r[2]
    assert all(p.exists() for p in outputs)


@pytest.mark.parametrize("case", [
    "infer -o errors", "ir quantize -o network", "ir upgrade -o network",
    "ir from-genome -o genome", "identify -o log", "identify --png log", "log plot -o log",
    "log compare -o mocap", "radar calibrate -o frames", "radar altitude -o frames",
    "radar plot -o frames", "compile -o network", "simulate --plant in the folder",
    "fly --log controller", "train --init in the run folder"])
def test_an_input_is_never_overwritten(tmp_path, inputs, case):
    import shutil

    i = {k: tmp_path / Path(v).name for k, v in vars(inputs).items() if k != "dir"}
    for k, v in vars(inputs).items():
        if k != "dir":
            shutil.copy(v, i[k])
    run = tmp_path / "run"
    run.mkdir()
    (run / "best.json").write_text(inputs.snn.read_text())
    sim = tmp_path / "sim"
    sim.mkdir()
    write_plant(sim / "metrics.json")
    argv = {
        "infer -o errors": ["infer", i["snn"], "--errors", i["errors"], "-o", i["errors"]],
        "ir quantize -o network": ["ir", "quantize", i["snn"], "-o", i["snn"]],
        "ir upgrade -o network": ["ir", "upgrade", i["pid"], "-o", i["pid"]],
        "ir from-genome -o genome": ["ir", "from-genome", i["genome"], "--kind", "pid", "-o",
                                     i["genome"]],
        "identify -o log": ["identify", i["teleop"], "-o", i["teleop"]],
        "identify --png log": ["identify", i["teleop"], "--png", i["teleop"]],
        "log plot -o log": ["log", "plot", i["flight"], "-o", i["flight"]],
        "log compare -o mocap": ["log", "compare", i["flight"], i["mocap"], "-o", i["mocap"]],
        "radar calibrate -o frames": ["radar", "calibrate", i["frames"], "-o", i["frames"]],
        "radar altitude -o frames": ["radar", "altitude", i["frames"], "-o", i["frames"]],
        "radar plot -o frames": ["radar", "plot", i["frames"], "-o", i["frames"]],
        "compile -o network": ["compile", i["snn"], "--target", "nir", "-o", i["snn"]],
        "simulate --plant in the folder": ["simulate", i["snn"], "--plant", sim / "metrics.json",
                                           "-o", sim],
        "fly --log controller": ["fly", "--sim", "--controller", i["snn"], "--log", i["snn"]],
        "train --init in the run folder": ["train", "--init", run / "best.json", "-o", run],
    }[case]
    before = snapshot(tmp_path)
    one_line(nb(*argv, "--force"), "input")
    assert snapshot(tmp_path) == before


def test_two_outputs_on_one_file_are_refused(tmp_path, inputs):
    one_line(nb("identify", inputs.teleop, "-o", tmp_path / "x", "--png", tmp_path / "x"),
             "two outputs")


def test_evolve_force_starts_afresh_and_refuses_resume_with_it(tmp_path, inputs):
    argv, _ = writers(inputs, tmp_path)["evolve"]
    assert nb(*argv)[0] == 0
    (tmp_path / "run" / "mine.txt").write_text("kept")
    (tmp_path / "run" / "hall_of_fame" / "stale.json").write_text("{}")
    one_line(nb(*argv, "--force", "--resume"), "not both")
    assert nb(*argv, "--force")[0] == 0
    assert (tmp_path / "run" / "mine.txt").read_text() == "kept"       # not an evolve file
    assert not (tmp_path / "run" / "hall_of_fame" / "stale.json").exists()


def test_train_refuses_an_existing_run_folder_before_importing_torch(tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "run.json").write_text("{}")
    one_line(nb("train", "-o", tmp_path / "run"), "--force")


def test_bench_needs_force_for_existing_results(tmp_path):
    (tmp_path / "energy.json").write_text("{}")
    one_line(nb("bench", "energy", "-o", tmp_path), "energy.json", "--force")
    assert (tmp_path / "energy.json").read_text() == "{}"


# ------------------------------------------------------------------------------- demo


# `demo --force` (OUT replaced whole, put back when the demo fails) is tested in
# tests/neuroblimp/test_demo.py.


def test_make_demo_passes_force():
    text = (Path(__file__).resolve().parents[2] / "Makefile").read_text()
    line = next(ln for ln in text.splitlines() if "neuroblimp.cli demo" in ln)
    assert "--force" in line


def test_every_writing_command_has_force():
    """The rule is one flag everywhere (fly and teleop: --force for the flight log)."""
    from neuroblimp.cli import build_parser

    parser = build_parser()
    missing = []

    def walk(p: argparse.ArgumentParser, name: str) -> None:
        flags = {s for a in p._actions for s in a.option_strings}
        subs = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
        for s in subs:
            for sub_name, sp in s.choices.items():
                walk(sp, f"{name} {sub_name}".strip())
        if not subs and ({"-o", "--out", "--log", "--output"} & flags) and "--force" not in flags:
            missing.append(name)
    walk(parser, "")
    assert missing == []
