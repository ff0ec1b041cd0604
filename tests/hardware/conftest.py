"""Helpers of the hardware tests: run `fly`, read logs and command records."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SNN = str(ROOT / "examples" / "snn.json")
ANN = str(ROOT / "examples" / "ann.json")


def fly_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "neuroblimp.cli", "fly", *args]


def spawn_fly(*args: str, fsync_delay: float | None = None, **kw) -> subprocess.Popen:
    """`neuroblimp fly ARGS` in a child process; `fsync_delay`: every fsync of its flight log
    takes that many seconds more (tests/hardware/slow_fsync.py)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = fly_cmd(*args) if fsync_delay is None else \
        [sys.executable, str(ROOT / "tests" / "hardware" / "slow_fsync.py"), repr(fsync_delay),
         "fly", *args]
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def wait_for(pred, timeout: float = 60.0, step: float = 0.02):
    """pred()'s first true value; the generous timeout only bounds a failure (a child `fly`
    can take many seconds to import and start on a loaded machine), a pass returns at once."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(step)
    return pred()


def log_rows(path: Path) -> int:
    if not path.exists():
        return 0
    text = path.read_text()
    lines = [ln for ln in text.split("\n")[:-1] if ln and not ln.startswith("#")]
    return max(len(lines) - 1, 0)


@pytest.fixture
def tmp(tmp_path: Path) -> Path:
    return tmp_path


class HW:
    root = ROOT
    snn = SNN
    ann = ANN
    fly_cmd = staticmethod(fly_cmd)
    spawn_fly = staticmethod(spawn_fly)
    wait_for = staticmethod(wait_for)
    log_rows = staticmethod(log_rows)


@pytest.fixture
def hw() -> type[HW]:
    return HW
