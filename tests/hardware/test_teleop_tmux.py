"""`neuroblimp teleop` in a real terminal: tmux send-keys / capture-pane."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.skipif(shutil.which("tmux") is None, reason="needs tmux")


def _tmux(*args: str) -> str:
    return subprocess.run(["tmux", *args], capture_output=True, text=True, check=False).stdout


def _wait_screen(session: str, text: str, timeout: float = 20.0) -> str:
    end = time.monotonic() + timeout
    screen = ""
    while time.monotonic() < end:
        screen = _tmux("capture-pane", "-p", "-t", session)
        if text in screen:
            return screen
        time.sleep(0.1)
    return screen


def test_teleop_keys_drive_u_and_log_reads_in_identify(tmp_path):
    from blimp.sysid import read_log

    log = tmp_path / "tele.csv"
    session = f"nbt{id(tmp_path) % 100000}"
    cmd = (f"cd {ROOT} && PYTHONPATH={ROOT} {sys.executable} -m neuroblimp.cli teleop --sim "
           f"--log {log}; echo TELEOP-EXIT=$?; sleep 60")
    _tmux("new-session", "-d", "-s", session, "-x", "120", "-y", "20", cmd)
    try:
        assert "u = +0.00 V" in _wait_screen(session, "u = +0.00 V")
        _tmux("send-keys", "-t", session, "Up", "Up", "Up")
        assert "u = +0.30 V" in _wait_screen(session, "u = +0.30 V")
        time.sleep(21)                                     # identify needs >= 20 s
        _tmux("send-keys", "-t", session, "j")
        assert "u = +0.20 V" in _wait_screen(session, "u = +0.20 V")
        time.sleep(1)
        _tmux("send-keys", "-t", session, "q")
        screen = _wait_screen(session, "TELEOP-EXIT=")
        assert "TELEOP-EXIT=0" in screen
    finally:
        _tmux("kill-session", "-t", session)
    text = log.read_text()
    assert "t,u,altitude,valid,h_true" in text and "exit 0: quit; motors off" in text
    lg = read_log(log)
    assert set(lg.u.round(3).tolist()) <= {0.0, 0.3, 0.2} and 0.3 in lg.u.round(3)
    assert lg.t[-1] - lg.t[0] >= 20
