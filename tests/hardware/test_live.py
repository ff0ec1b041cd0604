"""The ground station without a browser: the hub, the stream, the snapshot, the token, the
replay, the probes, the packaged assets (stdlib http.client only)."""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from live_kit import Stream, request, spawn, spawn_flight, wait_for

from hardware.live.hub import TelemetryHub
from hardware.live.station import parse_bind
from nbcore.errors import UserError

ROOT = Path(__file__).resolve().parents[2]
SNN = str(ROOT / "examples" / "snn.json")

STEP_FIELDS = {"type", "seq", "t", "wall", "h_ref", "h_true", "altitude", "valid", "u",
               "servo_deg", "duty", "mode", "reference", "lateness_ms", "period_ms", "ticks",
               "deadline_misses", "skipped", "battery_v", "controller", "radar"}


# ---------------------------------------------------------------------------- units


def test_loopback_host_header():
    from hardware.live.server import loopback_host

    for h in ("127.0.0.1:8766", "localhost:1", "localhost", "[::1]:8766", "127.1.2.3"):
        assert loopback_host(h), h
    for h in ("", "blimp.local:8766", "192.168.1.2:80", "evil.test", "[::2]:1", "localhost.evil"):
        assert not loopback_host(h), h


def test_parse_bind_defaults_to_loopback_and_needs_a_flag_for_others():
    assert parse_bind("8766") == ("127.0.0.1", 8766, False)
    assert parse_bind("127.0.0.1:0") == ("127.0.0.1", 0, False)
    assert parse_bind("localhost:9000") == ("localhost", 9000, False)
    assert parse_bind("[::1]:9000") == ("::1", 9000, False)
    for spec in ("0.0.0.0:8766", "192.168.1.20:8766", "blimp.local:80"):
        with pytest.raises(UserError, match="--live-public"):
            parse_bind(spec)
        assert parse_bind(spec, allow_public=True)[2] is True
    for bad in ("", "x", "1:2:x", "70000", "[::1]9000", ":80"):
        with pytest.raises(UserError):
            parse_bind(bad)


def test_public_bind_prints_a_warning(monkeypatch, capsys):
    import argparse

    from hardware.live import station

    class FakeStation:
        def __init__(self, host, port, meta, **kw):
            assert kw["public"] is True
            self.where, self.url, self.token, self.inbox = f"{host}:{port}", "u", "t", None

        def announce(self):
            pass

    monkeypatch.setattr(station, "Station", FakeStation)
    args = argparse.Namespace(live="0.0.0.0:8766", live_public=True)
    station.start_station(args, {}, commands=False)
    assert "warning: the ground station listens on 0.0.0.0:8766" in capsys.readouterr().err
    with pytest.raises(UserError):
        station.start_station(argparse.Namespace(live="0.0.0.0:1", live_public=False), {},
                              commands=False)


class Sink:
    def __init__(self, fail_after: int | None = None) -> None:
        self.data = b""
        self.writes = 0
        self.fail_after = fail_after

    def __call__(self, b: bytes) -> None:
        self.writes += 1
        if self.fail_after is not None and self.writes > self.fail_after:
            raise BrokenPipeError("gone")
        self.data += b

    def messages(self) -> list[dict]:
        return [json.loads(ln[6:]) for ln in self.data.decode().split("\n")
                if ln.startswith("data: ")]


def _stream_thread(hub, sink, **kw):
    c = hub.attach("test")
    assert c is not None
    out = {}

    def go():
        out["why"] = hub.stream(c, sink, keepalive=0.05, **kw)
        hub.detach(c)

    th = threading.Thread(target=go, daemon=True)
    th.start()
    return th, out


def test_hub_orders_encodes_once_resumes_and_stays_bounded():
    hub = TelemetryHub({"source": "test"}, ring=1000, inbox=1000)
    hub.start()
    hub.publish({"type": "step", "t": 0.2, "x": np.array([1.0, np.nan]), "ok": np.bool_(True)})
    wait_for(lambda: hub.seq == 1)
    first = Sink()
    th, out = _stream_thread(hub, first, backlog=True)
    for i in range(2, 201):
        hub.publish({"type": "step", "t": 0.2 * i, "v": float("inf")})
    hub.event(40.0, "mode fly -> zero: test")
    wait_for(lambda: hub.seq == 201)
    resumed = Sink()
    th2, out2 = _stream_thread(hub, resumed, after=190)
    hub.end({"exit_code": 0})
    hub.close(timeout=2.0)
    th.join(5)
    th2.join(5)
    msgs = first.messages()
    assert msgs[0]["type"] == "meta" and msgs[0]["source"] == "test"
    body = msgs[1:]
    assert [m["seq"] for m in body] == list(range(1, 203))       # nothing lost, in order
    assert body[0]["x"] == [1.0, None] and body[0]["ok"] is True  # plain JSON, NaN -> null
    assert body[1]["v"] is None
    assert body[-2] == {"type": "event", "t": 40.0, "text": "mode fly -> zero: test",
                        "seq": 201}
    assert body[-1]["type"] == "end" and out["why"] == "closed"
    assert [m["seq"] for m in resumed.messages()[1:]] == list(range(191, 203))
    st = hub.status()["server"]
    assert st["ring"] == 202 and st["dropped_records"] == 0 and st["dropped_clients"] == 0
    assert hub.last["t"] == pytest.approx(40.0) and hub.ended == {"exit_code": 0}


def test_publish_never_waits_for_a_stalled_pump():
    gate = threading.Event()

    def stuck(rec):
        gate.wait(10)
        return rec

    hub = TelemetryHub({}, expand=stuck, inbox=100)
    hub.start()
    for i in range(10_000):
        hub.publish({"type": "step", "t": i})
    assert hub.published == 10_000
    assert hub.dropped_records >= 10_000 - 100 - 1       # the inbox dropped the oldest
    gate.set()
    hub.close(timeout=5.0)
    assert hub.seq <= 101 and hub.last["t"] == 9999       # the newest survived


class SlowSink(Sink):
    """Takes the meta message, then blocks on the first batch until released."""

    def __init__(self) -> None:
        super().__init__()
        self.release = threading.Event()

    def __call__(self, b: bytes) -> None:
        super().__call__(b)
        if self.writes == 2:
            self.release.wait(10)


def test_lagging_and_broken_clients_are_dropped():
    hub = TelemetryHub({}, ring=20, max_clients=2)
    hub.start()
    broken = Sink(fail_after=2)
    th, out = _stream_thread(hub, broken)
    slow = SlowSink()
    th2, out2 = _stream_thread(hub, slow)
    assert hub.attach("third") is None                    # max_clients streams at once
    hub.publish({"type": "step", "t": 0})
    th.join(5)
    assert out["why"] == "gone"                           # its socket failed
    assert wait_for(lambda: slow.writes == 2)
    for i in range(1, 41):                                # the slow one is 40 behind
        hub.publish({"type": "step", "t": i})
    assert wait_for(lambda: hub.seq == 41)
    slow.release.set()
    th2.join(5)
    assert out2["why"] == "lagged"
    st = hub.status()["server"]
    assert st["dropped_clients"] == 2 and st["ring"] == 20           # bounded
    hub.close()


def test_a_failing_telemetry_never_reaches_the_loop(capsys):
    from types import SimpleNamespace

    from hardware.live.probe import FlightTelemetry

    class Broken:
        def publish(self, rec):
            raise RuntimeError("disk on fire")

    tele = FlightTelemetry(Broken(), None, None)
    loop = SimpleNamespace(t=0.2, h_ref=1.0, altitude=1.0, landing=None, setpoint=None,
                           supervisor=SimpleNamespace(mode="fly", resumed=False), ticks=1,
                           misses=0, skipped=0, controller=None)
    cmd = SimpleNamespace(u=0.1, servo_deg=0.0, duty=(0.2, 0.2))
    for _ in range(50):
        tele.step(loop, cmd, h_true=None, fresh=True, stepped=True, lateness=0.0, period=0.2)
    assert tele.errors == FlightTelemetry.MAX_ERRORS          # then it stops trying
    assert capsys.readouterr().err.count("telemetry failed") == 1


@pytest.mark.parametrize("kind", ["snn", "ann", "pid"])
def test_controller_probe_same_on_both_backends(kind):
    import backends.cpu as cpu
    import snnir
    from hardware.live.probe import ControllerProbe
    from snnir.reference import compile as ref_compile

    if not cpu.AVAILABLE:
        pytest.skip("the CPU extension is not built")
    net = snnir.load(ROOT / "examples" / f"{kind}.json")
    errors = np.random.default_rng(1).uniform(-2, 2, 40)
    seen = []
    for ctrl in (ref_compile(net), cpu.compile(net, mode="f64")):
        probe = ControllerProbe(net)
        recs = []
        for i, e in enumerate(errors):
            ctrl.step(e)
            recs.append(probe.expand(probe.capture(ctrl, float(e), True, reset=i == 0)))
        seen.append(recs)
    keys = {"snn": ("spikes", "trace", "v"), "ann": ("hidden",), "pid": ("p", "i", "d")}[kind]
    for a, b in zip(*seen):
        for k in keys:
            np.testing.assert_allclose(np.asarray(a[k], float), np.asarray(b[k], float),
                                       atol=1e-9)
    if kind == "pid":                    # P + I + D is the unclamped command
        pid = net.nodes[0]
        last = seen[0][-1]
        assert last["p"] == pytest.approx(pid.kp * errors[-1])
        assert last["d"] == pytest.approx(pid.kd * (errors[-1] - errors[-2]) / net.dt)
    if kind == "ann":
        assert len(seen[0][0]["hidden"]) == ControllerProbe(net).units


def test_range_profile_shows_the_detection():
    from hardware.clock import VirtualClock
    from hardware.config import load_config
    from hardware.live.probe import PipelineTap
    from hardware.radar_input import build_pipeline
    from hardware.sim import SimRadar, SimWorld

    clock = VirtualClock()
    world = SimWorld(clock, h0=1.5)
    src = SimRadar(world, clock)
    pipe, _ = build_pipeline(load_config(None), src.params, src.background())
    tap = PipelineTap(pipe)
    assert tap.take() is None
    det = tap.process(src.read_frame(timeout=1.0).iq)
    r = tap.expand(tap.take())
    assert r["valid"] and r["range"] == det.range and abs(det.range - 1.5) < 0.1
    prof = r["profile_db"]
    assert len(prof) == tap.meta()["bins"]
    peak = int(np.argmax(prof))
    assert abs(peak * tap.meta()["bin_m"] - det.range) < 0.3     # the floor is the peak
    assert prof[peak] > r["threshold_db"]
    assert "map" not in tap.take() and "profile_db" not in tap.expand(tap.take())  # once


# ---------------------------------------------------------------------------- assets


def test_assets_are_packaged_and_pinned(tmp_path):
    from fnmatch import fnmatch

    try:
        import tomllib
    except ImportError:
        import tomli as tomllib
    from hardware.live.server import static_files

    files = static_files()
    for name in ("index.html", "app.js", "app.css", "favicon.svg", "vendor/uPlot.iife.min.js",
                 "vendor/uPlot.min.css", "vendor/uPlot.LICENSE", "vendor/README.md"):
        assert name in files, name
    readme = files["vendor/README.md"].read_text()
    pinned = re.findall(r"([0-9a-f]{64})  (\S+)", readme)
    assert len(pinned) == 2
    for digest, name in pinned:
        assert hashlib.sha256(files["vendor/" + name].read_bytes()).hexdigest() == digest
    assert "v1.6.32" in files["vendor/uPlot.iife.min.js"].read_text()[:80]
    assert "MIT License" in files["vendor/uPlot.LICENSE"].read_text()
    # in the wheel: maturin packs a listed package's files unless excluded or git-ignored
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["maturin"]
    assert "hardware" in cfg["python-packages"]
    rel = [f"hardware/live/static/{n}" for n in files]
    assert not [r for r in rel for pat in cfg.get("exclude", []) if fnmatch(r, pat)]
    if shutil.which("git") and (ROOT / ".git").exists():
        ignored = subprocess.run(["git", "check-ignore", *rel], cwd=ROOT, capture_output=True,
                                 text=True)
        assert ignored.stdout == ""
    # found from the installed package, wherever the process runs
    out = subprocess.run([sys.executable, "-c", "from hardware.live.server import static_files;"
                          "print(sorted(static_files()))"], cwd=tmp_path, capture_output=True,
                         text=True)
    assert out.returncode == 0, out.stderr
    assert "vendor/uPlot.iife.min.js" in out.stdout
    # the page asks no other host for anything
    for name in ("index.html", "app.js", "app.css"):
        assert not re.search(r"https?://", files[name].read_text()), name


# ---------------------------------------------------------------------------- end to end


def test_fly_live_stream_status_token_and_commands(tmp_path):
    log = tmp_path / "f.csv"
    p, url, port, token = spawn_flight(log, 60.0)
    try:
        assert token and url.startswith("http://127.0.0.1:")
        code, headers, body = request(port, "GET", "/")
        assert code == 200 and b"<title>neuroblimp ground station</title>" in body
        assert "default-src 'self'" in headers["Content-Security-Policy"]
        code, headers, js = request(port, "GET", "/static/vendor/uPlot.iife.min.js")
        assert code == 200 and headers["Content-Type"].startswith("text/javascript")
        assert request(port, "GET", "/static/../../pyproject.toml")[0] == 404
        assert request(port, "GET", "/status", host="rebound.example:80")[0] == 421
        assert request(port, "POST", "/command", "stop", token=token, host="evil.test")[0] \
            == 421
        stream = Stream(port)
        assert wait_for(lambda: len(stream.of("step")) >= 5)
        meta = stream.messages[0]
        assert meta["type"] == "meta" and meta["source"] == "fly" and meta["kind"] == "snn"
        assert meta["controls"] == ["setpoint", "schedule", "land", "stop"]
        assert meta["radar"]["bins"] > 10 and meta["envelope"] == [0.0, 4.0]
        steps = stream.of("step")
        assert STEP_FIELDS <= set(steps[0])
        seqs = [m["seq"] for m in steps]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
        # one message a tick: the loop's tick count and clock both advance from each to the
        # next (the clock is the wall's, so the spacing itself is not asserted: a late tick
        # followed by an on-time one is closer than a period)
        assert np.all(np.diff([m["ticks"] for m in steps]) >= 1)
        assert np.all(np.diff([m["t"] for m in steps]) > 0)
        # the snapshot
        code, _, body = request(port, "GET", "/status")
        st = json.loads(body)
        assert code == 200 and st["meta"]["session"] == meta["session"]
        assert st["last"]["type"] == "step" and st["server"]["clients_total"] >= 1
        # the token: none, wrong, right
        assert request(port, "POST", "/command", "setpoint 1.7")[0] == 401
        assert request(port, "POST", "/command", "stop", token="x" + token)[0] == 403
        assert request(port, "GET", "/auth")[0] == 401
        assert request(port, "GET", "/auth", token=token)[0] == 200
        assert p.poll() is None                                 # refused: still flying
        code, _, body = request(port, "POST", "/command", "setpoint 1.7", token=token)
        assert code == 200 and json.loads(body) == {"ok": True, "reply": "ok setpoint 1.7"}
        code, _, body = request(port, "POST", "/command", "setpoint 9", token=token)
        assert code == 400 and "outside the envelope" in json.loads(body)["reply"]
        code, _, body = request(port, "POST", "/command", "dance", token=token)
        assert code == 400 and "unknown command" in json.loads(body)["reply"]
        code, _, body = request(port, "POST", "/command", "status", token=token)
        assert code == 200 and {"t", "mode", "h_ref"} <= set(json.loads(json.loads(body)["reply"]))
        assert wait_for(lambda: any(m["h_ref"] == 1.7 for m in stream.of("step")))
        code, _, body = request(port, "POST", "/command", "stop", token=token)
        assert code == 200 and json.loads(body)["reply"] == "ok stop"
        assert p.wait(20) == 4
        assert wait_for(lambda: stream.of("end"))
        stream.close()
    finally:
        if p.poll() is None:
            p.kill()
        p.wait()
    end = stream.of("end")[0]["summary"]
    assert end["exit_code"] == 4 and end["reason"] == "stop command"
    texts = [m["text"] for m in stream.of("event")]
    assert "command: setpoint 1.7 m" in texts and "command: stop" in texts
    from hardware.flightlog import read_flight_log

    d = read_flight_log(log)
    t_cmd = next(t for t, text in d["events"] if text == "command: setpoint 1.7 m")
    assert np.all(d["h_ref"][d["t"] > t_cmd + 1e-6] == 1.7)
    assert any(text.startswith("ground station http://127.0.0.1:") for _, text in d["events"])
    assert token not in log.read_text()                      # the log never holds the token


def test_live_port_in_use_is_one_line(tmp_path):
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(1)
    busy = s.getsockname()[1]
    try:
        from neuroblimp.cli import main

        rc = main(["fly", "--sim", "--controller", SNN, "--log", str(tmp_path / "f.csv"),
                   "--no-watchdog", "--port", "-1", "--duration", "5", "--live", str(busy)])
    finally:
        s.close()
    assert rc == 2


def test_replay_serves_a_recorded_flight_read_only(tmp_path):
    from neuroblimp.cli import main

    log = tmp_path / "rec.csv"
    assert main(["fly", "--sim", "--controller", SNN, "--log", str(log), "--no-watchdog",
                 "--port", "-1", "--duration", "16", "--waypoints", "1.5",
                 "--sim-faults", "drop:6-9"]) == 0
    p, url, port, token = spawn("log", "replay", str(log), "--live", "127.0.0.1:0",
                                "--speed", "40", "--linger", "30")
    try:
        assert token is None                              # read-only: no token printed
        stream = Stream(port, "/telemetry?backlog=1")
        assert wait_for(lambda: stream.of("end"))
        assert request(port, "POST", "/command", "stop", token="anything")[0] in (403, 409)
        stream.close()
    finally:
        p.kill()
        p.wait()
    meta = stream.messages[0]
    assert meta["source"] == "replay" and meta["controls"] == [] and meta["kind"] == "snn"
    steps = stream.of("step")
    assert len(steps) == 80 and steps[0]["t"] == pytest.approx(0.2)
    assert {"h_ref", "h_true", "altitude", "valid", "u", "servo_deg", "duty",
            "period_ms"} <= set(steps[0])
    assert {m["mode"] for m in steps} >= {"fly", "zero"}          # from the mode events
    assert stream.of("end")[0]["summary"]["exit_code"] == 0
    assert any(m["text"].startswith("mode fly -> zero") for m in stream.of("event"))


def test_replay_bad_input_is_one_line(tmp_path):
    from neuroblimp.cli import main

    assert main(["log", "replay", str(tmp_path / "missing.csv"), "--live", "0"]) == 2
    empty = tmp_path / "empty.csv"
    empty.write_text("t,h_ref\n")
    assert main(["log", "replay", str(empty), "--live", "0"]) == 2
    assert main(["log", "replay", str(empty), "--live", "0", "--speed", "0"]) == 2


@pytest.mark.skipif(shutil.which("tmux") is None, reason="needs tmux")
def test_teleop_live_streams_and_the_page_can_only_stop(tmp_path):
    log = tmp_path / "tele.csv"
    session = f"nbl{id(tmp_path) % 100000}"
    cmd = (f"cd {ROOT} && PYTHONPATH={ROOT} {sys.executable} -m neuroblimp.cli teleop --sim "
           f"--no-watchdog --log {log} --live 0; echo TELEOP-EXIT=$?; sleep 60")

    def screen() -> str:
        return subprocess.run(["tmux", "capture-pane", "-p", "-t", session],
                              capture_output=True, text=True).stdout

    subprocess.run(["tmux", "new-session", "-d", "-s", session, "-x", "200", "-y", "20", cmd],
                   check=True)
    try:
        m = wait_for(lambda: re.search(r"ground station http://127\.0\.0\.1:(\d+)/#token=(\S+)",
                                       screen()))
        assert m, screen()
        port, token = int(m.group(1)), m.group(2)
        stream = Stream(port)
        assert wait_for(lambda: len(stream.of("step")) >= 3)
        assert stream.messages[0]["source"] == "teleop"
        assert stream.messages[0]["controls"] == ["stop"]
        step = stream.of("step")[-1]
        assert step["mode"] == "teleop" and step["u"] == 0.0 and step["h_true"] is not None
        code, _, body = request(port, "POST", "/command", "setpoint 1.5", token=token)
        assert code == 400 and "the operator drives" in json.loads(body)["reply"]
        assert request(port, "POST", "/command", "stop")[0] == 401
        code, _, body = request(port, "POST", "/command", "stop", token=token)
        assert code == 200
        assert wait_for(lambda: "TELEOP-EXIT=0" in screen())
        assert wait_for(lambda: stream.of("end"))
        stream.close()
    finally:
        subprocess.run(["tmux", "kill-session", "-t", session], capture_output=True)
    assert stream.of("end")[0]["summary"]["reason"] == "stop from the ground station"
    assert "exit 0: stop from the ground station; motors off" in log.read_text()


def test_the_ground_station_imports_only_the_core():
    code = ("import sys; import hardware.live.station, hardware.live.server, hardware.live.hub, "
            "hardware.live.probe, hardware.live.commands, hardware.live.replay; "
            "bad = [m for m in sys.modules if m.split('.')[0] in "
            "('scipy', 'matplotlib', 'torch', 'lava', 'deap', 'dask', 'selenium')]; print(bad)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
