"""`fly --backend`: auto's platform order, the fallbacks and their notes, and the C kernel
flying the same log as the reference."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT

from backends.c import runtime
from hardware import controller as hc
from hardware.flightlog import read_flight_log
from nbcore.errors import UserError
from neuroblimp.cli import main

SNN = str(ROOT / "examples" / "snn.json")


@pytest.fixture
def net():
    import snnir

    return snnir.load(SNN)


def _no_c(monkeypatch) -> None:
    def fail(*_a, **_k):
        raise UserError(f"no C compiler (cc or gcc) on PATH; install one: {runtime.INSTALL_CC}")
    monkeypatch.setattr(runtime, "compile", fail)


def _no_cpu(monkeypatch) -> None:
    import backends.cpu as cpu

    monkeypatch.setattr(cpu, "AVAILABLE", False)


@pytest.mark.parametrize("arm", [True, False])
def test_auto_order_and_notes(net, monkeypatch, arm) -> None:
    monkeypatch.setattr(hc, "is_arm", lambda: arm)
    assert hc.platform_order() == (("c", "cpu", "reference") if arm else ("cpu", "c", "reference"))
    _no_cpu(monkeypatch)
    ctl, used, note = hc.make_controller(net, "auto")
    assert used == "c" and ctl.backend == "c"
    assert (note is None) if arm else note.startswith("cpu backend unavailable")
    if arm:   # the advice a Pi can follow: no `make native`
        _no_c(monkeypatch)
        _, used, note = hc.make_controller(net, "auto")
        assert used == "reference"
        assert "sudo apt install gcc libc6-dev" in note and "make native" not in note
        assert note.index("c backend") < note.index("cpu backend")
        assert note.endswith("using the numpy reference")


def test_explicit_backends_fall_back_to_the_reference_only(net, monkeypatch) -> None:
    _no_c(monkeypatch)
    ctl, used, note = hc.make_controller(net, "c")
    assert used == "reference" and note.startswith("c backend unavailable")
    _no_cpu(monkeypatch)
    _, used, note = hc.make_controller(net, "cpu")
    assert used == "reference" and "cpu backend unavailable" in note and "c backend" not in note
    _, used, note = hc.make_controller(net, "reference")
    assert used == "reference" and note is None
    with pytest.raises(UserError, match="unknown backend"):
        hc.make_controller(net, "gpu")


@pytest.mark.skipif(runtime.find_cc() is None, reason="no C compiler")
def test_fly_sim_c_and_reference_write_the_same_log(tmp_path) -> None:
    logs = {}
    for b in ("c", "reference"):
        log = tmp_path / f"{b}.csv"
        rc = main(["fly", "--sim", "--controller", SNN, "--log", str(log), "--no-watchdog",
                   "--port", "-1", "--duration", "20", "--backend", b])
        assert rc == 0
        d = read_flight_log(log)
        assert d["summary"]["backend"] == b and d["summary"]["deadline_misses"] == 0
        assert d["summary"]["counters"]["steps"] > 50
        logs[b] = d
        rows = [ln for ln in log.read_text().splitlines() if not ln.startswith("#")]
        logs[b]["rows"] = rows
    assert logs["c"]["rows"] == logs["reference"]["rows"]
    assert logs["c"]["summary"]["counters"] == logs["reference"]["summary"]["counters"]
    assert np.array_equal(logs["c"]["u"], logs["reference"]["u"])
