"""`neuroblimp evolve` through the real console script: outputs and one-line errors."""

from __future__ import annotations

import json
import subprocess

import pytest

SMALL = ["--preset", "paper", "--controller", "pid", "--populations", "2", "--population",
         "10", "--generations", "4", "--checkpoint-every", "2", "--engine", "numpy",
         "--progress", "none"]


def _run(h, *args, threads: str | None = None):
    env = h.env(**({"RAYON_NUM_THREADS": threads, "OMP_NUM_THREADS": threads,
                    "NEUROBLIMP_THREADS": threads} if threads else {}))
    return subprocess.run([h.neuroblimp, "evolve", *args], capture_output=True, text=True,
                          env=env, timeout=120)


def _one_line_error(r, *words):
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("neuroblimp: error:"), r.stderr
    for w in words:
        assert w in lines[0], lines[0]


def test_run_folder_and_one_line_errors(tmp_path, h):
    d = tmp_path / "run"
    r = _run(h, *SMALL, "--seed", "1", "--robustness", "3", "--json", "-o", str(d))
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["runs"][0]["seed"] == 1 and summary["runs"][0]["robustness_mean"] > 0
    for name in ("best.json", "logbook.csv", "final.csv", "fitness.png", "run.json",
                 "robustness.json", "checkpoint/checkpoint.json"):
        assert (d / name).exists(), name
    assert len(list((d / "hall_of_fame").glob("pop*-*.json"))) == 10
    best = json.loads((d / "best.json").read_text())
    assert best["format"] == "snnir" and best["kind"] == "pid"
    assert best["meta"]["fitness"] == summary["runs"][0]["fitness"]
    info = json.loads((d / "run.json").read_text())
    assert info["settings"]["seed"] == 1 and info["settings"]["engine"] == "numpy"
    assert "evolve" in info["provenance"]["command"] and info["versions"]["deap"]
    assert (d / "fitness.png").read_bytes()[:4] == b"\x89PNG"

    _one_line_error(_run(h, *SMALL, "-o", str(d)), "exists", "--resume")
    _one_line_error(_run(h, *SMALL, "--seed", "2", "--resume", "-o", str(d)), "differ", "seed")
    _one_line_error(_run(h, "--population", "11", "--resume", "-o", str(d)), "population")
    _one_line_error(_run(h, *SMALL, "--resume", "-o", str(tmp_path / "nothing")),
                    "no checkpoint")
    (d / "checkpoint" / "checkpoint.json").write_text('{"format": "neuroblimp-evolve-ch')
    _one_line_error(_run(h, "--resume", "-o", str(d)), "corrupt")
    _one_line_error(_run(h, *SMALL[:-4], "--engine", "nope", "-o", str(tmp_path / "x")),
                    "unknown engine")
    _one_line_error(_run(h, "--preset", "paper", "--tournament", "0", "-o",
                         str(tmp_path / "y")), "tournament")


def test_resume_takes_the_checkpoint_settings(tmp_path, h):
    d = tmp_path / "run"
    assert _run(h, *SMALL, "-o", str(d)).returncode == 0
    first = json.loads((d / "best.json").read_text())
    r = _run(h, "--resume", "--progress", "none", "-o", str(d))   # no settings repeated
    assert r.returncode == 0, r.stderr
    again = json.loads((d / "best.json").read_text())
    first.pop("provenance"), again.pop("provenance")
    assert first == again


@pytest.mark.parametrize("controller", ["snn"])
def test_same_seed_same_best_whatever_the_threads(tmp_path, h, controller):
    args = ["--preset", "paper", "--controller", controller, "--populations", "2",
            "--population", "10", "--generations", "3", "--progress", "none",
            "--seed", "5"]   # engine: auto
    docs = []
    for threads in ("1", "2"):
        d = tmp_path / f"t{threads}"
        r = _run(h, *args, "-o", str(d), threads=threads)
        assert r.returncode == 0, r.stderr
        docs.append(h.network_doc(d / "best.json"))
        assert h.csv_rows(d / "logbook.csv") == h.csv_rows(tmp_path / "t1" / "logbook.csv")
    assert docs[0] == docs[1]
    r = _run(h, *args[:-1], "6", "-o", str(tmp_path / "other"))
    assert h.network_doc(tmp_path / "other" / "best.json") != docs[0]


def test_seed_sweep(tmp_path, h):
    d = tmp_path / "sweep"
    r = _run(h, *SMALL, "--seeds", "1,2", "-o", str(d))
    assert r.returncode == 0, r.stderr
    sweep = json.loads((d / "sweep.json").read_text())
    assert sweep["seeds"] == [1, 2] and len(sweep["fitness"]) == 2
    single = tmp_path / "one"
    assert _run(h, *SMALL, "--seed", "2", "-o", str(single)).returncode == 0
    assert h.network_doc(d / "seed-2" / "best.json") == h.network_doc(single / "best.json")


def test_plain_progress_at_a_fixed_cadence_with_labelled_fitnesses(tmp_path, h):
    """Plain progress (the default off a terminal) comes every N generations plus the last,
    the same lines for the same settings; the training hall of fame and the final fitness
    are labelled apart."""
    args = [*SMALL[:-2], "--generations", "5", "--progress", "plain", "--progress-every", "2"]
    lines = []
    for i in range(2):
        r = _run(h, *args, "-o", str(tmp_path / f"r{i}"))
        assert r.returncode == 0, r.stderr
        lines.append([ln for ln in r.stderr.splitlines() if ln.startswith("gen ")])
        assert "hall of fame" in r.stderr and "training episode" in r.stderr
        assert "final fitness" in r.stdout and "not its training score" in r.stdout
    assert lines[0] == lines[1]
    assert [ln.split(":")[0] for ln in lines[0]] == ["gen 0/5", "gen 2/5", "gen 4/5", "gen 5/5"]
    assert all("hall of fame (training)" in ln for ln in lines[0])
    _one_line_error(_run(h, *args[:-1], "0", "-o", str(tmp_path / "z")), "--progress-every")


def test_precision_f32_runs_the_rust_f32_engine_and_scores_the_result_in_f64(tmp_path, capsys):
    from evolve.engines import is_available
    from neuroblimp.cli import main

    if not is_available("rust-f32"):
        pytest.skip("the Rust extension is not built")
    small = ["evolve", "--preset", "paper", "--populations", "1", "--population", "8",
             "--generations", "2", "--progress", "none"]
    out = tmp_path / "run"
    assert main([*small, "--precision", "f32", "-o", str(out)]) == 0
    info = json.loads((out / "run.json").read_text())
    assert info["settings"]["engine"] == "rust-f32"
    import snnir
    from evolve.config import EvolveConfig
    from evolve.ga import evolver_for
    from evolve.runner import _waypoints
    from snnir.genome import to_genome

    best = snnir.load(out / "best.json")
    cfg = EvolveConfig(populations=1, population=8, generations=2, engine="rust")
    ev = evolver_for(cfg, "rust")
    want = ev.engine(ev.layout, to_genome(best)[None, :], _waypoints(cfg, ev))[0]
    assert best.meta["waypoint_rmsae"] == float(want)      # f64, not the search's f32
    capsys.readouterr()
    assert main([*small, "--precision", "f32", "--engine", "numpy", "-o",
                 str(tmp_path / "a")]) == 2
    assert "rust-f32" in capsys.readouterr().err
    assert main([*small, "--precision", "f32", "--world", "flight", "-o",
                 str(tmp_path / "b")]) == 2
    assert "SPEC's episodes" in capsys.readouterr().err
