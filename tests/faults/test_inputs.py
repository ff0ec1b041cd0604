"""Bad inputs: duplicate columns and keys, numbers beyond float64, unstable plants, loops that
diverge, sizes beyond memory, values fixed point cannot hold, ports and devices that do not
exist. Each is one line naming the file and field (or the flag), exit 2 (a diverged flight:
its exit code), and no output folder left half-written."""

from __future__ import annotations

import json

import pytest
from faults.faultkit import nb, one_line, snapshot, write_plant

HUGE = "9" * 5000


def _net_with(inputs, tmp_path, edit) -> str:
    doc = json.loads(inputs.snn.read_text())
    text = edit(doc, json.dumps(doc))
    p = tmp_path / "net.json"
    p.write_text(text)
    return str(p)


# ------------------------------------------------------------------ duplicates, overflow


@pytest.mark.parametrize("text,words", [
    ("error,error\n0.1,0.2\n", ["duplicate column 'error'", ":1"]),
    ("error\n1e400\n", ["does not fit float64", ":2", "'error'"]),
])
def test_bad_error_csv(tmp_path, inputs, text, words):
    p = tmp_path / "e.csv"
    p.write_text(text)
    one_line(nb("infer", inputs.snn, "--errors", p, "-o", tmp_path / "u.csv"), str(p), *words)
    assert not (tmp_path / "u.csv").exists()


def test_duplicate_column_in_an_identify_log(tmp_path, inputs):
    lines = inputs.teleop.read_text().splitlines()
    p = tmp_path / "log.csv"
    p.write_text("\n".join([lines[0] + ",h"] + [ln + ",1.0" for ln in lines[1:]]) + "\n")
    one_line(nb("identify", p, "-o", tmp_path / "plant.json"), "duplicate column 'h'", str(p))


@pytest.mark.parametrize("edit,words", [
    (lambda d, t: t.replace('"kind": "snn"', '"kind": "snn", "kind": "snn"'),
     ["duplicate key 'kind'", "$"]),
    (lambda d, t: t.replace('"u_max": 3.3', '"u_max": 3.3, "u_max": 1.0'),
     ["duplicate key 'u_max'", "$.nodes[3]"]),
    (lambda d, t: t.replace('"u_max": 3.3', f'"u_max": {HUGE}'),
     ["5000-digit number", "$.nodes[3].u_max"]),
    (lambda d, t: t.replace('"u_max": 3.3', f'"u_max": {HUGE}.5'),
     ["does not fit float64", "$.nodes[3].u_max"]),
    (lambda d, t: t.replace('"u_max": 3.3', '"u_max": 1e400'),
     ["does not fit float64", "$.nodes[3].u_max"]),
])
@pytest.mark.parametrize("cmd", ["ir validate", "simulate"])
def test_bad_network_files(tmp_path, inputs, edit, words, cmd):
    net = _net_with(inputs, tmp_path, edit)
    argv = ["ir", "validate", net] if cmd == "ir validate" else \
        ["simulate", net, "--hold", "1", "-o", tmp_path / "sim"]
    one_line(nb(*argv), net, *words)
    assert not (tmp_path / "sim").exists()


@pytest.mark.parametrize("text,words", [
    (f"1.0\n{HUGE}\n0.5\n", [":2", "does not fit float64"]),
    (f"[1.0, {HUGE}, 0.5]", ["5000-digit", "$[1]"]),
    ("[1.0, 1e999, 0.5]", ["does not fit float64", "$[1]"]),
    ("1.0\ninf\n0.5\n", [":2", "not finite"]),
])
def test_bad_genome_files(tmp_path, text, words):
    g = tmp_path / "g.txt"
    g.write_text(text)
    one_line(nb("ir", "from-genome", g, "--kind", "pid", "-o", tmp_path / "n.json"), str(g),
             *words)
    assert not (tmp_path / "n.json").exists()


@pytest.mark.parametrize("fields,words", [
    ({"d1": -2.1, "d2": 1.1}, ["unstable", "pole z = 1.1", "outside the unit circle"]),
    ({"d1": 0.5, "d2": 1.2}, ["unstable", "|z| = 1.0954"]),
    ({"n1": "a 401-digit integer"}, ["does not fit float64", "$.n1"]),
])
@pytest.mark.parametrize("cmd", ["simulate", "evolve", "fly --sim", "compile --plant"])
def test_bad_plants_are_refused_before_anything_is_written(tmp_path, inputs, fields, words,
                                                          cmd):
    plant = write_plant(tmp_path / "plant.json", **fields)
    if "n1" in fields:
        plant.write_text(plant.read_text().replace('"a 401-digit integer"', "1" + "0" * 400))
    out = tmp_path / "out"
    argv = {"simulate": ["simulate", inputs.snn, "--hold", "1", "-o", out],
            "evolve": ["evolve", "--controller", "pid", "--generations", "1", "-o", out],
            "fly --sim": ["fly", "--sim", "--controller", inputs.snn, "--log", out / "f.csv",
                          "--port", "-1", "--no-watchdog", "--hold", "1"],
            "compile --plant": ["compile", inputs.snn, "--target", "lava", "-o", out]}[cmd]
    one_line(nb(*argv, "--plant", plant), str(plant), *words)
    assert not out.exists()


def test_duplicate_key_in_plant_json(tmp_path, inputs):
    plant = write_plant(tmp_path / "plant.json")
    plant.write_text(plant.read_text().replace('"dt": 0.2', '"dt": 0.2, "dt": 0.1'))
    one_line(nb("simulate", inputs.snn, "--plant", plant, "-o", tmp_path / "s"),
             "duplicate key 'dt'", str(plant))


def test_the_papers_double_integrator_is_accepted(tmp_path, inputs):
    plant = write_plant(tmp_path / "di.json", d1=-2.0, d2=1.0, n1=0.0035, n2=0.0035,
                        structure="double_integrator")
    r = nb("simulate", inputs.snn, "--plant", plant, "--hold", "2", "--no-png",
           "-o", tmp_path / "s")
    assert r[0] == 0, r[2]


# ------------------------------------------------------------------ loops that diverge


@pytest.fixture
def runaway(tmp_path):
    """Marginally stable (accepted) but with a gain that leaves float64 in a few steps."""
    return write_plant(tmp_path / "runaway.json", d1=-2.0, d2=1.0, n1=1e300, n2=0.0,
                       structure="double_integrator")


def test_simulate_stops_a_diverging_loop(tmp_path, inputs, runaway):
    out = tmp_path / "sim"
    one_line(nb("simulate", inputs.snn, "--plant", runaway, "--hold", "2", "-o", out),
             "diverged at t =", "SPEC section 5", "RMSAE +inf")
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["diverged"] is True and metrics["rmsae"] is None
    assert len((out / "trajectory.csv").read_text().splitlines()) > 5   # kept to inspect


def test_fly_sim_stops_a_diverging_flight(tmp_path, inputs, runaway):
    log = tmp_path / "f.csv"
    r = nb("fly", "--sim", "--controller", inputs.snn, "--plant", runaway, "--log", log,
           "--port", "-1", "--no-watchdog", "--hold", "20")
    line = one_line(r, "diverged", "exit 7", code=7)
    assert "1e+23" not in line
    assert "# summary:" in log.read_text()                   # the log is closed properly


def test_evolve_whose_best_diverged_says_so(tmp_path, runaway):
    out = tmp_path / "run"
    r = nb("evolve", "--preset", "paper", "--controller", "pid", "--populations", "1",
           "--population", "4",
           "--generations", "1", "--engine", "numpy", "--final-episodes", "1",
           "--checkpoint-every", "0", "--plant", runaway, "-o", out)
    one_line(r, "no controller found", "+inf", "no best.json")
    assert not (out / "best.json").exists()
    assert json.loads((out / "run.json").read_text())["result"]["diverged"] is True


# ------------------------------------------------------------------ sizes, ranges, devices


@pytest.mark.parametrize("argv,flag", [
    (["simulate", "{snn}", "--hold", "1e9"], "--hold"),
    (["simulate", "{snn}", "--hold", "1", "--delay", "1e9"], "--delay"),
    (["simulate", "{snn}", "--training", "--setpoint-hold", "1e12"], "--setpoint-hold"),
    (["simulate", "{snn}", "--hold", "inf"], "--hold"),
    (["simulate", "{snn}", "--hold", "1e300"], "--hold"),
    (["radar", "simulate", "--altitudes", "1", "--frames", "10000000"], "--frames"),
    (["radar", "simulate", "--altitudes", "1", "2", "--dwell", "1e12"], "--dwell"),
    (["radar", "record", "--fake", "-n", "1000000000"], "--frames"),
    (["demo", "--quick", "--hold", "1e12"], "--hold"),
])
def test_sizes_beyond_memory_are_refused_before_allocation(tmp_path, inputs, argv, flag):
    argv = [a.format(snn=inputs.snn) for a in argv]
    out_flag = "--out" if argv[0] == "demo" else "-o"
    out = tmp_path / "out"
    one_line(nb(*argv, out_flag, out), flag)
    assert not out.exists()


@pytest.mark.parametrize("argv,words", [
    (["radar", "simulate", "--altitudes", "1", "1e400", "--frames", "2"], "--altitudes inf"),
    (["simulate", "{snn}", "--hold", "nan"], "--hold nan"),
])
def test_number_arguments_beyond_float64_are_refused(tmp_path, inputs, argv, words):
    argv = [a.format(snn=inputs.snn) for a in argv]
    out = tmp_path / "out"
    one_line(nb(*argv, "-o", out), words, "not a finite number")
    assert not out.exists()


def test_quantize_refuses_what_fixed_point_cannot_hold(tmp_path, inputs):
    big = _net_with(inputs, tmp_path, lambda d, t: t.replace('"u_max": 3.3', '"u_max": 1e300'))
    one_line(nb("ir", "quantize", big, "-o", tmp_path / "q.json"), big, "$.nodes[3].u_max",
             "cannot be represented")
    doc = json.loads(inputs.snn.read_text())
    doc["nodes"][3]["weights"][0] = 1e9
    heavy = tmp_path / "heavy.json"
    heavy.write_text(json.dumps(doc))
    one_line(nb("ir", "quantize", heavy, "-o", tmp_path / "q.json"), "$.nodes[3].weights[0]",
             "16-bit")
    assert not (tmp_path / "q.json").exists()


@pytest.mark.parametrize("port", ["99999", "-5"])
def test_fly_port_out_of_range(tmp_path, inputs, port):
    one_line(nb("fly", "--sim", "--controller", inputs.snn, "--log", tmp_path / "f.csv",
                "--port", port), "--port", port)
    assert snapshot(tmp_path) == {}


class _FakeTorch:
    """torch as `train --device` sees it, on a machine with `n` CUDA devices (torch itself
    takes seconds to import; its device parsing is what is faked)."""

    def __init__(self, n: int) -> None:
        import types

        self.cuda = types.SimpleNamespace(is_available=lambda: n > 0, device_count=lambda: n)

    @staticmethod
    def device(name: str):
        import types

        kind, _, index = name.partition(":")
        if kind not in ("cpu", "cuda", "mps", "meta"):
            raise RuntimeError(f"Expected one of cpu, cuda, ... device type at start of device "
                               f"string: {name}")
        return types.SimpleNamespace(type=kind, index=int(index) if index else None)


@pytest.mark.parametrize("n,device,words", [
    (0, "cuda:7", ["no CUDA device here"]), (2, "cuda:7", ["no such device", "cuda:0..cuda:1"]),
    (0, "tpu", ["not a torch device"]), (0, "mps", ["only cpu and cuda"])])
def test_train_on_a_device_that_does_not_exist(tmp_path, monkeypatch, n, device, words):
    import nbcore.errors

    monkeypatch.setattr(nbcore.errors, "require", lambda module, extra: _FakeTorch(n))
    one_line(nb("train", "--device", device, "--epochs", "1", "-o", tmp_path / "run"),
             f"--device {device}", *words)
    assert not (tmp_path / "run").exists()
