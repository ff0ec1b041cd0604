"""Whole processes: signals, the command port, the watchdog (SIGKILL, SIGSTOP), log durability.

The loop runs as `neuroblimp fly --sim` in a child process with `--outputs record:FILE`, an
actuator backend that appends every command (with the system-wide monotonic time) to a file
that the watchdog process writes to as well. The freeze tests run the production watchdog
timeout (derived from the loop period); the others a generous one (the slow-disk test's fsyncs
are longer than its timeout, so a loop that waited for one would still trip it). The watchdog's
own wake-up delay (how late the scheduler let it run) is read from its trip message and
discounted, so a loaded machine cannot fail the 0.5 s check; `bench/soak.py --watchdog`
measures the latency whole and `bench/watchdog_load.py` the false-trip rate under load.
"""

from __future__ import annotations

import os
import re
import signal
import time

import pytest

from hardware.command import send
from hardware.flightlog import read_flight_log
from hardware.outputs import read_records
from hardware.watchdog import TRIP_MARGIN_S, ZERO_WITHIN_S, derived_timeout

#: a watchdog timeout a loaded CI machine keeps, for the tests that are not about the watchdog
#: (with 4 CPU hogs and 4 simulated flights on 2 cores a loop went 3 s without a heartbeat)
GENEROUS = "[watchdog]\ntimeout = 3.0\n"


def _start(hw, tmp, *extra, clock="real", config=GENEROUS, fsync_delay=None,
           duration="600"):
    tmp.mkdir(parents=True, exist_ok=True)
    log, rec = tmp / "f.csv", tmp / "rec.csv"
    cfg = tmp / "blimp.toml"
    cfg.write_text(config)
    p = hw.spawn_fly("--sim", "--clock", clock, "--controller", hw.snn, "--log", str(log),
                     "--config", str(cfg),
                     "--outputs", f"record:{rec}", "--waypoints", "2.0", "--hold", "600",
                     "--duration", duration, *extra, fsync_delay=fsync_delay)
    return p, log, rec


def _flying(rec):
    if not rec.exists():
        return False
    return any(r["source"] == "loop" and r["duty1"] > 0 for r in read_records(rec))


def _stop(p):
    if p.poll() is None:
        p.kill()
    p.wait(timeout=10)


@pytest.mark.parametrize("sig,code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_motors_off_log_flushed_exit_code(hw, tmp, sig, code):
    p, log, rec = _start(hw, tmp)
    try:
        assert hw.wait_for(lambda: _flying(rec)), p.stderr.read() if p.poll() else ""
        p.send_signal(sig)
        assert p.wait(timeout=15) == code
    finally:
        _stop(p)
    last = read_records(rec)[-1]
    assert last["source"] in ("loop", "watchdog")
    assert last["duty1"] == 0 and last["duty2"] == 0 and last["servo_deg"] == 90.0
    loop_last = [r for r in read_records(rec) if r["source"] == "loop"][-1]
    assert loop_last["duty1"] == 0 and loop_last["servo_deg"] == 90.0
    d = read_flight_log(log)
    assert d["summary"]["exit_code"] == code
    assert any(f"exit {code}" in text for _, text in d["events"])
    assert not any("watchdog: tripped" in text for _, text in d["events"])


def _freeze(hw, tmp, how):
    """Fly, then kill or stop the loop at some phase of its tick: (log, records, kill time,
    the watchdog's records), or the reason (a string) when the watchdog tripped before the
    freeze: a loaded machine kept the loop from beating for 0.45 s (the false-trip rate under
    load is bench/watchdog_load.py's measure, not this test's)."""
    p, log, rec = _start(hw, tmp, config="")
    try:
        assert hw.wait_for(lambda: _flying(rec) or p.poll() is not None)
        time.sleep(0.05 + 0.2 * (os.getpid() % 7) / 7)        # some phase of the tick
        t_kill = time.monotonic()
        if p.poll() is not None:
            return f"exit {p.returncode} before the freeze: {p.stderr.read()[-500:]}"
        os.kill(p.pid, getattr(signal, how))
        zero = hw.wait_for(lambda: [r for r in read_records(rec) if r["source"] == "watchdog"],
                           timeout=10)
        assert zero, "the watchdog never zeroed the outputs"
        if zero[0]["mono"] < t_kill:
            return f"tripped {t_kill - zero[0]['mono']:.3f} s before the freeze"
        # the frozen loop is killed too: it cannot wake up and drive again
        assert p.wait(timeout=10) == -signal.SIGKILL
    finally:
        _stop(p)
    return log, rec, t_kill, zero


@pytest.mark.parametrize("how", ["SIGKILL", "SIGSTOP"])
def test_watchdog_zeroes_outputs_when_the_loop_dies_or_freezes(hw, tmp, how):
    """With the production timeout: a frozen loop's outputs are zero within 0.5 s (less the
    time the scheduler kept the watchdog itself from running, which it reports). A false trip
    before the freeze (a loaded machine) is tried again, up to three times."""
    timeout = derived_timeout(0.2)
    assert timeout + TRIP_MARGIN_S <= ZERO_WITHIN_S
    why = []
    for attempt in range(3):
        got = _freeze(hw, tmp / f"try{attempt}", how)
        if not isinstance(got, str):
            break
        why.append(got)
    assert not isinstance(got, str), why
    log, rec, t_kill, zero = got
    assert zero[0]["duty1"] == 0 and zero[0]["duty2"] == 0
    assert zero[0]["servo_deg"] == 90.0
    after = [r for r in read_records(rec) if r["mono"] >= t_kill]
    assert all(r["duty1"] == 0 for r in after if r["mono"] >= zero[0]["mono"])
    text = log.read_text()
    assert "watchdog: tripped" in text
    assert f"timeout {timeout:g} s (derived from dt 0.2 s" in text
    latency = zero[0]["mono"] - t_kill
    if how == "SIGKILL":
        assert "ended without a clean stop" in text
        assert latency < ZERO_WITHIN_S + 2.0       # end-of-file: at once (benchmarked: ms)
    else:
        m = re.search(r"no heartbeat for ([0-9.]+) s \(timeout ([0-9.]+) s; the watchdog woke "
                      r"(-?[0-9.]+) ms after its deadline\): loop frozen", text)
        assert m, text[-2000:]
        silent, late = float(m.group(1)), float(m.group(3)) / 1e3
        assert float(m.group(2)) == timeout and silent >= timeout
        assert latency - max(late, 0.0) <= ZERO_WITHIN_S, (latency, late)


def test_slow_fsync_does_not_trip_the_watchdog(hw, tmp):
    """Every fsync of the flight log takes 2.5 s (an SD card stalled), one every 0.2 s: the loop
    keeps beating the watchdog, and no line is lost. A loop that waited for one fsync would go
    2.5 s without a heartbeat and trip the 2.0 s timeout; the margin is a whole fsync, so a
    loaded machine's scheduling delays cannot fail the test. The production timeout's latency
    is the SIGSTOP test's subject."""
    p, log, rec = _start(hw, tmp, "--json", fsync_delay=2.5, duration="6",
                         config="[watchdog]\ntimeout = 2.0\n[loop]\nfsync_interval = 0.2\n")
    try:
        out, err = p.communicate(timeout=120)
    finally:
        _stop(p)
    assert p.returncode == 0, err[-2000:]
    text = log.read_text()
    assert "watchdog: tripped" not in text and "scheduling: " in text
    d = read_flight_log(log)
    s = d["summary"]
    assert s["log_fsyncs"] >= 2 and s["log_fsync_max_ms"] >= 2500
    assert s["heartbeat_max_gap_ms"] < 2000 <= s["log_fsync_max_ms"]
    # a loaded machine may skip ticks (counted), never lose the lines of the ones it ran
    assert s["log_dropped_lines"] == 0 and len(d["t"]) == s["ticks"]
    assert s["ticks"] + s["skipped_ticks"] == 30


@pytest.mark.parametrize("fsync_delay", [None, 0.3])
def test_sigkill_loses_at_most_one_second_of_log(hw, tmp, fsync_delay):
    """SIGKILL while lines flow: the log holds every tick the loop applied but the last few
    (the documented window: lines still queued for the writer thread), even while an fsync
    blocks (0.3 s per fsync every 0.1 s: the sync thread is nearly always inside one)."""
    p, log, rec = _start(hw, tmp, clock="virtual", fsync_delay=fsync_delay,
                         config=GENEROUS + "[loop]\nfsync_interval = 0.1\n")
    try:
        assert hw.wait_for(lambda: hw.log_rows(log) > 500, timeout=60)
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=10)
    finally:
        _stop(p)
    applied = [r for r in read_records(rec) if r["source"] == "loop"]
    ticks_applied = len(applied) - 1                 # the first record is the initial off()
    rows = hw.log_rows(log)
    assert ticks_applied - rows <= 5                 # 1 s at 5 Hz; in fact at most 1 tick
    d = read_flight_log(log)                          # every line complete and readable
    assert len(d["t"]) == rows and d["summary"] is None


def test_command_port_setpoint_status_stop(hw, tmp):
    p, log, rec = _start(hw, tmp)
    try:
        def port():
            if not log.exists():
                return None
            for line in log.read_text().splitlines():
                if line.startswith("# event") and "command port 127.0.0.1:" in line:
                    return int(line.rsplit(":", 1)[1])
            return None

        n = hw.wait_for(port)
        assert n
        assert send("setpoint 9", n).startswith("error")          # outside the envelope
        assert send("bogus", n).startswith("error unknown command")
        assert send("setpoint 1.25", n) == "ok setpoint 1.25"
        hw.wait_for(lambda: '"h_ref": 1.25' in send("status", n), timeout=30)
        assert '"h_ref": 1.25' in send("status", n)
        assert send("stop", n) == "ok stop"
        assert p.wait(timeout=15) == 4
    finally:
        _stop(p)
    d = read_flight_log(log)
    assert d["summary"]["exit_code"] == 4
    assert 1.25 in set(d["h_ref"].tolist())
    assert read_records(rec)[-1]["duty1"] == 0
