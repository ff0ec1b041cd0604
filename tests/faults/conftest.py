"""Fixtures of the fault-injection suite (helpers: faultkit.py)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from faults.faultkit import make_inputs


@pytest.fixture(scope="session")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    """Small inputs of every writing command, made once (read-only use in the tests)."""
    return make_inputs(tmp_path_factory.mktemp("inputs"))
