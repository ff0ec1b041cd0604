"""Config, supervisor, command parsing, log durability, mocap import, imports, systemd bits."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.command import CommandPort, parse, send
from hardware.config import SafetyConfig, config_from_dict, load_config
from hardware.flightlog import FlightLog, read_flight_log
from hardware.safety import Supervisor
from hardware.watchdog import sd_notify
from nbcore.errors import UserError
from nbcore.fileio import read_csv

ROOT = Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------------------- config


def test_example_config_is_the_defaults():
    ex = load_config(ROOT / "examples" / "blimp.toml")
    de = load_config(None)
    for section in ("pins", "motors", "servo", "radar", "safety", "watchdog", "loop"):
        assert getattr(ex, section) == getattr(de, section), section
    assert (de.pins.motor1_pwm, de.pins.motor1_dir, de.pins.motor2_pwm, de.pins.motor2_dir,
            de.pins.servo) == (19, 26, 12, 21, 17)


@pytest.mark.parametrize("data,key", [
    ({"pins": {"sevro": 17}}, "pins.sevro"),
    ({"pinz": {}}, "pinz"),
    ({"pins": {"servo": 19}}, "pins"),
    ({"servo": {"min_us": 3000.0}}, "servo.min_us"),
    ({"safety": {"envelope": [3.0, 1.0]}}, "safety.envelope"),
    ({"safety": {"descent_u": 0.5}}, "safety.descent_u"),
    ({"motors": {"hardware_pwm": 1}}, "motors.hardware_pwm"),
    ({"radar": {"window": 2.5}}, "radar.window"),
    ({"loop": {"rt_priority": 95}}, "loop.rt_priority"),
    ({"loop": {"nice": -30}}, "loop.nice"),
    ({"watchdog": {"timeout": 0.0}}, "watchdog.timeout"),
])
def test_config_errors_name_the_key(data, key):
    with pytest.raises(UserError) as e:
        config_from_dict(data, source="b.toml")
    assert key in str(e.value) and "\n" not in str(e.value)


def test_config_toml_syntax_error(tmp_path):
    p = tmp_path / "b.toml"
    p.write_text("[pins\n")
    with pytest.raises(UserError, match="not valid TOML"):
        load_config(p)


# ---------------------------------------------------------------------------- supervisor


def test_supervisor_sequence():
    s = Supervisor(SafetyConfig(zero_s=1.0, descent_s=2.0, resume_valid=3))
    assert s.update(0.0, 1.0, True) == 0.0 and s.mode == "wait"
    s.update(0.2, 1.0, True)
    assert s.update(0.4, 1.0, True) is None and s.mode == "fly" and s.resumed
    assert s.update(0.6, None, False) == 0.0 and s.mode == "zero"
    assert s.update(1.4, None, False) == 0.0 and s.mode == "zero"
    assert s.update(1.6, None, False) == -0.35 and s.mode == "descent"
    assert s.update(3.6, None, False) == 0.0 and s.mode == "off"
    assert s.update(3.8, 1.0, True) == 0.0 and s.update(4.0, 1.0, True) == 0.0
    assert s.update(4.2, None, False) == 0.0 and s.valid_run == 0       # run broken
    for t in (4.4, 4.6):
        assert s.update(t, 1.0, True) == 0.0
    assert s.update(4.8, 1.0, True) is None and s.resumed


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(-2, 7), st.booleans()), min_size=1, max_size=80))
def test_supervisor_commands_are_bounded(seq):
    c = SafetyConfig()
    s = Supervisor(c)
    for i, (alt, fresh) in enumerate(seq):
        u = s.update(0.2 * i, alt, fresh)
        if not fresh:
            assert u in (0.0, c.descent_u)
        elif u is not None:
            assert abs(u) <= max(c.envelope_u, abs(c.descent_u))
            if s.mode == "envelope":
                assert (u > 0) == (alt < c.envelope[0])
        else:
            assert c.envelope[0] <= alt <= c.envelope[1] and s.mode == "fly"


# ---------------------------------------------------------------------------- command port


def test_parse_commands():
    assert parse("setpoint 1.5").value == 1.5 and parse("SP 2").name == "setpoint"
    for bad in ("", "setpoint", "setpoint x", "setpoint nan", "fly away", "stop now"):
        with pytest.raises(ValueError):
            parse(bad)


def test_command_port_roundtrip():
    import threading

    port = CommandPort(0)
    got = []
    done = threading.Event()

    def serve():
        while not done.is_set():
            port.poll(lambda c: (got.append(c), f"ok {c.name}")[1])
            done.wait(0.01)

    th = threading.Thread(target=serve)
    th.start()
    try:
        assert send("land", port.port) == "ok land"
        assert send("nonsense", port.port).startswith("error")
        with socket.create_connection(("127.0.0.1", port.port)) as s:   # two lines, one packet
            s.sendall(b"stop\nstatus\n")
            buf = b""
            while buf.count(b"\n") < 2:
                buf += s.recv(100)
        assert buf.decode().split("\n")[:2] == ["ok stop", "ok status"]
    finally:
        done.set()
        th.join()
        port.close()
    assert [c.name for c in got] == ["land", "stop", "status"]
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port.port), timeout=0.5)


# ---------------------------------------------------------------------------- flight log


def _rows_in(path):
    return sum(1 for ln in Path(path).read_text().splitlines()
               if ln and not ln.startswith("#")) - 1


def test_log_lines_reach_the_kernel_while_an_fsync_blocks(tmp_path):
    """The loop only queues lines: a blocked fsync (a stalled SD card) delays neither `row()`
    nor the lines' way into the file, and fsync never runs on the caller's thread."""
    entered, release = threading.Event(), threading.Event()
    threads = []

    def fsync(fd):
        threads.append(threading.get_ident())
        if len(threads) > 1:                 # the header's sync (in __init__) passes at once
            entered.set()
            release.wait(30)
        os.fsync(fd)

    log = FlightLog(tmp_path / "f.csv", fsync=fsync, fsync_interval=0.01)
    try:
        log.row(0.0, 1.0, None, 1.0, True, 0.5, 0.0, 0.3, 0.2)
        assert entered.wait(30), "the sync thread never synced"
        for i in range(1, 50):                  # while the fsync blocks
            log.row(0.2 * i, 1.0, None, 1.0, True, 0.5, 0.0, 0.3, 0.2)
        end = time.monotonic() + 30
        while _rows_in(tmp_path / "f.csv") < 50 and time.monotonic() < end:
            time.sleep(0.01)
        assert _rows_in(tmp_path / "f.csv") == 50 and not release.is_set()
    finally:
        release.set()
        log.close()
    assert threads[0] == threading.get_ident()            # the header, before the loop
    assert threading.get_ident() not in threads[1:-1]      # the periodic syncs: not the loop's
    assert log.stats()["log_dropped_lines"] == 0 and log.fsyncs >= 3
    with pytest.raises(UserError, match="append-only"):
        FlightLog(tmp_path / "f.csv")
    with open(tmp_path / "f.csv", "a") as fh:          # a line cut short by a crash
        fh.write("10.000,1.0,,0.9")
    d = read_flight_log(tmp_path / "f.csv")
    assert len(d["t"]) == 50 and np.isnan(d["h_true"]).all()


def test_log_full_queue_drops_and_counts_instead_of_blocking(tmp_path):
    release = threading.Event()
    log = FlightLog(tmp_path / "f.csv", queue_size=4)
    real_write = log._write_all
    log._write_all = lambda data: (release.wait(30), real_write(data))   # a stalled disk
    try:
        for i in range(20):
            log.row(0.2 * i, 1.0, None, 1.0, True, 0.5, 0.0, 0.3, 0.2)
        assert log.dropped >= 20 - 4 - 1
    finally:
        release.set()
        log.close()
    assert log.stats()["log_dropped_lines"] == log.dropped
    assert _rows_in(tmp_path / "f.csv") == 20 - log.dropped


def test_tick_gc_keeps_the_collector_out_of_the_step_and_restores_it():
    import gc

    from hardware.realtime import TickGC

    assert gc.isenabled()
    g = TickGC()
    g.start()
    try:
        assert not gc.isenabled() and gc.get_freeze_count() > 0
        for _ in range(TickGC.FULL_EVERY):
            g.between_ticks()
    finally:
        g.stop()
    assert gc.isenabled() and gc.get_freeze_count() == 0 and g.ticks == TickGC.FULL_EVERY


def test_priority_is_restored_and_refusals_are_reported(monkeypatch):
    from hardware import realtime

    before = realtime.current()
    got = realtime.raise_priority(before.nice, 0)        # asks for nothing new
    assert got.describe().startswith(before.policy) and not got.refused
    got.restore()

    def refuse(*_a):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "setpriority", refuse)
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    got = realtime.raise_priority(before.nice - 1, 10)
    assert len(got.refused) == 2 and "not permitted" in got.describe()
    assert got.watchdog_rt_priority() == 0
    got.restore()
    assert realtime.current().nice == before.nice


def test_flight_processes_run_numpy_on_one_math_thread():
    """The loop must not wait for BLAS worker threads of normal priority (hardware/realtime):
    set before numpy's import, every pool threadpoolctl sees has one thread; a user's own
    thread count is overridden too."""
    code = ("import os; os.environ['OPENBLAS_NUM_THREADS'] = '4'\n"
            "from hardware.realtime import single_threaded_math\n"
            "assert single_threaded_math() is None\n"
            "import numpy, threadpoolctl\n"
            "numpy.linalg.lstsq(numpy.ones((64, 8)), numpy.ones(64), rcond=None)\n"
            "info = threadpoolctl.threadpool_info()\n"
            "assert info and all(p['num_threads'] == 1 for p in info), info\n"
            "print('ok')\n")
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=root, env={**os.environ, "PYTHONPATH": str(root)}, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]


def test_single_threaded_math_after_numpy_limits_the_pool_or_says_why(monkeypatch):
    import numpy  # noqa: F401 - loaded before, as in a test or a notebook
    import threadpoolctl

    from hardware import realtime

    with threadpoolctl.threadpool_limits(None):
        for name in realtime.MATH_THREADS_ENV:
            monkeypatch.setenv(name, "2")
        assert realtime.single_threaded_math() is None
        assert all(p["num_threads"] == 1 for p in threadpoolctl.threadpool_info())
    monkeypatch.setitem(sys.modules, "threadpoolctl", None)       # not installed
    note = realtime.single_threaded_math()
    assert note and "threadpoolctl is missing" in note


def test_watchdog_timeout_is_derived_from_the_loop_period():
    from hardware.watchdog import TRIP_MARGIN_S, ZERO_WITHIN_S, derived_timeout, timeout_for

    assert derived_timeout(0.2) == pytest.approx(0.45)
    assert derived_timeout(0.2) + TRIP_MARGIN_S <= ZERO_WITHIN_S
    assert derived_timeout(0.05) == pytest.approx(0.45)          # faster loops: the same
    assert derived_timeout(1.0) == pytest.approx(1.25)           # slower: dt + 0.25 s
    assert timeout_for(load_config(None), 0.2) == pytest.approx(0.45)
    cfg = config_from_dict({"watchdog": {"timeout": 0.3}}, source="b.toml")
    assert timeout_for(cfg, 0.2) == 0.3
    with pytest.raises(UserError, match="must exceed the loop period") as e:
        timeout_for(cfg, 0.5)
    assert "watchdog.timeout" in str(e.value)


# ---------------------------------------------------------------------------- mocap


MOTIVE = ("Format Version,1.23,Take Name,Take 1,Capture Frame Rate,120.000000,"
          "Length Units,Millimeters,Coordinate Space,Global\n") + """

,Type,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body
,Name,blimp,blimp,blimp,blimp,blimp,blimp,blimp,blimp
,ID,1,1,1,1,1,1,1,1
,,Rotation,Rotation,Rotation,Rotation,Position,Position,Position,Mean Marker Error
Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,
"""


def _flight(tmp_path, t, alt):
    log = FlightLog(tmp_path / "f.csv")
    for ti, a in zip(t, alt):
        log.row(ti, 1.5, None, a, True, 0.0, 0.0, 0.0, 0.2)
    log.close()
    return tmp_path / "f.csv"


def test_optitrack_import_and_compare(tmp_path, capsys):
    from hardware.analysis import read_optitrack
    from neuroblimp.cli import main

    tm = np.arange(0, 80, 1 / 120)
    hm = 1.5 + 0.5 * np.sin(tm / 5)
    body = "".join(f"{i},{t:.6f},0,0,0,1,10.0,{h * 1000:.3f},20.0,0.1\n"
                   for i, (t, h) in enumerate(zip(tm, hm)))
    mocap = tmp_path / "opti.csv"
    mocap.write_text(MOTIVE + body)
    t, h = read_optitrack(mocap)
    assert np.allclose(h, hm, atol=1e-6) and np.allclose(t, tm, atol=1e-6)
    # the flight log starts 3 s after the mocap; radar noise 0.05 m
    rng = np.random.default_rng(0)
    tl = np.arange(0.2, 60, 0.2)
    alt = 1.5 + 0.5 * np.sin((tl + 3.0) / 5) + rng.normal(0, 0.05, tl.size)
    log = _flight(tmp_path, tl, alt)
    assert main(["log", "compare", str(log), str(mocap), "--json", "-o",
                 str(tmp_path / "m.csv")]) == 0
    import json

    res = json.loads(capsys.readouterr().out)
    assert res["offset_s"] == pytest.approx(-3.0, abs=0.1)
    assert res["rmse_m"] == pytest.approx(0.05, abs=0.01)
    plain = tmp_path / "plain.csv"
    plain.write_text("time,height\n" + "".join(f"{a},{b}\n" for a, b in zip(tm, hm)))
    assert main(["log", "compare", str(log), str(plain), "--offset", "-3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["rmse_m"] == pytest.approx(0.05, abs=0.01)
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    assert main(["log", "compare", str(log), str(bad)]) == 2


def test_log_plot_png(tmp_path):
    pytest.importorskip("matplotlib")
    from neuroblimp.cli import main

    log = _flight(tmp_path, np.arange(0.2, 20, 0.2), np.full(99, 1.4))
    out = tmp_path / "fig6.png"
    assert main(["log", "plot", str(log), "-o", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_log_errors_are_what_the_controller_was_given(tmp_path, capsys):
    """`log errors`: h_ref - altitude of the ticks the controller drove (safety mode fly),
    which `infer` replays to the u the loop applied."""
    import json

    from neuroblimp.cli import main

    log = tmp_path / "f.csv"
    assert main(["fly", "--sim", "--controller", str(ROOT / "examples" / "snn.json"),
                 "--log", str(log), "--duration", "40", "--no-watchdog", "--port", "-1",
                 "--sim-faults", "drop:20-24", "--backend", "reference"]) == 0
    capsys.readouterr()
    out = tmp_path / "errors.csv"
    assert main(["log", "errors", str(log), "-o", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    d, e = read_flight_log(log), read_csv(out)
    assert info["rows"] == e["t"].size and info["rows"] + info["skipped_ticks"] == d["t"].size
    assert info["skipped_ticks"] > 5 + 3                  # waiting, then the radar outage
    assert e["error"] == pytest.approx(np.interp(e["t"], d["t"], d["h_ref"] - d["altitude"]),
                                       abs=1e-9)
    u = tmp_path / "u.csv"
    assert main(["infer", str(ROOT / "examples" / "snn.json"), "--errors", str(out),
                 "--backend", "reference", "-o", str(u)]) == 0
    replay = read_csv(u)["u"]
    first = e["t"] < 20.0                 # before the outage (the loop resets the controller)
    assert np.abs(replay[first] - e["u_flight"][first]).max() < 1e-3     # 4-decimal log
    capsys.readouterr()
    assert main(["log", "errors", str(log), "-o", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["log", "errors", str(log), "-o", str(log), "--force"]) == 2
    assert "replace the flight log" in capsys.readouterr().err


# ---------------------------------------------------------------------------- on board


def test_loop_imports_only_the_core():
    code = ("import sys; import hardware.fly, hardware.loop, hardware.outputs, "
            "hardware.radar_input, hardware.watchdog, hardware.teleop, hardware.cli, "
            "radar.device, radar.pipeline, radar.filters, blimp.actuator, snnir.reference; "
            "bad = [m for m in sys.modules if m.split('.')[0] in "
            "('scipy', 'matplotlib', 'torch', 'lava', 'deap', 'dask')]; print(bad)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_systemd_unit_and_motors_off(tmp_path):
    unit = (ROOT / "hardware" / "neuroblimp-fly.service").read_text()
    assert "WatchdogSec=" in unit and "Type=notify" in unit
    assert "ExecStopPost=" in unit and "motors-off" in unit.split("ExecStopPost=")[1]
    from neuroblimp.cli import main

    assert main(["motors-off", "--factory", "mock", "--quiet"]) == 0


def test_sd_notify(tmp_path, monkeypatch):
    path = str(tmp_path / "notify")
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(path)
    try:
        monkeypatch.setenv("NOTIFY_SOCKET", path)
        assert sd_notify("WATCHDOG=1")
        assert s.recv(100) == b"WATCHDOG=1"
        monkeypatch.delenv("NOTIFY_SOCKET")
        assert not sd_notify("READY=1")
    finally:
        s.close()


def test_teleop_script_runs_on_the_virtual_clock_and_bad_scripts_are_one_line(tmp_path,
                                                                              capsys):
    from neuroblimp.cli import main

    log = tmp_path / "t.csv"
    assert main(["teleop", "--sim", "--log", str(log), "--no-watchdog", "--outputs", "none",
                 "--script", "0:0.6,3:-0.6,6:0", "--duration", "8"]) == 0
    d = read_flight_log(log)
    assert "script done" in d["events"][-1][1]
    assert d["t"][-1] == pytest.approx(8.0) and set(np.round(d["u"], 3)) <= {0.6, -0.6, 0.0}
    assert np.all(d["u"][(d["t"] > 3.1) & (d["t"] < 5.9)] == -0.6)
    capsys.readouterr()
    for bad, msg in ((["--script", "0:0.5"], "needs --sim"),
                     (["--sim", "--script", "0:9"], "u_max"),
                     (["--sim", "--script", "5:0.1,2:0.2"], "increase"),
                     (["--sim", "--script", "zero"], "T:U")):
        assert main(["teleop", "--log", str(tmp_path / "x.csv"), *bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and msg in err[0], err


def test_radar_background_setting(tmp_path):
    from hardware.config import load_config
    from hardware.radar_input import build_pipeline
    from nbcore.errors import UserError
    from radar.frames import RadarParams

    params = RadarParams()
    assert build_pipeline(load_config(None), params)[0].mode == "self"     # the default
    for value, mode in (("none", "none"), ("self", "self")):
        cfg = tmp_path / f"{value}.toml"
        cfg.write_text(f'[radar]\nbackground = "{value}"\n')
        assert build_pipeline(load_config(cfg), params)[0].mode == mode
    bad = tmp_path / "bad.toml"
    bad.write_text('[radar]\nbackground = "selff"\n')
    with pytest.raises(UserError, match="unknown background"):
        build_pipeline(load_config(bad), params)



def test_read_records_splits_a_record_a_killed_writer_cut_at_a_page_boundary(tmp_path):
    # SIGKILL inside a write stops the copy at a page boundary: the dead writer's last record
    # is cut there and the next process's line follows it on the same line
    from hardware.outputs import read_records

    page = os.sysconf("SC_PAGE_SIZE")
    full = "53115.696929,19126,loop,0.387511,0.387511,0.000\n"
    dog = "53115.703074,19131,watchdog,0.000000,0.000000,90.000\n"
    tail = ".000000,1,loop,0.000000,0.000000,0.000\n"       # a record: digits + this
    for cut in (29, 15, 8):                          # inside d1, inside pid, inside mono
        start = page - cut                           # where the cut record begins
        n = start // len(full) - 1
        prefix = full * n + "1" * (start - n * len(full) - len(tail)) + tail
        assert len(prefix) == start
        path = tmp_path / f"rec{cut}.csv"
        path.write_text(prefix + full[:cut] + dog + dog)
        recs = read_records(path)
        assert len(recs) == n + 1 + 2                # the cut record dropped
        assert [r["source"] for r in recs[-3:]] == ["loop", "watchdog", "watchdog"]
        assert recs[-2]["mono"] == 53115.703074 and recs[-2]["pid"] == 19131
    (tmp_path / "bad.csv").write_text(full + "1,2,3\n")
    with pytest.raises(ValueError, match="malformed record at byte"):
        read_records(tmp_path / "bad.csv")
