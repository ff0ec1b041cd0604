from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EXE = str(Path(sys.executable).with_name("neuroblimp"))


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([EXE, *args], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    r = run("radar", "simulate", "--altitudes", "1.0", "2.0", "--dwell", "3", "--snr-db", "0",
            "--calibration-out", str(d / "cal.npz"), "-o", str(d / "f.npz"))
    assert r.returncode == 0, r.stderr
    return d


@pytest.mark.parametrize("cmd", ["simulate", "calibrate", "altitude", "plot", "record",
                                 "replay"])
def test_help(cmd):
    r = run("radar", cmd, "--help")
    assert r.returncode == 0 and "usage:" in r.stdout


def test_altitude_csv_and_json(sim):
    r = run("radar", "altitude", str(sim / "f.npz"), "--calibration", str(sim / "cal.npz"),
            "-o", str(sim / "a.csv"), "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["valid"] == summary["frames"] and summary["range_rmse_m"] < 0.05
    lines = [ln for ln in (sim / "a.csv").read_text().splitlines() if not ln.startswith("#")]
    # the first release's columns first, unchanged; quality and reason appended (issue 16)
    assert lines[0] == ("frame,t,range,velocity,snr_db,valid,altitude,"
                        "reason,range_sd,near_db,residual_db,background")
    first = lines[1].split(",")
    assert first[6] == ""                         # no filtered altitude yet: empty cell
    assert first[7] == "ok" and first[11] == "file"
    assert len(lines) == summary["frames"] + 1


def test_altitude_background_choices(sim):
    def csv(*extra):
        r = run("radar", "altitude", str(sim / "f.npz"), "-o", str(sim / "b.csv"), "--force",
                *extra)
        assert r.returncode == 0, r.stderr
        rows = [ln.split(",") for ln in (sim / "b.csv").read_text().splitlines()
                if not ln.startswith("#")][1:]
        return {row[11] for row in rows}, {row[7] for row in rows}

    states, _ = csv()                             # self is the default without a calibration
    assert states <= {"cold", "learning", "frozen"} and "cold" in states
    states, _ = csv("--background", "none")
    assert states == {"none"}
    states, reasons = csv("--background", str(sim / "cal.npz"))
    assert states == {"file"} and reasons == {"ok"}
    r = run("radar", "altitude", str(sim / "f.npz"), "-o", str(sim / "b.csv"), "--force",
            "--background", "none", "--calibration", str(sim / "cal.npz"))
    _one_line_error(r)


def test_plot_writes_png(sim):
    r = run("radar", "plot", str(sim / "f.npz"), "--calibration", str(sim / "cal.npz"),
            "-o", str(sim / "p.png"), "--frame", "3")
    assert r.returncode == 0, r.stderr
    assert (sim / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_record_fake_then_replay(sim):
    r = run("radar", "record", "--fake", "-n", "5", "--period", "0.02",
            "-o", str(sim / "rec.npz"), "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["frames"] == 5
    r = run("radar", "replay", str(sim / "rec.npz"), "--fast", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["frames"] == 5


def test_record_keeps_frames_on_disconnect(sim):
    r = run("radar", "record", "--fake", "-n", "20", "--period", "0.05",
            "--fake-disconnect", "5", "-o", str(sim / "cut.npz"), "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    # frames before the disconnect (a loaded machine may lose one of them on the pty)
    n = s["frames"]
    assert 1 <= n <= 5 and s["requested"] == 20 and s["stopped_early"]
    assert "stopped early" in r.stderr and f"{n} of 20 frames" in r.stderr
    with np.load(sim / "cut.npz") as z:
        assert z["iq"].shape[0] == n


def _one_line_error(r):
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert r.stderr.startswith("neuroblimp: error:")


def test_malformed_recordings_get_one_line(sim, tmp_path):
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    np.savez(tmp_path / "noiq.npz", fs=1.0)
    with np.load(sim / "f.npz") as z:
        d = {k: z[k] for k in z.files}
    d["iq"] = d["iq"][0]
    np.savez(tmp_path / "dims.npz", **d)
    for name in ("junk.npz", "noiq.npz", "dims.npz", "missing.npz"):
        r = run("radar", "altitude", str(tmp_path / name), "-o", str(tmp_path / "o.csv"))
        _one_line_error(r)
    r = run("radar", "altitude", str(sim / "f.npz"), "--calibration", str(tmp_path / "dims.npz"),
            "-o", str(tmp_path / "o.csv"))
    _one_line_error(r)
    r = run("radar", "simulate", "-o", str(tmp_path / "x.npz"))
    _one_line_error(r)


def test_simulate_random_scene_is_drawn_from_the_seed(tmp_path, capsys):
    from neuroblimp.cli import main
    from radar.simulate import random_scene

    outs = []
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        out = tmp_path / f"{name}.npz"
        assert main(["radar", "simulate", "--random-scene", "--seed", str(seed), "--altitudes",
                     "0.6", "--frames", "3", "--json", "-o", str(out)]) == 0
        outs.append((json.loads(capsys.readouterr().out), np.load(out)["iq"]))
    (ja, a), (_, b), (jc, c) = outs
    drawn = random_scene(5)
    assert ja["scene"]["random"] and ja["scene"]["clutter"] == [list(x) for x in drawn.clutter]
    assert ja["scene"]["floor_db"] == drawn.floor_db and jc["scene"] != ja["scene"]
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert main(["radar", "simulate", "--random-scene", "--clutter-db", "-3", "--altitudes",
                 "1", "-o", str(tmp_path / "x.npz")]) == 2
    assert "--random-scene" in capsys.readouterr().err and not (tmp_path / "x.npz").exists()
