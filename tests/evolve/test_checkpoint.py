"""Checkpoints: atomic, pickle-free, resumed to the identical result, corruption refused."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evolve import checkpoint, run
from evolve import runner as runner_mod
from nbcore.errors import UserError


def _outputs(d: Path, h) -> tuple:
    return (h.network_doc(d / "best.json"), h.csv_rows(d / "logbook.csv"),
            h.csv_rows(d / "final.csv"),
            sorted((p.name, json.dumps(h.network_doc(p))) for p in (d / "hall_of_fame").glob("*")))


def test_resume_gives_the_identical_result(tmp_path, make_config, h, monkeypatch):
    cfg = make_config(generations=9, checkpoint_every=3)
    full = run(cfg, tmp_path / "full", progress="none")

    saves = []
    real_save = checkpoint.save

    def save_then_die(*a, **kw):
        saves.append(real_save(*a, **kw))
        if len(saves) == 2:
            raise KeyboardInterrupt   # dies after the checkpoint of generation 6

    monkeypatch.setattr(runner_mod.checkpoint, "save", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        run(cfg, tmp_path / "cut", progress="none")
    monkeypatch.setattr(runner_mod.checkpoint, "save", real_save)
    gen, _, states = checkpoint.load(tmp_path / "cut")
    assert gen == 6 and all(s.generation == 6 for s in states)
    assert not (tmp_path / "cut" / "best.json").exists()

    resumed = run(cfg, tmp_path / "cut", resume=True, progress="none")
    assert resumed.resumed_from == 6
    assert resumed.fitness == full.fitness
    assert _outputs(tmp_path / "cut", h) == _outputs(tmp_path / "full", h)
    # resuming a finished run re-derives the same result
    again = run(cfg, tmp_path / "cut", resume=True, progress="none")
    assert again.fitness == full.fitness


def test_checkpoint_round_trip_keeps_every_state(tmp_path, make_config):
    cfg = make_config(generations=4, checkpoint_every=4)
    run(cfg, tmp_path / "r", progress="none")
    gen, settings, states = checkpoint.load(tmp_path / "r")
    assert gen == 4 and settings["seed"] == cfg.seed
    files = sorted(p.name for p in (tmp_path / "r" / "checkpoint").iterdir())
    assert files == ["checkpoint.json", "state-000004.npz"]          # older npz removed
    with np.load(tmp_path / "r" / "checkpoint" / "state-000004.npz", allow_pickle=False) as z:
        assert z["genomes"].shape == (2, 12, 3)
    for s in states:
        assert s.logbook[-1]["gen"] == 4 and len(s.logbook) == 5
        rng = np.random.Generator(np.random.PCG64())
        rng.bit_generator.state = s.rng_state


def test_corrupt_or_truncated_checkpoints_are_refused(tmp_path, make_config):
    import hashlib

    run(make_config(generations=2, checkpoint_every=2), tmp_path / "r", progress="none")
    ck = tmp_path / "r" / "checkpoint" / "checkpoint.json"
    text = ck.read_text()
    doc = json.loads(text)
    npz = ck.parent / doc["arrays"]
    data = npz.read_bytes()
    cut = data[: len(data) // 2]
    bad_rng = json.loads(text)
    bad_rng["populations"][0]["rng_state"] = {"bit_generator": "PCG64", "state": "x"}
    cases = {
        "truncated json": (text[: len(text) // 2], data),
        "empty json": ("", data),
        "not ours": (json.dumps({"format": "other"}), data),
        "npz flipped": (text, data[:100] + bytes([data[100] ^ 1]) + data[101:]),
        "npz truncated": (text, cut),
        "npz missing": (text, None),
        "npz truncated, hash updated": (json.dumps({**doc, "sha256":
                                                    hashlib.sha256(cut).hexdigest()}), cut),
        "bad rng state": (json.dumps(bad_rng), data),
        "wrong shapes": (json.dumps({**doc, "populations": doc["populations"][:1]}), data),
    }
    for name, (t, b) in cases.items():
        ck.write_text(t)
        if b is None:
            npz.unlink()
        else:
            npz.write_bytes(b)
        with pytest.raises(UserError) as exc:
            checkpoint.load(tmp_path / "r")
        msg = str(exc.value)
        assert "checkpoint" in msg and "\n" not in msg, name
    ck.write_text(text)
    npz.write_bytes(data)
    assert checkpoint.load(tmp_path / "r")[0] == 2


def test_resume_refuses_other_settings_and_missing_checkpoints(tmp_path, make_config):
    d = tmp_path / "r"
    run(make_config(), d, progress="none")
    with pytest.raises(UserError, match="differ.*seed"):
        run(make_config(seed=8), d, resume=True, progress="none")
    with pytest.raises(UserError, match="exists"):
        run(make_config(), d, progress="none")
    with pytest.raises(UserError, match="no checkpoint"):
        run(make_config(), tmp_path / "none", resume=True, progress="none")
    # execution-only settings may change on resume
    run(make_config(checkpoint_every=3), d, resume=True, progress="none")


def test_sigkill_at_a_random_point_loses_at_most_k_generations(tmp_path, h):
    k, gens = 4, 40
    args = [h.neuroblimp, "evolve", "--preset", "paper", "--controller", "pid",
            "--populations", "2", "--population", "16", "--generations", str(gens),
            "--engine", "numpy",
            "--checkpoint-every", str(k), "--seed", "3", "--progress", "plain"]
    ref = tmp_path / "ref"
    subprocess.run(args + ["-o", str(ref)], check=True, env=h.env(), capture_output=True)

    cut = tmp_path / "cut"
    target = random.Random().randint(k + 1, gens - 2)
    proc = subprocess.Popen(args + ["-o", str(cut)], env=h.env(), stderr=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, text=True)
    reached = -1
    deadline = time.monotonic() + 60
    assert proc.stderr is not None
    for line in proc.stderr:
        if line.startswith("gen "):
            reached = int(line.split()[1].split("/")[0])
            if reached >= target:
                os.kill(proc.pid, signal.SIGKILL)
                break
        if time.monotonic() > deadline:
            break
    proc.wait(timeout=30)
    if proc.returncode != -signal.SIGKILL:
        pytest.skip(f"the run ended before the kill (rc {proc.returncode})")
    gen, _, _ = checkpoint.load(cut)
    assert reached - gen <= k, (reached, gen)
    r = subprocess.run(args + ["--resume", "-o", str(cut)], env=h.env(), capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    assert _outputs(cut, h) == _outputs(ref, h)


def test_atomic_save_leaves_old_or_new(tmp_path, make_config, monkeypatch):
    """A crash while the new npz or index is written leaves the previous checkpoint loadable."""
    cfg = make_config(generations=4, checkpoint_every=2)
    d = tmp_path / "r"
    run(cfg, d, progress="none")
    gen, settings, states = checkpoint.load(d)
    import nbcore.fileio as fio

    real = fio.write_text

    def boom(path, text):
        raise OSError("disk full")
    monkeypatch.setattr(fio, "write_text", boom)
    with pytest.raises(OSError):
        checkpoint.save(d, 6, settings, states)
    monkeypatch.setattr(fio, "write_text", real)
    assert checkpoint.load(d)[0] == 4


@settings(max_examples=50, deadline=None)
@given(st.lists(st.fixed_dictionaries({
    "gen": st.integers(0, 10**6), "pop": st.integers(0, 99),
    "min": st.floats(allow_nan=True, allow_infinity=True),
    "std": st.floats(allow_nan=True, allow_infinity=True),
    "hof": st.floats(allow_nan=True, allow_infinity=True)}), max_size=20))
def test_logbook_json_is_the_encoded_json(records):
    """The checkpoint's logbooks, encoded in one call, are the text of the generic encoding
    (non-finite floats as the strings "inf", "-inf", "nan")."""
    from evolve.checkpoint import _enc, logbook_json

    assert logbook_json(records) == json.dumps(_enc(records), allow_nan=False)


def test_each_checkpoint_holds_the_whole_logbook(tmp_path, make_config):
    """With the run's kept text (`LogbookText`) checkpoints encode only the records added
    since the previous one: each holds every record as the generic encoding writes them, the
    same file as a checkpoint written without it, also after a kept record was replaced."""
    from evolve.checkpoint import LogbookText, _enc
    from evolve.ga import evolver_for

    cfg = make_config(generations=6)
    ev = evolver_for(cfg, "numpy")
    states = [ev.init_state(p) for p in range(cfg.populations)]
    settings = cfg.settings(engine="numpy")
    kept = LogbookText()
    for until in (0, 2, 3, 6):
        states = ev.advance(states, until)
        if until == 3:
            log = states[0].logbook                  # a record replaced by a new object
            log[len(log) // 2] = dict(log[len(log) // 2], min=float("inf"))
        checkpoint.save(tmp_path / "kept", until, settings, states, kept)
        checkpoint.save(tmp_path / "whole", until, settings, states)
        kept_doc = json.loads(checkpoint.path_of(tmp_path / "kept").read_text())
        assert [p["logbook"] for p in kept_doc["populations"]] == [_enc(s.logbook)
                                                                   for s in states]
        kept_text, whole_text = (checkpoint.path_of(tmp_path / d).read_text()
                                 for d in ("kept", "whole"))
        assert kept_text.split('"provenance"')[0] == whole_text.split('"provenance"')[0]
        assert checkpoint.load(tmp_path / "kept")[2][1].logbook == states[1].logbook
