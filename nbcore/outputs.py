"""What a command may write, and what it wrote: the one `--force` rule and the output journal.

The rule (every command that writes follows it, through `claim` or `claim_folder`):

- an existing output is refused unless `--force` is given;
- an input of the command is never an output, even with `--force` (`-o` naming the network
  you read is refused: the input would be gone if anything failed);
- a folder, a device, a FIFO or a socket is never replaced by a file (`-o /dev/sda` is refused
  as well as `-o some_dir`); a symlink is followed, and its target replaced (the link stays);
- `-o -` means stdout, for the outputs that are one CSV or JSON stream (`stdout=True`).

The journal records the files `nbcore.fileio` writes and the folders it creates while a
command runs (`nbcore.boundary` opens one around every command). When the command fails, the
boundary rolls the journal back - a failed command leaves no half of its outputs behind -
except inside the folders a command marked with `keep` (a run folder that `--resume` continues).
"""

from __future__ import annotations

import argparse
import os
import shutil
import stat
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Union

from nbcore.errors import UserError

StrPath = Union[str, "os.PathLike[str]"]

#: `-o -`: stdout, for single-stream outputs.
STDOUT = "-"

_KINDS = ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"))


def is_stdout(path: StrPath | None) -> bool:
    return path is not None and os.fspath(path) == STDOUT


def add_force(parser: argparse.ArgumentParser, what: str = "outputs") -> None:
    """The `--force` flag of a command that writes (the same words everywhere)."""
    parser.add_argument("--force", action="store_true",
                        help=f"replace existing {what} (an input is never overwritten)")


# ------------------------------------------------------------------------------- targets


def target_problem(path: StrPath) -> str | None:
    """Why a file may not be written at `path` (None: it may). Follows symlinks."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        return _parent_problem(p)
    except NotADirectoryError:
        return _parent_problem(p) or "a path component is not a folder"
    except OSError:
        return None          # the write itself reports it (permission, loop, ...)
    if stat.S_ISDIR(st.st_mode):
        return "is a folder; give a file name"
    if stat.S_ISREG(st.st_mode):
        return None
    kind = next((name for test, name in _KINDS if test(st.st_mode)), "not a regular file")
    return (f"is {kind}; neuroblimp replaces regular files only (give a file name, or '-' "
            "for stdout where the output is one CSV or JSON stream)")


def _parent_problem(p: Path) -> str | None:
    for parent in p.parents:
        try:
            st = os.stat(parent)
        except FileNotFoundError:
            continue
        except OSError:
            return None
        if not stat.S_ISDIR(st.st_mode):
            return f"cannot create it: {parent} is not a folder"
        return None
    return None


def check_target(path: StrPath) -> None:
    """`UserError` when `path` is something a file must not replace (see `target_problem`)."""
    problem = target_problem(path)
    if problem:
        raise UserError(problem, where=os.fspath(path))


def _same(a: StrPath, b: StrPath) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def claim(outputs: Iterable[StrPath | None], *, force: bool,
          inputs: Iterable[StrPath | None] = (), stdout: bool = False) -> None:
    """The `--force` rule for output files, checked before any work is done.

    `outputs`: the files the command will write (None: an optional output not asked for);
    `inputs`: the files it reads; `stdout`: whether `-` (stdout) is allowed (single-stream
    CSV/JSON outputs)."""
    ins = [i for i in inputs if i is not None and not is_stdout(i)]
    outs = [o for o in outputs if o is not None]
    n_stdout = sum(is_stdout(o) for o in outs)
    if n_stdout > 1:
        raise UserError("only one output can go to stdout ('-')")
    files = [os.path.realpath(o) for o in outs if not is_stdout(o)]
    for k, f in enumerate(files):
        if f in files[:k]:
            raise UserError("is named for two outputs of this command", where=f)
    for out in outs:
        if is_stdout(out):
            if not stdout:
                raise UserError("'-' (stdout) is only for outputs that are one CSV or JSON "
                                "stream; give a file or folder name")
            continue
        check_target(out)
        for i in ins:
            if _same(out, i):
                same = "" if os.fspath(i) == os.fspath(out) else f" ({os.fspath(i)})"
                raise UserError(f"is an input of this command{same}: refusing to overwrite "
                                "it, even with --force; choose another output",
                                where=os.fspath(out))
        if os.path.exists(out) and not force:
            raise UserError("exists; pass --force to replace it", where=os.fspath(out))


def claim_folder(folder: StrPath, names: Iterable[str], *, force: bool,
                 inputs: Iterable[StrPath | None] = ()) -> Path:
    """The `--force` rule for an output folder whose files are `names` (`-o OUT`): OUT must be
    a folder or not exist; each file it would write follows `claim`. Returns OUT as a Path."""
    if is_stdout(folder):
        raise UserError("'-' (stdout) is only for outputs that are one CSV or JSON stream; "
                        "this command writes a folder")
    d = Path(folder)
    if os.path.exists(d) and not d.is_dir():
        raise UserError("exists and is not a folder", where=str(d))
    problem = _parent_problem(d) if not d.exists() else None
    if problem:
        raise UserError(problem, where=str(d))
    claim([d / n for n in names], force=force, inputs=inputs)
    return d


def claim_run_folder(folder: StrPath, *, force: bool, entries: Iterable[str],
                     inputs: Iterable[StrPath | None] = (), hint: str = "") -> Path:
    """A run folder (evolve, train): refused when it holds anything, unless `--force`,
    which removes the folder's own `entries` (and nothing else: `-o .` never empties the
    current folder). An input among those entries is refused even with --force. The folder
    is then made and probed, so that a long run on a read-only or full disk fails before it
    starts, not when it writes its results."""
    d = claim_folder(folder, (), force=force, inputs=inputs)
    if not d.exists() or not any(d.iterdir()):
        _probe(d)
        return d
    if not force:
        raise UserError(f"the folder exists and is not empty; pass --force to replace "
                        f"its results{hint}", where=str(d))
    names = list(entries)
    for i in inputs:
        if i is None or is_stdout(i):
            continue
        for n in names:
            if (d / n).exists() and _within(i, d / n):
                raise UserError(f"holds an input of this command ({os.fspath(i)}): refusing "
                                "to replace it, even with --force", where=str(d))
    clear(d, names)
    _probe(d)
    return d


def _probe(folder: Path) -> None:
    """Make `folder` and create (then remove) a file in it: the OS error of a folder nothing
    can be written to, naming the folder."""
    import tempfile

    make_folder(folder)
    try:
        fd, tmp = tempfile.mkstemp(prefix=".probe.", dir=folder)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(folder)) from None


def _within(path: StrPath, top: Path) -> bool:
    p, t = os.path.realpath(path), os.path.realpath(top)
    return p == t or p.startswith(t.rstrip(os.sep) + os.sep)


def clear(folder: Path, names: Iterable[str]) -> None:
    """Remove `folder`'s entries that match `names` (glob patterns); a symlink is unlinked,
    never followed."""
    for pattern in names:
        for p in sorted(folder.glob(pattern)):
            if p.is_symlink() or not p.is_dir():
                p.unlink(missing_ok=True)
            else:
                shutil.rmtree(p)


# ------------------------------------------------------------------------------- journal


@dataclass
class Journal:
    """The files written and folders created while one command runs (`nbcore.boundary`)."""

    files: list[Path] = field(default_factory=list)
    folders: list[Path] = field(default_factory=list)
    kept: list[tuple[Path, str]] = field(default_factory=list)

    def rollback(self) -> list[str]:
        """Remove what was written outside the kept folders; returns the paths removed."""
        removed: list[str] = []
        for f in reversed(self.files):
            if self._kept(f):
                continue
            try:
                if os.path.lexists(f) and not os.path.isdir(f):
                    os.unlink(f)
                    removed.append(str(f))
            except OSError:
                pass
        for d in reversed(self.folders):
            if self._kept(d):
                continue
            try:
                os.rmdir(d)           # only if empty: what else lives there is not ours
                removed.append(str(d) + os.sep)
            except OSError:
                pass
        self.files.clear()
        self.folders.clear()
        return removed

    def _kept(self, p: Path) -> bool:
        return any(_within(p, k) for k, _ in self.kept)

    def notes(self) -> list[str]:
        return [note for _, note in self.kept]


_JOURNALS: list[Journal] = []


@contextmanager
def journal() -> Iterator[Journal]:
    """Record the outputs written inside this block (nested blocks record into the newest)."""
    j = Journal()
    _JOURNALS.append(j)
    try:
        yield j
    finally:
        _JOURNALS.remove(j)


def recorded_file(path: StrPath) -> None:
    if _JOURNALS:
        _JOURNALS[-1].files.append(Path(path))


def recorded_folder(path: StrPath) -> None:
    if _JOURNALS:
        _JOURNALS[-1].folders.append(Path(path))


def keep(folder: StrPath, note: str) -> None:
    """Keep `folder` (and what is in it) if the command fails, and say `note` (how to resume)."""
    if _JOURNALS:
        _JOURNALS[-1].kept.append((Path(folder), note))


def make_folder(path: StrPath) -> Path:
    """`mkdir -p` that journals the folders it creates and names a parent that is a file."""
    p = Path(path)
    missing = []
    q = p
    while not q.exists():
        if os.path.lexists(q):          # a dangling symlink: let mkdir report it
            break
        missing.append(q)
        if q.parent == q:
            break
        q = q.parent
    if q.exists() and not q.is_dir():
        raise UserError("is not a folder", where=str(q))
    for m in reversed(missing):
        try:
            m.mkdir()
        except FileExistsError:
            continue
        recorded_folder(m)
    return p
