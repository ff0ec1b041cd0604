"""Peer tests' helpers: import a peer (skip, or fail under CI), assert spikes and readout
against the teacher-forced reference of `backends.nir.peers` (docs/NIR_PEERS.md).

A peer test skips when its peer is not installed, except under `CI=true`, where it fails.
"""

from __future__ import annotations

import importlib
import os
from typing import Any

import numpy as np
import pytest

import snnir
from backends.nir.peers import forced_reference
from snnir.nodes import PAPER_EDGES

#: At most this fraction of network-steps may be ties.
MAX_TIE_FRACTION = 1e-3


def peer(module: str) -> Any:
    """Import a peer; skip without it, unless CI is set (then a missing peer fails)."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        if os.environ.get("CI"):
            pytest.fail(f"NIR peer {module} is missing under CI ({exc}): pip install -e "
                        "'.[peers]'")
        pytest.skip(f"NIR peer {module} not installed (pip install -e '.[peers]')")


def check_spikes(nets: list[snnir.Network], errors: np.ndarray, spikes: np.ndarray) -> dict:
    """Assert the peer's hidden spikes are the reference's except at counted ties."""
    ref = forced_reference(nets, errors, spikes)
    assert ref["mismatch"] is None, f"spike differs off a tie (step, net, neuron, v, theta) = " \
        f"{ref['mismatch']}"
    assert ref["ties"] <= MAX_TIE_FRACTION * ref["steps"], ref["ties"]
    return ref


def check_readout(ref: dict, y: np.ndarray, tol: float) -> float:
    """|dy| <= tol max(1, |y|) up to each network's first tie; the largest scaled error."""
    t = np.arange(y.shape[0])[:, None]
    ok = t < ref["first_tie"][None, :]
    err = np.abs(y - ref["y"]) / np.maximum(1.0, np.abs(ref["y"]))
    worst = float(np.max(np.where(ok, err, 0.0)))
    assert worst <= tol, worst
    return worst


def errors_pm2(seed: int, n: int) -> np.ndarray:
    """n errors uniform in +-2 m, every 7th exactly on one of the paper's edges."""
    rng = np.random.default_rng(seed)
    e = rng.uniform(-2.0, 2.0, n)
    edges = np.array(PAPER_EDGES)
    e[::7] = edges[rng.integers(0, edges.shape[0], e[::7].shape[0])]
    return e
