"""OS errors while writing: mocked (always) and on a real small tmpfs (where mount works).

Every writing command: one line naming the output and the errno, exit 2, and nothing left
behind (no partial outputs, no temp files, no folders it created); a run folder with a
checkpoint is kept and the line says how to resume it.
"""

from __future__ import annotations

import errno
import os
import stat
import subprocess
from pathlib import Path

import pytest
from faults.faultkit import FakeOS, nb, one_line, os_error, snapshot, writers

import nbcore.fileio as fileio

ALL = ("infer", "ir quantize", "ir from-genome", "ir upgrade", "simulate", "compile",
       "identify", "radar simulate", "radar calibrate", "radar altitude", "radar plot",
       "log plot", "log compare", "evolve")
#: one write of each: the cheap commands get both errors, the slow ones one each
CASES = [(c, errno.EROFS) for c in ALL] + [
    (c, errno.ENOSPC) for c in ("infer", "ir from-genome", "compile", "radar simulate",
                                "radar altitude", "log compare")]


@pytest.mark.parametrize("cmd,code", CASES, ids=[f"{c}-{errno.errorcode[e]}" for c, e in CASES])
def test_a_failed_write_is_one_line_and_leaves_nothing(tmp_path, inputs, monkeypatch, cmd, code):
    out = tmp_path / "out"
    argv, _ = writers(inputs, out)[cmd]
    if code == errno.EROFS:           # the file system refuses the temp file
        monkeypatch.setattr(fileio, "tempfile", _FakeTempfile(code))
    else:                             # the disk fills up while the data is flushed
        monkeypatch.setattr(fileio, "os", FakeOS(fsync=os_error(code)))
    line = one_line(nb(*argv), errno.errorcode[code], str(out))
    assert "Traceback" not in line
    assert not out.exists(), snapshot(out)           # not even the folders it created


class _FakeTempfile:
    def __init__(self, code: int) -> None:
        self.mkstemp = os_error(code)


def test_disk_full_on_the_last_file_removes_the_first_ones(tmp_path, inputs, monkeypatch):
    """simulate writes trajectory.csv, then metrics.json: a full disk at metrics.json leaves
    neither (and an existing output folder keeps what was there before)."""
    out = tmp_path / "sim"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    real = fileio.os.fsync
    calls = []

    def fsync(fd):
        if not stat.S_ISREG(os.fstat(fd).st_mode):     # the folder's fsync after a rename
            return real(fd)
        calls.append(fd)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fd)

    monkeypatch.setattr(fileio, "os", FakeOS(fsync=fsync))
    line = one_line(nb("simulate", inputs.snn, "--hold", "1", "--no-png", "-o", out),
                    "ENOSPC", "metrics.json")
    assert "removed the partial outputs" in line and "trajectory.csv" in line
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_disk_full_after_a_checkpoint_keeps_the_run_resumable(tmp_path, inputs, monkeypatch):
    """The issue's case: a disk-full evolve left a run folder without run.json. Now the line
    says the folder is resumable, and --resume completes it."""
    out = tmp_path / "run"
    argv, _ = writers(inputs, tmp_path)["evolve"]
    real = fileio.write_text

    def write_text(path, text):
        if Path(path).name == "run.json":
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        real(path, text)

    monkeypatch.setattr(fileio, "write_text", write_text)     # write_json goes through it
    line = one_line(nb(*argv), "ENOSPC", "run.json", "resumable", "--resume")
    assert "removed" not in line and (out / "checkpoint" / "checkpoint.json").exists()
    monkeypatch.undo()
    r = nb("evolve", "--resume", "-o", out)
    assert r[0] == 0, r[2]
    assert (out / "run.json").exists() and (out / "best.json").exists()


def test_a_bug_keeps_its_traceback_but_no_partial_outputs(tmp_path, inputs, monkeypatch):
    out = tmp_path / "sim"

    def broken(*a, **k):
        raise RuntimeError("a bug")
    monkeypatch.setattr("blimp.figures.episode_figure", broken)
    with pytest.raises(RuntimeError):
        nb("simulate", inputs.snn, "--hold", "1", "-o", out)
    assert not out.exists()


# ------------------------------------------------------------------------------- tmpfs


@pytest.fixture
def tmpfs(tmp_path):
    """A 64 KiB tmpfs under tmp_path (root and a mount namespace that allows it)."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()[:80]}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_real_disk_full_and_read_only_on_a_small_tmpfs(tmpfs, inputs):
    out = tmpfs / "sim"                  # a 1500-row trajectory.csv, ~130 KiB: more than 64
    one_line(nb("simulate", inputs.snn, "--hold", "60", "--no-png", "-o", out), "ENOSPC",
             str(out / "trajectory.csv"))
    assert list(tmpfs.iterdir()) == []          # the folder it created is gone too
    subprocess.run(["mount", "-o", "remount,ro", str(tmpfs)], check=True)
    out = tmpfs / "u.csv"
    one_line(nb("infer", inputs.snn, "--errors", inputs.errors, "-o", out), "EROFS", str(out))
    # a long run refuses a folder it cannot write to before it starts (not after hours)
    out = tmpfs / "run"
    one_line(nb("evolve", "--controller", "pid", "--generations", "1000", "-o", out), "EROFS",
             str(out))
