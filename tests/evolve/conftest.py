"""Fixtures for the evolve tests: small runs of the protocol on the numpy engine."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from evolve.config import EvolveConfig


def _make_config(**kw: Any) -> EvolveConfig:
    """A small run (PID: fast on the numpy engine) unless told otherwise."""
    base: dict[str, Any] = dict(controller="pid", populations=2, population=12, generations=6,
                                engine="numpy", checkpoint_every=2, seed=7)
    base.update(kw)
    return EvolveConfig(**base)


def _network_doc(path: Path) -> dict[str, Any]:
    """A network file without its provenance (which records time and command line)."""
    doc = json.loads(Path(path).read_text())
    doc.pop("provenance", None)
    return doc


def _csv_rows(path: Path) -> list[str]:
    return [ln for ln in Path(path).read_text().splitlines() if not ln.startswith("#")]


def _env(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    env.update(extra)
    return env


@pytest.fixture
def make_config() -> Any:
    return _make_config


@pytest.fixture
def h() -> SimpleNamespace:
    """Helpers: network_doc, csv_rows, env, and the real console script `neuroblimp`."""
    return SimpleNamespace(network_doc=_network_doc, csv_rows=_csv_rows, env=_env,
                           neuroblimp=str(Path(sys.executable).with_name("neuroblimp")))
