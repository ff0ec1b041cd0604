"""kill -9 at seeded points of the writes (at most 5 per command): each output is the old file
or a whole new one, never half of one; inputs and special files are untouched; the next run's
writer removes the killed writer's temp files.

The command runs in a forked child of this process, whose writer SIGKILLs it at the n-th file
either before the rename (the new file complete in its temp file) or just after it (the next
files not written yet). `evolve` and `fly --sim` are killed at random moments by
tests/evolve/test_checkpoint.py and tests/hardware/test_processes.py.
"""

from __future__ import annotations

import json
import os
import random
import signal
from pathlib import Path

import numpy as np
import pytest
from faults.faultkit import FakeOS, nb, snapshot, writers

import nbcore.fileio as fileio

#: command -> kill points drawn (<= 5)
POINTS = {"infer": 2, "ir from-genome": 2, "simulate": 4, "compile": 3, "radar simulate": 2,
          "radar altitude": 2, "log plot": 1, "log compare": 2}


def _count_writes(argv: list) -> int:
    n = [0]

    def replace(a, b):
        n[0] += 1
        os.replace(a, b)
    old = fileio.os
    fileio.os = FakeOS(replace=replace)
    try:
        r = nb(*argv)
    finally:
        fileio.os = old
    assert r[0] == 0, r[2]
    return n[0]


def _run_killed(argv: list, n: int, after: bool, log: Path) -> int:
    pid = os.fork()
    if pid == 0:                                    # the child: dies at the n-th rename
        try:
            fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(fd, 1)
            os.dup2(fd, 2)
            seen = [0]

            def replace(a, b):
                seen[0] += 1
                if seen[0] == n and not after:
                    os.kill(os.getpid(), signal.SIGKILL)
                os.replace(a, b)
                if seen[0] == n and after:
                    os.kill(os.getpid(), signal.SIGKILL)
            fileio.os = FakeOS(replace=replace)
            nb(*argv)
        finally:
            os._exit(0)
    _, status = os.waitpid(pid, 0)
    return os.WTERMSIG(status) if os.WIFSIGNALED(status) else -os.WEXITSTATUS(status)


def _whole(p: Path) -> bool:
    """A complete file of its kind."""
    data = p.read_bytes()
    if not data:
        return False
    if p.suffix == ".json":
        json.loads(data)
    elif p.suffix == ".csv":
        assert data.endswith(b"\n")
        fileio.read_csv(p)
    elif p.suffix == ".npz":
        with np.load(p, allow_pickle=False) as z:
            list(z.items())
    elif p.suffix == ".png":
        assert data.startswith(b"\x89PNG") and data[-8:-4] == b"IEND"
    else:
        assert data.endswith(b"\n")
    return True


def _files(paths: list[Path]) -> list[Path]:
    out = []
    for p in paths:
        out.extend(sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else [p])
    return out


@pytest.mark.parametrize("cmd", sorted(POINTS))
def test_kill_9_leaves_old_or_whole_new_files(tmp_path, inputs, cmd):
    out = tmp_path / "out"
    argv, outputs = writers(inputs, out)[cmd]
    if cmd == "simulate":                           # two files are enough; figures are slow
        argv, outputs = argv + ["--no-png"], outputs[:2]
    ins = snapshot(inputs.dir)
    assert nb(*argv)[0] == 0                        # the old outputs, which --force replaces
    old = {p: p.read_bytes() for p in _files(outputs)}
    n_writes = _count_writes(argv + ["--force"])
    rng = random.Random(cmd)                        # seeded: the same points every run
    points = rng.sample([(n, after) for n in range(1, n_writes + 1) for after in (False, True)],
                        min(POINTS[cmd], 2 * n_writes))
    for n, after in points:
        sig = _run_killed(argv + ["--force"], n, after, tmp_path / "child.log")
        assert sig == signal.SIGKILL, (n, after, (tmp_path / "child.log").read_text()[-500:])
        for p in _files(outputs):
            assert p.read_bytes() == old.get(p) or _whole(p), (p, n, after)
        assert snapshot(inputs.dir) == ins
    assert nb(*argv, "--force")[0] == 0
    temps = [q for q in tmp_path.rglob(".*.tmp")]
    assert temps == [], temps                       # the killed writers' temp files are gone
