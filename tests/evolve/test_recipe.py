"""The recipe preset, CMA-ES under `neuroblimp evolve`, the new flags and their refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest

from evolve import checkpoint, run
from evolve.config import RECIPE, EvolveConfig, preset_config
from nbcore.errors import UserError

#: a tiny flight-world recipe (seconds on the numpy engine)
TINY = ["--generations", "2", "--population", "4", "--train-hold", "2", "--setpoints", "2",
        "--train-episodes", "1", "--final-episodes", "1", "--engine", "numpy",
        "--progress", "none"]


def _main(*args: str) -> int:
    from neuroblimp.cli import main

    return main(["evolve", *args])


def _one_line(capsys, *words: str) -> None:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("neuroblimp: error:"), err
    for w in words:
        assert w in err[0], err[0]


def test_python_default_is_the_paper_and_the_recipe_resolves():
    assert EvolveConfig().optimizer == "ga" and EvolveConfig().preset == "paper"
    cfg = preset_config("recipe")
    assert (cfg.optimizer, cfg.world, cfg.init, cfg.hidden, cfg.populations) == (
        "cmaes", "flight", "template", 50, 1)
    assert (cfg.template, cfg.space) == ("pid", "gains")
    assert cfg.edges[0] == -1.6 and len(cfg.edges) == 23 and 0.025 in cfg.edges
    pid = preset_config("recipe", "pid")
    assert pid.init == "random" and pid.edges is None and pid.sigma0 == 0.2
    assert (pid.space, pid.population, pid.generations) == ("genome", 24, 60)
    # a flag overrides its part of the preset
    assert preset_config("recipe", hold_s=30.0).hold_s == 30.0
    assert preset_config("recipe", optimizer="ga").populations == RECIPE["populations"]
    # another start or optimizer searches the genome unless --space is given
    assert preset_config("recipe", init="random").space == "genome"
    assert preset_config("recipe", optimizer="ga").space == "genome"


def test_recipe_end_to_end_on_a_tiny_budget(tmp_path, capsys):
    d = tmp_path / "run"
    assert _main(*TINY, "--seed", "3", "--json", "-o", str(d)) == 0
    info = json.loads((d / "run.json").read_text())
    s = info["settings"]
    assert s["preset"] == "recipe" and s["optimizer"] == "cmaes" and s["world"] == "flight"
    assert s["hidden"] == 50 and s["setpoint_range"] == [0.5, 3.0] and s["hold_s"] == 2.0
    assert info["layout"]["edges"] == s["edges"]
    best = json.loads((d / "best.json").read_text())
    assert best["meta"]["source"] in ("mean", "best_sample", "start")
    # the gains it was built with rebuild it: the search kept the template's structure
    import snnir
    from snnir.genome import to_genome
    from snnir.templates import GAINS, from_gains

    tmpl = best["meta"]["template"]
    assert tmpl["kind"] == "pid" and set(tmpl["gains"]) == set(GAINS["pid"])
    assert all(lo <= tmpl["gains"][g] <= hi for g, (lo, hi) in GAINS["pid"].items())
    again = from_gains("pid", s["edges"], 50, tmpl["gains"])
    assert np.allclose(to_genome(again), to_genome(snnir.load(d / "best.json")), rtol=0,
                       atol=1e-12)
    final = [ln for ln in (d / "final.csv").read_text().splitlines() if not ln.startswith("#")]
    assert [r.split(",")[2] for r in final[1:]] == ["mean", "best_sample", "start"]
    assert np.isfinite(best["meta"]["waypoint_rmsae"])


def test_cmaes_resume_is_bit_equal(tmp_path, monkeypatch):
    cfg = EvolveConfig(controller="pid", optimizer="cmaes", populations=1, population=6,
                       generations=6, engine="numpy", checkpoint_every=2, seed=4)
    ref = run(cfg, tmp_path / "ref", progress="none")
    d = tmp_path / "cut"
    save = checkpoint.save_search

    def crash(run_dir, iteration, *a, **k):
        out = save(run_dir, iteration, *a, **k)
        if iteration == 2:
            raise KeyboardInterrupt
        return out

    monkeypatch.setattr(checkpoint, "save_search", crash)
    with pytest.raises(KeyboardInterrupt):
        run(cfg, d, progress="none")
    monkeypatch.setattr(checkpoint, "save_search", save)
    assert json.loads(checkpoint.path_of(d).read_text())["generation"] == 2
    res = run(cfg, d, resume=True, progress="none")
    assert res.resumed_from == 2
    assert np.array_equal(res.genome, ref.genome) and res.fitness == ref.fitness
    assert res.logbook == ref.logbook


@pytest.mark.parametrize("args, words", [
    (["--optimizer", "cmaes", "--tournament", "3"], ("--tournament", "GA-only")),
    (["--optimizer", "cmaes", "--p-gene", "0.5", "--hof-size", "2"], ("--p-gene", "--hof-size")),
    (["--optimizer", "cmaes", "--populations", "3"], ("populations",)),
    (["--controller", "pid", "--init", "template"], ("template", "snn")),
    (["--space", "gains", "--optimizer", "ga"], ("--space gains", "cmaes")),
    (["--space", "gains", "--init", "random"], ("--space gains", "--init template")),
    (["--hidden", "5"], ("pid template", "--hidden >= 7")),
    (["--controller", "pid", "--hidden", "4"], ("pid", "hidden")),
    (["--controller", "ann", "--edges", "fine"], ("edges",)),
    (["--edges", "0.1,0.1"], ("strictly increasing",)),
    (["--edges", "wider"], ("edges",)),
    (["--setpoint-range", "3", "1"], ("LOW <= HIGH",)),
    (["--effort", "-1"], ("effort",)),
    (["--world", "flight", "--dropout", "0.1"], ("flight",)),
    (["--init", "nonexistent.json"], ("nonexistent.json", "not found")),
    (["--preset", "paper", "--engine", "rust", "--world", "flight"], ("--world flight",)),
])
def test_refusals_in_one_line(tmp_path, capsys, args, words):
    if "rust" in args:
        from evolve.engines import ENGINES, is_available

        if not is_available("rust") or "flight" in ENGINES["rust"].features:
            pytest.skip("needs a Rust engine without the flight world")
    assert _main(*args, "--generations", "1", "-o", str(tmp_path / "r")) == 2
    _one_line(capsys, *words)


def test_init_file_of_another_layout_is_refused(tmp_path, capsys):
    import snnir
    from snnir.templates import template

    f = tmp_path / "h5.json"
    snnir.save(template("pd", hidden=5), f)          # paper edges, H 5
    assert _main(*TINY, "--init", str(f), "-o", str(tmp_path / "r")) == 2
    _one_line(capsys, "does not match", "H 5", "H 50")
    # the same file with its layout's flags is a valid start (GA: it plus mutants)
    cfg = preset_config("paper", init=str(f), hidden=5, populations=1, population=4,
                        generations=0, engine="numpy")
    res = run(cfg, progress="none")
    from snnir.genome import to_genome

    fin = res.finals[0]
    assert np.array_equal(fin.genomes[fin.n_hof], to_genome(snnir.load(f)))   # the start
    assert not np.array_equal(fin.genomes[fin.n_hof + 1], fin.genomes[fin.n_hof])  # a mutant


def test_flags_reach_the_config(tmp_path):
    from evolve.cli import _FIELDS

    for dest in ("optimizer", "init", "sigma0", "train_hold", "setpoints", "setpoint_range",
                 "edges", "hidden", "effort", "world", "train_episodes", "template", "space"):
        assert dest in _FIELDS
    with pytest.raises(UserError, match="unknown preset"):
        preset_config("fast")


def test_no_search_keeps_the_start_and_writes_valid_files(tmp_path):
    """--generations 0: the final choice among the start alone; a candidate without a
    training score of its own has train_fitness null in best.json."""
    d = tmp_path / "run"
    assert _main(*TINY[2:], "--generations", "0", "-o", str(d)) == 0
    best = json.loads((d / "best.json").read_text())
    assert best["meta"]["train_fitness"] is None and best["meta"]["source"] in ("mean", "start")


def test_gain_space_decodes_to_templates_and_starts_at_the_defaults():
    from evolve.space import GainSpace, GenomeSpace, space_of
    from snnir.genome import layout, to_genome
    from snnir.templates import DEFAULTS, GAINS, from_gains, template

    cfg = preset_config("recipe")
    lay = layout("snn", edges=cfg.edges, hidden=50)
    space = space_of(cfg, lay)
    assert isinstance(space, GainSpace) and space.size == len(GAINS["pid"]) == 4
    x0 = space.encode_gains({})
    assert space.gains(x0) == pytest.approx(DEFAULTS["pid"], rel=1e-12)
    assert np.array_equal(space.decode(x0), to_genome(template("pid", cfg.edges, 50,
                                                               **DEFAULTS["pid"])))
    # outside [0, 1] the box reflects (evolve.cmaes.to_domain): every candidate is a template
    # inside its gains' box and inside the genome's domains
    xs = np.array([[-0.3, 1.4, 0.5, 2.2], [0.1, 0.9, -1.0, 0.0]])
    gs = space.decode(xs)
    for x, g in zip(xs, gs):
        gains = space.gains(x)
        assert all(lo <= gains[k] <= hi for k, (lo, hi) in GAINS["pid"].items())
        assert np.array_equal(g, to_genome(from_gains("pid", cfg.edges, 50, gains)))
        assert np.all(g >= lay.low) and np.all(g <= lay.high)
    assert isinstance(space_of(preset_config("recipe", "pid"), layout("pid")), GenomeSpace)
