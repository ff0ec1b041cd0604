"""`--preset paper` is today's protocol, bit for bit: digests of best.json stored before the
presets existed (0.1.x `evolve --seed S`, small configuration), on the Rust and numpy engines;
a checkpoint written by that code resumes to the same result."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import numpy as np
import pytest

import snnir
from snnir.genome import to_genome

SMALL = ["--populations", "2", "--population", "12", "--generations", "3", "--progress", "none"]

#: sha256(genome as <f8 bytes + repr(fitness))[:32] of best.json, computed with the code of
#: main 714ba64 (before presets): `neuroblimp evolve SMALL --engine E --seed S`
DIGESTS = {
    "rust-0": "78199e0de649c5eb849c219fb1762578",
    "rust-1": "b096c10ef413579c745247080675063c",
    "rust-2": "d47a332f90f672ab11306e21b2adf34c",
    "numpy-0": "61e738a1d678350e11c7efed581a1242",
    "numpy-1": "60af0cf44cc73001459d9b91f558a8f4",
    "numpy-2": "ffdb84d6fd11a1237812089af1fdec06",
}
DATA = Path(__file__).parent / "data" / "paper-0.1-checkpoint"


def digest(best: Path) -> str:
    net = snnir.load(best)
    g = np.ascontiguousarray(to_genome(net), dtype="<f8")
    return hashlib.sha256(g.tobytes() + repr(float(net.meta["fitness"])).encode()).hexdigest()[:32]


def _engines() -> list[str]:
    from evolve.engines import is_available

    return ["numpy"] + (["rust"] if is_available("rust") else [])


@pytest.mark.parametrize("engine", ["numpy", "rust"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_paper_preset_equals_the_stored_digests(tmp_path, engine, seed):
    if engine not in _engines():
        pytest.skip("the Rust extension is not built")
    from neuroblimp.cli import main

    out = tmp_path / "run"
    assert main(["evolve", "--preset", "paper", *SMALL, "--engine", engine, "--seed",
                 str(seed), "-o", str(out)]) == 0
    assert digest(out / "best.json") == DIGESTS[f"{engine}-{seed}"]


def test_a_checkpoint_of_the_old_code_resumes_bit_for_bit(tmp_path):
    """The checkpoint (generation 2 of 3, numpy, seed 0) has no preset/optimizer keys: it is
    the paper preset, and resuming it gives the uninterrupted run's best.json."""
    from neuroblimp.cli import main

    out = tmp_path / "run"
    shutil.copytree(DATA, out)
    assert main(["evolve", "--resume", "-o", str(out), "--progress", "none"]) == 0
    assert digest(out / "best.json") == DIGESTS["numpy-0"]
    import json

    info = json.loads((out / "run.json").read_text())
    assert info["settings"]["preset"] == "paper" and info["settings"]["optimizer"] == "ga"
