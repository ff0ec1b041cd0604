"""Fault injection: the commands run in this process (`neuroblimp.cli.main`), on small inputs
made once per session, with OS errors mocked, special files made under tmp_path (never in
/dev), and kill -9 points in a forked child.

`nb(...)` returns (rc, stdout, stderr); `one_line(r)` asserts what every failure must be: a
non-zero exit, exactly one line on stderr naming the problem, no traceback. `snapshot(dir)`
is every entry under a folder with its type and bytes: two snapshots are equal when nothing
was written, removed or replaced there (a special file keeps its type and device numbers).
Each test case is one bad input or fault of the corpus (`pytest --collect-only tests/faults`
counts them).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import shutil
import stat
import sys
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
SNN = ROOT / "examples" / "snn.json"
PID = ROOT / "examples" / "pid.json"


def nb(*argv: Any) -> tuple[int, str, str]:
    """`neuroblimp ARGV` in this process: (exit code, stdout, stderr)."""
    from neuroblimp.cli import main

    out, err = io.StringIO(), io.StringIO()
    args = [str(a) for a in argv]
    old_argv = sys.argv
    sys.argv = ["neuroblimp", *args]
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = main(args)
            except SystemExit as exc:         # argparse
                rc = int(exc.code or 0)
    finally:
        sys.argv = old_argv
    return rc, out.getvalue(), err.getvalue()


def one_line(r: tuple[int, str, str], *words: str, code: int = 2) -> str:
    """The failure is one line (exit `code`) containing every one of `words`."""
    rc, _, err = r
    # progress lines (evolve's) may come before; the command's own lines are prefixed
    lines = [ln for ln in err.splitlines() if ln.startswith("neuroblimp:")
             and not ln.startswith("neuroblimp: warning")]
    assert "Traceback" not in err, err
    assert "Warning:" not in err, err                 # no Python warning beside the line
    assert rc == code, (rc, err)
    assert len(lines) == 1, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def snapshot(folder: Path) -> dict[str, Any]:
    """{relative path: (kind, sha256 of a file's bytes | link target | device numbers)}."""
    out: dict[str, Any] = {}
    for dirpath, dirnames, filenames in os.walk(folder):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            rel = str(p.relative_to(folder))
            st = os.lstat(p)
            if stat.S_ISLNK(st.st_mode):
                out[rel] = ("link", os.readlink(p))
            elif stat.S_ISREG(st.st_mode):
                out[rel] = ("file", hashlib.sha256(p.read_bytes()).hexdigest(),
                            stat.S_IMODE(st.st_mode))
            elif stat.S_ISDIR(st.st_mode):
                out[rel] = ("dir",)
            else:
                out[rel] = ("special", stat.S_IFMT(st.st_mode), st.st_rdev)
    return out


class FakeOS:
    """`os` for `nbcore.fileio` with some calls replaced (the rest are the real ones)."""

    def __init__(self, **overrides: Callable[..., Any]) -> None:
        self._overrides = overrides

    def __getattr__(self, name: str) -> Any:
        return self._overrides.get(name) or getattr(os, name)


def os_error(code: int) -> Callable[..., Any]:
    def raiser(*_a: Any, **_k: Any) -> Any:
        raise OSError(code, os.strerror(code))
    return raiser


def write_flight_log(path: Path, n: int = 120) -> Path:
    t = np.arange(1, n + 1) * 0.2
    h = 1.0 + 0.5 * np.sin(t / 5)
    lines = ["# neuroblimp_version: test", "t,h_ref,h_true,altitude,valid,u,servo_deg,duty,"
             "loop_time_s"]
    for k in range(n):
        lines.append(f"{t[k]:.3f},1.5000,{h[k]:.4f},{h[k] + 0.01:.4f},1,0.5000,90.0,0.1500,"
                     "0.200000")
    lines.append('# summary: {"exit_code": 0}')
    path.write_text("\n".join(lines) + "\n")
    return path


def write_identify_log(path: Path, n: int = 130) -> Path:
    from blimp.model import default_plant

    rng = np.random.default_rng(3)
    u = np.repeat(rng.uniform(-2, 2, n // 20 + 1), 20)[:n]
    x = default_plant().simulate(u)
    t = np.arange(n) * 0.2
    rows = "\n".join(f"{t[k]:.1f},{u[k]!r},{1.5 + x[k] + 0.01 * rng.normal()!r}"
                     for k in range(n))
    path.write_text("t,u,h\n" + rows + "\n")
    return path


def write_plant(path: Path, **fields: Any) -> Path:
    from blimp.model import default_plant

    doc = default_plant().to_dict(provenance={})
    doc.pop("provenance", None)
    doc.pop("meta", None)
    doc.update(fields)
    if "structure" in doc and not fields.get("structure"):
        doc.pop("structure")
    path.write_text(json.dumps(doc))
    return path


def make_inputs(d: Path) -> SimpleNamespace:
    shutil.copy(SNN, d / "snn.json")
    shutil.copy(PID, d / "pid.json")
    (d / "errors.csv").write_text("error\n" + "\n".join(f"{0.1 * k:.1f}" for k in range(-5, 6))
                                  + "\n")
    (d / "genome.txt").write_text("1.0\n0.1\n0.5\n")
    write_flight_log(d / "flight.csv")
    (d / "mocap.csv").write_text("time,height\n" + "\n".join(
        f"{0.1 * k:.1f},{1.0 + 0.5 * np.sin(0.1 * k / 5):.4f}" for k in range(300)) + "\n")
    write_identify_log(d / "teleop.csv")
    rc, _, err = nb("radar", "simulate", "--altitudes", "1.0", "--frames", "6", "-o",
                    d / "frames.npz")
    assert rc == 0, err
    return SimpleNamespace(dir=d, snn=d / "snn.json", pid=d / "pid.json",
                           errors=d / "errors.csv", genome=d / "genome.txt",
                           flight=d / "flight.csv", mocap=d / "mocap.csv",
                           teleop=d / "teleop.csv", frames=d / "frames.npz")


def writers(i: SimpleNamespace, out: Path) -> dict[str, tuple[list[Any], list[Path]]]:
    """Every writing command on small inputs: name -> (argv, the outputs it writes)."""
    return {
        "infer": (["infer", i.snn, "--errors", i.errors, "-o", out / "u.csv"], [out / "u.csv"]),
        "ir quantize": (["ir", "quantize", i.snn, "-o", out / "q.json"], [out / "q.json"]),
        "ir from-genome": (["ir", "from-genome", i.genome, "--kind", "pid", "-o",
                            out / "g.json"], [out / "g.json"]),
        "ir upgrade": (["ir", "upgrade", i.pid, "-o", out / "p.json"], [out / "p.json"]),
        "simulate": (["simulate", i.snn, "-o", out / "sim", "--hold", "2"],
                     [out / "sim" / n for n in ("trajectory.csv", "metrics.json",
                                                "simulate.png")]),
        "compile": (["compile", i.snn, "--target", "c", "-o", out / "c"], [out / "c"]),
        "identify": (["identify", i.teleop, "--structure", "paper", "-o", out / "plant.json",
                      "--png", out / "fit.png"], [out / "plant.json", out / "fit.png"]),
        "radar simulate": (["radar", "simulate", "--altitudes", "1.5", "--frames", "4", "-o",
                            out / "f.npz"], [out / "f.npz"]),
        "radar calibrate": (["radar", "calibrate", i.frames, "-o", out / "cal.npz"],
                            [out / "cal.npz"]),
        "radar altitude": (["radar", "altitude", i.frames, "-o", out / "alt.csv"],
                           [out / "alt.csv"]),
        "radar plot": (["radar", "plot", i.frames, "-o", out / "r.png"], [out / "r.png"]),
        "log plot": (["log", "plot", i.flight, "-o", out / "f.png"], [out / "f.png"]),
        "log compare": (["log", "compare", i.flight, i.mocap, "-o", out / "cmp.csv"],
                        [out / "cmp.csv"]),
        "evolve": (["evolve", "--preset", "paper", "--controller", "pid", "--populations", "1",
                    "--population", "6",
                    "--generations", "2", "--engine", "numpy", "--checkpoint-every", "1",
                    "--final-episodes", "1", "-o", out / "run"], [out / "run"]),
    }
