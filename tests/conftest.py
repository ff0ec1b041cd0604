"""Shared factories: `make_*` build valid networks for the tests of every package."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import snnir
from snnir.episode import LinearPlant
from snnir.genome import layout, random_genomes

ROOT = Path(__file__).resolve().parent.parent

#: The default 5 Hz plant in volts (blimp issue; see blimp/README.md).
PLANT_5HZ = LinearPlant(-1.942617, 0.943260, -0.014989, 0.020243, 0.2)


def make_genome(kind: str, seed: int = 0) -> np.ndarray:
    return random_genomes(layout(kind), 1, np.random.default_rng(seed))[0]


def make_net(kind: str = "snn", seed: int = 0) -> snnir.Network:
    return snnir.from_genome(kind, make_genome(kind, seed))


def neuroblimp_exe() -> list[str]:
    """The installed console script (falls back to `python -m neuroblimp.cli`)."""
    exe = Path(sys.executable).with_name("neuroblimp")
    if exe.exists():
        return [str(exe)]
    found = shutil.which("neuroblimp")
    return [found] if found else [sys.executable, "-m", "neuroblimp.cli"]


def run_cli(*args: str, cwd: Path | None = None, input: str | None = None,
            env: dict[str, str] | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    """Run the real `neuroblimp` console script."""
    full_env = {**os.environ, **(env or {})}
    return subprocess.run([*neuroblimp_exe(), *args], cwd=cwd, input=input, text=True,
                          capture_output=True, env=full_env, timeout=timeout)


@pytest.fixture(autouse=True, scope="session")
def _kernel_cache(tmp_path_factory: pytest.TempPathFactory):
    """The C kernels that tests build (`--backend c`) go to a temp folder, not ~/.cache."""
    old = os.environ.get("NEUROBLIMP_CACHE")
    os.environ["NEUROBLIMP_CACHE"] = str(tmp_path_factory.mktemp("nb-cache"))
    yield
    if old is None:
        os.environ.pop("NEUROBLIMP_CACHE", None)
    else:
        os.environ["NEUROBLIMP_CACHE"] = old


@pytest.fixture
def plant() -> LinearPlant:
    return PLANT_5HZ


@pytest.fixture(params=["snn", "ann", "pid"])
def kind(request: pytest.FixtureRequest) -> str:
    return request.param
