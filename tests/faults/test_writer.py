"""The writer (`nbcore.fileio.atomic_open`): symlinks written through, special files refused,
`-` as stdout, modes like open()'s, stale temp files of killed writers removed."""

from __future__ import annotations

import os
import socket
import stat
from pathlib import Path

import pytest
from faults.faultkit import nb, one_line, snapshot

from nbcore.errors import UserError
from nbcore.fileio import write_text


def _special(tmp_path: Path, kind: str) -> Path:
    p = tmp_path / kind
    if kind == "fifo":
        os.mkfifo(p)
    elif kind == "socket":
        s = socket.socket(socket.AF_UNIX)
        s.bind(str(p))
        s.close()
    elif kind == "chardev":
        try:   # /dev/full's numbers, as a node under tmp_path (CI runs as root)
            os.mknod(p, 0o600 | stat.S_IFCHR, os.makedev(1, 7))
        except PermissionError:
            pytest.skip("mknod needs root")
    return p


@pytest.mark.parametrize("kind", ["fifo", "socket", "chardev"])
@pytest.mark.parametrize("cmd", ["infer", "log plot", "ir upgrade", "radar simulate"])
def test_special_files_are_refused_and_kept(tmp_path, inputs, kind, cmd):
    target = _special(tmp_path, kind)
    argv = {"infer": ["infer", inputs.snn, "--errors", inputs.errors],
            "log plot": ["log", "plot", inputs.flight],
            "ir upgrade": ["ir", "upgrade", inputs.pid],
            "radar simulate": ["radar", "simulate", "--altitudes", "1", "--frames", "2"]}[cmd]
    before = snapshot(tmp_path)
    for force in ([], ["--force"]):
        one_line(nb(*argv, "-o", target, *force), str(target), "regular files only")
    assert snapshot(tmp_path) == before


def test_symlink_is_written_through(tmp_path, inputs):
    real = tmp_path / "data" / "u.csv"
    real.parent.mkdir()
    real.write_text("old\n")
    os.chmod(real, 0o640)
    link = tmp_path / "u.csv"
    link.symlink_to(real)
    one_line(nb("infer", inputs.snn, "--errors", inputs.errors, "-o", link), "exists",
             "--force")
    assert nb("infer", inputs.snn, "--errors", inputs.errors, "-o", link, "--force")[0] == 0
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert real.read_text().splitlines()[-1].startswith("10,")
    assert stat.S_IMODE(real.stat().st_mode) == 0o640            # a replaced file keeps its mode
    assert sorted(p.name for p in real.parent.iterdir()) == ["u.csv"]   # no temp file left


def test_dangling_symlink_creates_its_target(tmp_path, inputs):
    link = tmp_path / "g.json"
    link.symlink_to(tmp_path / "made.json")
    assert nb("ir", "from-genome", inputs.genome, "--kind", "pid", "-o", link)[0] == 0
    assert link.is_symlink() and (tmp_path / "made.json").read_text().startswith("{")


def test_symlink_to_the_input_is_refused_even_with_force(tmp_path, inputs):
    link = tmp_path / "same.csv"
    link.symlink_to(inputs.errors)
    before = inputs.errors.read_bytes()
    one_line(nb("infer", inputs.snn, "--errors", inputs.errors, "-o", link, "--force"),
             "is an input of this command")
    assert inputs.errors.read_bytes() == before


@pytest.mark.parametrize("umask,mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_new_files_get_0666_minus_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        write_text(tmp_path / "f.txt", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "f.txt").stat().st_mode) == mode


def test_folder_and_path_under_a_file_are_refused(tmp_path, inputs):
    (tmp_path / "plain").write_text("x")
    one_line(nb("infer", inputs.snn, "--errors", inputs.errors, "-o", tmp_path),
             "is a folder")
    one_line(nb("infer", inputs.snn, "--errors", inputs.errors, "-o", tmp_path / "plain" / "u.csv"),
             "plain is not a folder")
    one_line(nb("simulate", inputs.snn, "--hold", "1", "-o", tmp_path / "plain"),
             "not a folder")
    one_line(nb("simulate", inputs.snn, "--hold", "1", "-o", tmp_path / "plain" / "sim"),
             "not a folder")
    assert (tmp_path / "plain").read_text() == "x"


def test_dash_is_stdout_for_single_stream_outputs(tmp_path, inputs, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, out, err = nb("infer", inputs.snn, "--errors", inputs.errors, "-o", "-")
    assert rc == 0 and out.splitlines()[-1].startswith("10,") and err == ""
    rc, out, _ = nb("ir", "from-genome", inputs.genome, "--kind", "pid", "-o", "-")
    assert rc == 0 and '"format": "snnir"' in out
    one_line(nb("infer", inputs.snn, "--errors", inputs.errors, "-o", "-", "--json"), "stdout")
    one_line(nb("log", "plot", inputs.flight, "-o", "-"), "stdout")
    one_line(nb("simulate", inputs.snn, "--hold", "1", "-o", "-"), "stdout")
    one_line(nb("radar", "simulate", "--altitudes", "1", "--frames", "2", "-o", "-"), "stdout")
    assert list(tmp_path.iterdir()) == []                      # no file named '-'


def test_a_killed_writers_temp_file_is_removed_by_the_next_write(tmp_path):
    stale = tmp_path / f".f.txt.{2**22 + 12345}.abc.tmp"   # beyond pid_max: no such process
    stale.write_text("half")
    mine = tmp_path / f".f.txt.{os.getpid()}.xyz.tmp"      # a live writer's: kept
    mine.write_text("busy")
    write_text(tmp_path / "f.txt", "whole")
    assert not stale.exists() and mine.exists()


def test_the_library_writer_refuses_special_files_too(tmp_path):
    fifo = _special(tmp_path, "fifo")
    with pytest.raises(UserError, match="FIFO"):
        write_text(fifo, "x")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
