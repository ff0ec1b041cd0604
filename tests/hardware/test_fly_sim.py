"""`fly --sim`: the loop against the simulated blimp and radar; each safety behaviour injected."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hardware.flightlog import COLUMNS, read_flight_log
from neuroblimp.cli import main

ROOT = Path(__file__).resolve().parents[2]
SNN = str(ROOT / "examples" / "snn.json")
ANN = str(ROOT / "examples" / "ann.json")


def fly(tmp, *extra, name="f.csv", config=None):
    log = tmp / name
    args = ["fly", "--sim", "--controller", SNN, "--log", str(log), "--no-watchdog",
            "--port", "-1", *extra]
    if config is not None:
        cfg = tmp / "blimp.toml"
        cfg.write_text(config)
        args += ["--config", str(cfg)]
    rc = main(args)
    return rc, read_flight_log(log), log


def test_sim_flight_log_and_tracking(tmp):
    rc, d, log = fly(tmp, "--duration", "120", "--waypoints", "2,1.5", "--hold", "60")
    assert rc == 0
    header = [ln for ln in log.read_text().splitlines() if not ln.startswith("#")][0]
    assert header == ",".join(COLUMNS)
    assert "# neuroblimp_version:" in log.read_text()
    assert len(d["t"]) == 600
    assert np.allclose(np.diff(d["t"]), 0.2)
    assert np.all(np.isfinite(d["h_true"]))
    assert d["summary"]["exit_code"] == 0 and d["summary"]["deadline_misses"] == 0
    ok = d["valid"] > 0
    assert ok.mean() > 0.95
    # the radar pipeline tracks the true altitude
    assert np.sqrt(np.mean((d["altitude"][ok] - d["h_true"][ok]) ** 2)) < 0.3
    # and the controller follows the set-point in the second half of each hold
    late = (d["t"] % 60 > 30)
    assert np.sqrt(np.mean((d["h_ref"][late] - d["h_true"][late]) ** 2)) < 0.8
    # the actuator mapping: servo at 0 for thrust up, 180 for down, duty 0 in the dead zone
    up, down = d["servo_deg"] == 0.0, d["servo_deg"] == 180.0
    assert np.all(up | down)
    assert np.all(d["duty"][np.abs(d["u"]) < 0.297] == 0.0)
    assert d["events"][-1][1].startswith("exit 0")
    # the summary's tracking figures are blimp.metrics' over the log (true altitude in --sim)
    from blimp import metrics

    s = d["summary"]
    assert s["rmsae_m"] == pytest.approx(metrics.rmsae(d["h_ref"], d["h_true"]), abs=1e-3)
    assert s["time_in_band"] == pytest.approx(metrics.time_in_band(d["h_ref"], d["h_true"]),
                                              abs=0.01)
    assert s["tracking_altitude"] == "true altitude (simulation)" and s["band_m"] == 0.2
    # the garbage collector ran between ticks only, and is back to normal
    import gc

    assert gc.isenabled() and gc.get_freeze_count() == 0 and s["gc_max_ms"] >= 0


def test_reference_and_cpu_backends_agree(tmp, monkeypatch):
    import backends.cpu as cpu

    rc1, a, _ = fly(tmp, "--duration", "20", "--backend", "reference", name="ref.csv")
    assert rc1 == 0 and a["summary"]["backend"] == "reference"
    monkeypatch.setattr(cpu, "AVAILABLE", False)
    rc2, b, _ = fly(tmp, "--duration", "20", "--backend", "cpu", name="fallback.csv")
    assert rc2 == 0 and b["summary"]["backend"] == "reference"
    assert any("cpu backend unavailable" in text for _, text in b["events"])
    assert np.array_equal(a["u"], b["u"])
    monkeypatch.undo()
    if not cpu.AVAILABLE:
        pytest.skip("the CPU extension is not built")
    rc3, c, _ = fly(tmp, "--duration", "20", "--backend", "cpu", name="cpu.csv")
    assert rc3 == 0 and c["summary"]["backend"] == "cpu"
    assert np.allclose(a["u"], c["u"], atol=1e-9)


def _window(d, a, b):
    return (d["t"] >= a) & (d["t"] < b)


@pytest.mark.parametrize("kind", ["drop", "noise"])
def test_stale_radar_zero_then_descent_then_resume(tmp, kind):
    rc, d, _ = fly(tmp, "--duration", "40", "--waypoints", "1.5", "--hold", "40",
                   "--sim-faults", f"{kind}:10-16")
    assert rc == 0
    ev = [(t, text) for t, text in d["events"] if "mode" in text]
    t_zero = next(t for t, text in ev if "fly -> zero" in text)
    t_desc = next(t for t, text in ev if "zero -> descent" in text)
    t_back = next(t for t, text in ev if "descent -> fly" in text and t > t_desc)
    # stale after 0.5 s (plus at most one tick and one frame)
    assert 10.5 <= t_zero <= 10.5 + 0.2 + 0.15 + 1e-6
    assert t_desc == pytest.approx(t_zero + 1.0, abs=0.21)
    zero = _window(d, t_zero, t_desc)
    assert np.all(d["duty"][zero] == 0.0) and np.all(d["u"][zero] == 0.0)
    assert np.all(d["valid"][zero] == 0)
    desc = _window(d, t_desc, t_back)
    assert np.all(d["u"][desc] == -0.35)
    assert np.all(d["servo_deg"][desc] == 180.0) and np.all(d["duty"][desc] > 0)
    # resumes only after a run of 3 valid readings, after the fault ended
    assert 16.0 < t_back < 19.0
    before = _window(d, t_back - 0.41, t_back + 0.01)
    assert np.all(d["valid"][before] == 1)
    assert d["summary"]["safety_faults"] >= 1


def test_long_outage_turns_motors_off(tmp):
    # frames keep coming (no floor in them): the motors go off and the loop waits
    cfg = "[safety]\ndescent_s = 3.0\n"
    rc, d, _ = fly(tmp, "--duration", "30", "--waypoints", "1.5", "--hold", "30",
                   "--sim-faults", "noise:8-25", config=cfg)
    assert rc == 0
    t_off = next(t for t, text in d["events"] if "descent -> off" in text)
    off = _window(d, t_off, 25.0)
    assert off.sum() > 10 and np.all(d["duty"][off] == 0.0)


@pytest.mark.parametrize("kind", ["drop", "unplug", "raise"])
def test_lost_or_hung_radar_exits_radar_lost_after_the_descent(tmp, kind):
    # hung (no frame at all), unplugged (the source ends) or a read that raises: the safe
    # descent runs, then the flight ends with the documented "radar lost" code, never 0
    from hardware.loop import EXIT_RADAR_LOST

    cfg = "[safety]\ndescent_s = 3.0\n"
    rc, d, _ = fly(tmp, "--duration", "40", "--waypoints", "1.5", "--hold", "40",
                   "--sim-faults", f"{kind}:8-40", config=cfg, name=f"{kind}.csv")
    assert rc == EXIT_RADAR_LOST and d["summary"]["exit_code"] == EXIT_RADAR_LOST
    ev = [(t, text) for t, text in d["events"] if "mode" in text]
    t_desc = next(t for t, text in ev if "zero -> descent" in text)
    t_off = next(t for t, text in ev if "descent -> off" in text)
    assert t_off == pytest.approx(t_desc + 3.0, abs=0.21)
    assert np.all(d["u"][_window(d, t_desc, t_off)] == -0.35)
    assert d["t"][-1] == pytest.approx(t_off, abs=0.45) and d["duty"][-1] == 0.0
    assert any("radar lost" in text for _, text in d["events"])


def test_spikes_are_filtered_not_faults(tmp):
    rc, d, _ = fly(tmp, "--duration", "30", "--waypoints", "1.5", "--hold", "30",
                   "--sim-faults", "spike:10-10.2,spike:20-20.2")
    assert rc == 0
    assert d["summary"]["safety_faults"] == 0
    ok = d["valid"] > 0
    # a spike (a valid reading 0.3..3.9 m off) never reaches the estimate; the filter lags
    assert np.max(np.abs(d["altitude"][ok] - d["h_true"][ok])) < 0.8


def test_envelope_bounded_command_back(tmp):
    cfg = "[safety]\nenvelope = [0.0, 2.2]\nenvelope_u = 0.6\n"
    rc, d, _ = fly(tmp, "--duration", "60", "--waypoints", "1.8", "--hold", "60",
                   "--sim-h0", "2.8", config=cfg)
    assert rc == 0
    t_env = next(t for t, text in d["events"] if "-> envelope" in text)
    above = (d["valid"] > 0) & (d["altitude"] > 2.2) & (d["t"] >= t_env - 1e-9)
    assert above.sum() >= 3
    assert np.all(d["u"][above] == -0.6)
    assert np.all(d["servo_deg"][above] == 180.0)
    assert any("-> envelope" in text for _, text in d["events"])
    assert any("envelope -> fly" in text for _, text in d["events"])
    assert d["h_true"][-1] < 2.2


def test_bad_inputs_are_one_line_errors(tmp, capsys):
    rc = main(["fly", "--sim", "--controller", SNN, "--log", str(tmp / "x.csv"),
               "--waypoints", "5"])
    assert rc == 2 and "envelope" in capsys.readouterr().err
    (tmp / "bad.toml").write_text("[pins]\nservo = 'x'\n")
    rc = main(["fly", "--sim", "--controller", SNN, "--log", str(tmp / "y.csv"), "--config",
               str(tmp / "bad.toml")])
    err = capsys.readouterr().err
    assert rc == 2 and "pins.servo" in err and len(err.strip().splitlines()) == 1
    (tmp / "exists.csv").write_text("x\n")
    rc = main(["fly", "--sim", "--controller", ANN, "--log", str(tmp / "exists.csv")])
    assert rc == 2 and "append-only" in capsys.readouterr().err


@pytest.mark.parametrize("h0", [0.5, 1.0])
def test_self_background_takeoff_without_calibration(tmp, h0):
    # the default: a random scene of --seed and no calibration (the self background learns
    # in flight); the loop waits (motors off) for valid readings, and warming up never
    # reads as a lost radar
    rc, d, _ = fly(tmp, "--duration", "20", "--waypoints", "1.5", "--hold", "20",
                   "--sim-h0", str(h0), "--seed", "3", name=f"take{h0}.csv")
    assert rc == 0 and d["summary"]["exit_code"] == 0
    ev = [text for _, text in d["events"] if "mode" in text]
    assert ev and ev[0].startswith("mode wait -> fly")
    assert not any("-> zero" in text for text in ev)
    assert not any("radar lost" in text for _, text in d["events"])
    states = set(d["radar_background"].tolist())
    assert "cold" in states and states & {"learning", "frozen"}
    reasons = set(d["radar_reason"].tolist())
    assert "ok" in reasons and reasons <= {"ok", "warming_up", "uncertain", "mismatch",
                                           "no_detection", "outside_gate", "none"}
