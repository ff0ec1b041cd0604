"""The pure-Python wheel of `make wheels` (scripts/pure_wheel.py): what it holds, and the
on-board path flying from it once installed, importing nothing beyond numpy, pyserial,
gpiozero and the standard library."""

from __future__ import annotations

import base64
import hashlib
import importlib.util
import json
import os
import subprocess
import sys
import zipfile

import pytest
from conftest import ROOT

from backends.c import runtime

spec = importlib.util.spec_from_file_location("pure_wheel", ROOT / "scripts" / "pure_wheel.py")
pure_wheel = importlib.util.module_from_spec(spec)
spec.loader.exec_module(pure_wheel)

#: What the on-board path may import besides the standard library and the project: the three
#: dependencies and theirs (numpy's Cython runtime; gpiozero's colorzero, and the
#: importlib_metadata backport it prefers where some other package installed it).
ALLOWED = {"numpy", "cython_runtime", "serial", "gpiozero", "colorzero", "importlib_metadata",
           "tomli"}
PROJECT = {"nbcore", "snnir", "radar", "blimp", "backends", "hardware", "neuroblimp", "evolve"}


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    return pure_wheel.build(tmp_path_factory.mktemp("dist"))


def test_pure_wheel_contents(wheel) -> None:
    assert wheel.name == "neuroblimp-0.1.0-py3-none-any.whl"
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        info = "neuroblimp-0.1.0.dist-info"
        wheel_meta = zf.read(f"{info}/WHEEL").decode()
        meta = zf.read(f"{info}/METADATA").decode()
        record = zf.read(f"{info}/RECORD").decode().splitlines()
        assert "Root-Is-Purelib: true" in wheel_meta and "Tag: py3-none-any" in wheel_meta
        for line in record:                              # every file, its hash and size
            name, digest, size = line.rsplit(",", 2)
            if name.endswith("RECORD"):
                continue
            data = zf.read(name)
            want = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=")
            assert digest == "sha256=" + want.decode() and int(size) == len(data)
        assert len(record) == len(names)
        assert zf.read(f"{info}/entry_points.txt").decode().strip().endswith(
            "neuroblimp = neuroblimp.cli:main")
    assert not [n for n in names if n.endswith((".so", ".rs", ".pyc")) or "Cargo" in n]
    for module in ("hardware/fly.py", "hardware/watchdog.py", "backends/c/runtime.py",
                   "backends/cpu/__init__.py", "radar/pipeline.py", "snnir/tanh_lut16.txt",
                   "neuroblimp/cli.py", "nbcore/fileio.py", "blimp/actuator.py"):
        assert module in names
    for data in ("blimp.toml", "pi-sim.toml", "neuroblimp-fly.service"):
        assert f"neuroblimp-0.1.0.data/data/share/neuroblimp/{data}" in names
    for dep in ("numpy>=1.21,<2", "pyserial==3.5", "gpiozero==2.0.1.post3"):
        assert f"Requires-Dist: {dep}\n" in meta
    assert 'extra == "sim"' in meta and "Rust" not in meta.split("\n\n")[0]
    assert pure_wheel.build(wheel.parent).read_bytes() == wheel.read_bytes()   # reproducible


def test_pi_sim_config_is_the_default_but_the_watchdog_timeout() -> None:
    from dataclasses import replace

    from hardware.config import load_config

    default, sim = load_config(ROOT / "examples" / "blimp.toml"), load_config(
        ROOT / "examples" / "pi-sim.toml")
    assert sim.watchdog.timeout == 10.0 and sim.watchdog.enabled
    assert replace(sim, watchdog=default.watchdog, source=default.source) == default


@pytest.mark.skipif(runtime.find_cc() is None, reason="no C compiler")
def test_installed_wheel_flies_sim_with_the_c_kernel(wheel, tmp_path) -> None:
    target = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                        "--no-index", "--target", str(target), str(wheel)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    code = (
        "import json, sys\n"
        "from neuroblimp.cli import main\n"
        f"rc = main(['fly', '--sim', '--controller', {str(ROOT / 'examples' / 'snn.json')!r},"
        f" '--log', {str(tmp_path / 'f.csv')!r}, '--port', '-1', '--duration', '4',"
        " '--backend', 'c', '--json'])\n"
        "import hardware\n"
        "mods = sorted({m.split('.')[0] for m in sys.modules} - set(sys.stdlib_module_names))\n"
        "print(json.dumps({'rc': rc, 'file': hardware.__file__, 'modules': mods}))\n")
    env = {**os.environ, "PYTHONPATH": str(target)}
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    summary = json.loads("\n".join(r.stdout.strip().splitlines()[:-1]))
    assert out["rc"] == 0 and summary["backend"] == "c" and summary["exit_code"] == 0
    assert out["file"].startswith(str(target))              # the wheel's copy, not the repo
    extra = {m for m in out["modules"] if not m.startswith("_")} - ALLOWED - PROJECT
    assert not extra, extra
    assert "watchdog pid" in (tmp_path / "f.csv").read_text()
