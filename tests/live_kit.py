"""Helpers of the ground-station tests and `bench/live.py`: start a command with `--live`,
talk HTTP and SSE to it (stdlib http.client), drive Debian's headless Chromium (Selenium)."""

from __future__ import annotations

import http.client
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
URL = re.compile(r"ground station (http://[\d.]+:(\d+)/)(?:#token=(\S+))?")
CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
#: root in a container, and a closed network: no sandbox, no GPU, no background connections
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--disable-dev-shm-usage",
                  "--window-size=1400,1250")

def wait_for(pred, timeout: float = 20.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(0.02)
    return pred()


def spawn(*args: str) -> tuple[subprocess.Popen, str, int, str | None]:
    """Start `neuroblimp ARGS` and read the ground station's address from its stderr (the
    rest of stderr is drained on a thread, so the process never blocks on it)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen([sys.executable, "-m", "neuroblimp.cli", *args], cwd=ROOT, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = []
    for _ in range(20):
        line = p.stderr.readline()
        lines.append(line)
        m = URL.search(line)
        if m:
            p.err_lines = lines                   # type: ignore[attr-defined]
            threading.Thread(target=lambda: lines.extend(p.stderr), daemon=True).start()
            return p, m.group(1), int(m.group(2)), m.group(3)
        if not line:
            break
    p.kill()
    raise AssertionError("no ground station address: " + "".join(lines) + p.stderr.read())


def spawn_flight(log: Path, duration: float = 60.0, waypoints: str = "1.2",
                 controller: str = str(ROOT / "examples" / "snn.json"), *extra: str
                 ) -> tuple[subprocess.Popen, str, int, str | None]:
    """`fly --sim --clock real --live 0` without watchdog or command port."""
    return spawn("fly", "--sim", "--clock", "real", "--controller", controller,
                 "--log", str(log), "--no-watchdog", "--port", "-1",
                 "--duration", repr(duration), "--waypoints", waypoints, "--live", "0", *extra)


def request(port: int, method: str, path: str, body: str | None = None,
            token: str | None = None, host: str | None = None) -> tuple[int, dict, bytes]:
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    headers = {"Content-Type": "text/plain"}
    if token is not None:
        headers["Authorization"] = f"Bearer {token}"
    if host is not None:
        headers["Host"] = host
    c.request(method, path, body=body, headers=headers)
    r = c.getresponse()
    data = r.read()
    c.close()
    return r.status, dict(r.getheaders()), data


class Stream:
    """An SSE reader on its own thread: every JSON message, in order."""

    def __init__(self, port: int, path: str = "/telemetry") -> None:
        self.messages: list[dict] = []
        self.arrivals: list[float] = []          # time.time() at each message
        self.conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        self.conn.request("GET", path)
        self.resp = self.conn.getresponse()
        assert self.resp.status == 200
        assert self.resp.getheader("Content-Type").startswith("text/event-stream")
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        try:
            for raw in self.resp:
                line = raw.decode().rstrip("\n")
                if line.startswith("data: "):
                    self.messages.append(json.loads(line[6:]))
                    self.arrivals.append(time.time())
        except (OSError, ValueError):
            pass

    def of(self, kind: str) -> list[dict]:
        return [m for m in self.messages if m.get("type") == kind]

    def close(self) -> None:
        self.conn.close()


def browser_missing() -> str | None:
    """Why the browser tests cannot run here, or None."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (the [dev] extra)"
    for exe in (CHROMIUM, CHROMEDRIVER):
        if not os.path.exists(exe):
            return f"{exe} is missing (apt-get install chromium chromium-driver)"
    return None


def chromium() -> Any:
    """Headless Chromium under chromedriver, with the browser's console log kept."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in CHROMIUM_FLAGS:
        opts.add_argument(flag)
    opts.add_argument("--user-data-dir=" + tempfile.mkdtemp(prefix="nb-chromium-"))
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)


def console_errors(driver: Any, allow: tuple[str, ...] = ()) -> list[str]:
    """SEVERE console entries since the last call, less those containing an `allow` text."""
    return [e["message"] for e in driver.get_log("browser")
            if e["level"] == "SEVERE" and not any(a in e["message"] for a in allow)]


def save_artefact(path: Path) -> None:
    """Copy a test artefact to $NEUROBLIMP_ARTEFACTS when it is set (CI keeps that folder)."""
    dest = os.environ.get("NEUROBLIMP_ARTEFACTS")
    if dest:
        Path(dest).mkdir(parents=True, exist_ok=True)
        shutil.copy(path, Path(dest) / path.name)


def median(xs: list[float]) -> float:
    s = sorted(xs)
    n = len(s)
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])
