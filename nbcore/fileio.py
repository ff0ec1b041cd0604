"""Atomic file writing: a temp file in the same folder, fsync, then rename; strict reading.

A reader never sees half a file, and a crash leaves the old file or the new one. What a write
may replace is `nbcore.outputs`' rule: a symlink is followed (the link stays, its target is
replaced by a temp file renamed beside it), a folder, device, FIFO or socket is refused, and
`-` is stdout for text. A new file gets the mode `0666 & ~umask` (what `open()` gives); a
replaced file keeps its mode (and, where the process may, its owner). Every file written and
folder created goes into the running command's journal (`nbcore.outputs`), so that a failed
command leaves no partial outputs.

Reading is strict: a CSV with a duplicated column, a JSON object with a duplicated key, and a
number that does not fit float64 are refused, naming the file and the column or JSON path.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import sys
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from nbcore import outputs
from nbcore.errors import UserError
from nbcore.provenance import provenance

__all__ = ["atomic_open", "finite", "loads_json", "read_csv", "read_json", "read_text",
           "savefig", "write_bytes", "write_csv", "write_json", "write_text"]


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w") -> Iterator[IO[Any]]:
    """Open a temp file beside `path`'s target; on success it replaces the target atomically.

    `path` "-" is stdout (text only). Raises `UserError` for a target that must not be
    replaced (a folder, device, FIFO, socket) before anything is written."""
    binary = "b" in mode
    if outputs.is_stdout(path):
        if binary:
            raise UserError("binary output cannot go to stdout ('-'); give a file name")
        yield sys.stdout
        sys.stdout.flush()
        return
    user = Path(path)
    outputs.check_target(user)
    target = Path(os.path.realpath(user))      # through symlinks: the link stays
    try:
        outputs.make_folder(target.parent)
        try:
            old = os.stat(target)
        except FileNotFoundError:
            old = None
        _remove_stale_temps(target)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.{os.getpid()}.", suffix=".tmp",
                                   dir=target.parent)
    except OSError as exc:
        raise _named(exc, user) from None
    try:
        os.fchmod(fd, (old.st_mode & 0o7777) if old is not None else 0o666 & ~_umask())
        if old is not None:
            with contextlib.suppress(OSError):   # root keeps the owner; others cannot
                os.fchown(fd, old.st_uid, old.st_gid)
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"newline": ""})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename in (None, tmp) and \
                not isinstance(exc, BrokenPipeError):
            raise _named(exc, user) from None
        raise
    outputs.recorded_file(user)
    _fsync_dir(target.parent)


def _remove_stale_temps(target: Path) -> None:
    """Temp files of `target` left by a writer that was killed (SIGKILL, power loss): their
    name carries the writer's pid; those of processes that no longer exist are removed."""
    prefix = f".{target.name}."
    with contextlib.suppress(OSError):
        for entry in os.scandir(target.parent):
            name = entry.name
            if not (name.startswith(prefix) and name.endswith(".tmp")):
                continue
            pid = name[len(prefix):].split(".", 1)[0]
            if not pid.isdigit() or int(pid) == os.getpid() or _alive(int(pid)):
                continue
            with contextlib.suppress(OSError):
                os.unlink(entry.path)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True          # exists, but not ours to signal
    return True


def _named(exc: OSError, user: Path) -> OSError:
    """The OS error naming the file the user asked for, not our temp file."""
    if exc.errno is None:
        return exc
    return OSError(exc.errno, exc.strerror, str(user))


def _umask() -> int:
    """The process umask, read without changing it where /proc allows (thread-safe)."""
    with contextlib.suppress(OSError, ValueError):
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):
        dfd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


def write_text(path: str | os.PathLike[str], text: str) -> None:
    with atomic_open(path, "w") as fh:
        fh.write(text)


def write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    with atomic_open(path, "wb") as fh:
        fh.write(data)


def read_text(path: str | os.PathLike[str], what: str = "") -> str:
    """The text of a file a user named; missing or unreadable is a one-line `UserError`.

    `what` ("config ") goes into the message: "config file not found"."""
    p = Path(path)
    try:
        return p.read_text()
    except FileNotFoundError:
        raise UserError(f"{what}file not found", where=str(p)) from None
    except UnicodeDecodeError as exc:
        raise UserError(f"cannot read {what}(not UTF-8 text: byte {exc.start})",
                        where=str(p)) from None
    except OSError as exc:
        reason = exc.strerror or exc.__class__.__name__
        raise UserError(f"cannot read {what}({reason})", where=str(p)) from None


# ---------------------------------------------------------------------------- JSON


class JSONInputError(UserError):
    """A JSON document the project refuses; `path` is the JSON path (`$.nodes[1].theta`)."""

    def __init__(self, message: str, path: str = "$", *, source: str | None = None) -> None:
        self.path = path
        self.source = source
        super().__init__(message, where=f"{source}: {path}" if source else path)


class _Dup(dict):  # type: ignore[type-arg]
    """An object whose text repeated a key (kept so the walk can name its JSON path)."""

    duplicate = ""


class _Huge:
    """An integer literal too long to convert (Python refuses > 4300 digits)."""

    def __init__(self, text: str) -> None:
        self.text = text


def _pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    d = dict(pairs)
    if len(d) == len(pairs):
        return d
    seen: set[str] = set()
    dup = next(k for k, _ in pairs if k in seen or seen.add(k))  # type: ignore[func-returns-value]
    out = _Dup(d)
    out.duplicate = dup
    return out


def _parse_int(text: str) -> Any:
    return _Huge(text) if len(text.lstrip("-")) > 400 else int(text)


def _reject_constant(name: str) -> Any:
    raise JSONInputError(f"{name} is not a valid number (NaN/Infinity are not allowed)")


#: Integers at or beyond this magnitude have no float64 value.
_FLOAT_LIMIT = 2**1024


def loads_json(text: str | bytes, *, source: str | None = None) -> Any:
    """Parse JSON strictly: duplicate keys, NaN/Infinity and numbers that do not fit float64
    are refused with a `JSONInputError` naming `source` and the JSON path."""
    if isinstance(text, (bytes, bytearray)):
        try:
            text = bytes(text).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise JSONInputError(f"not UTF-8 text (byte {exc.start})", source=source) from None
    try:
        obj = json.loads(text, object_pairs_hook=_pairs, parse_int=_parse_int,
                         parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise JSONInputError(f"invalid JSON: {exc.msg} (line {exc.lineno}, column "
                             f"{exc.colno})", source=source) from None
    except RecursionError:
        raise JSONInputError("invalid JSON: nested too deeply", source=source) from None
    except JSONInputError as exc:
        raise JSONInputError(exc.message, source=source) from None
    _check_tree(obj, source)
    return obj


def _check_tree(obj: Any, source: str | None) -> None:
    stack: list[tuple[Any, str]] = [(obj, "$")]
    while stack:
        x, path = stack.pop()
        if isinstance(x, dict):
            if isinstance(x, _Dup):
                raise JSONInputError(f"duplicate key {x.duplicate!r}", path, source=source)
            stack.extend((v, f"{path}.{k}") for k, v in x.items())
        elif isinstance(x, list):
            stack.extend((v, f"{path}[{i}]") for i, v in enumerate(x))
        elif isinstance(x, _Huge) or (isinstance(x, int) and not isinstance(x, bool)
                                      and abs(x) >= _FLOAT_LIMIT):
            digits = len(x.text.lstrip("-")) if isinstance(x, _Huge) else len(str(abs(x)))
            raise JSONInputError(f"a {digits}-digit number does not fit float64", path,
                                 source=source)
        elif isinstance(x, float) and not math.isfinite(x):
            raise JSONInputError("number does not fit float64 (it overflows: not finite)",
                                 path, source=source)


def read_json(path: str | os.PathLike[str], what: str = "") -> Any:
    """A JSON file a user named, parsed by `loads_json` (errors name the file)."""
    return loads_json(read_text(path, what), source=str(path))


def finite(obj: Any) -> Any:
    """`obj` with NaN/inf floats as None and numpy values as Python ones: valid JSON."""
    import math

    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):  # numpy scalar or array
        obj = obj.tolist()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    return obj


def write_json(path: str | os.PathLike[str], obj: Any, *, indent: int = 2) -> None:
    write_text(path, json.dumps(obj, indent=indent, allow_nan=False) + "\n")


def write_csv(
    path: str | os.PathLike[str],
    header: Sequence[str],
    rows: Iterable[Sequence[Any]],
    *,
    seed: int | None = None,
    meta: dict[str, Any] | None = None,
) -> None:
    """A CSV with `# key: value` provenance lines, then the header, then rows.

    Floats are written with `repr` precision so that a CSV round-trips exactly.
    """
    buf = io.StringIO()
    for key, value in provenance(seed=seed, **(meta or {})).items():
        buf.write(f"# {key}: {value}\n")
    buf.write(",".join(header) + "\n")
    for row in rows:
        buf.write(",".join(_cell(v) for v in row) + "\n")
    write_text(path, buf.getvalue())


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    if hasattr(v, "item"):  # numpy scalar
        return _cell(v.item())
    return str(v)


def savefig(fig: Any, path: str | os.PathLike[str], **kwargs: Any) -> None:
    """Save a matplotlib figure atomically as PNG, with provenance in its metadata."""
    meta = {"Software": f"neuroblimp {provenance()['neuroblimp_version']}",
            "Comment": json.dumps(provenance())}
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", metadata=meta, **kwargs)


def read_csv(
    path: str | os.PathLike[str],
    required: Sequence[str] = (),
    *,
    numeric: bool = True,
) -> dict[str, Any]:
    """Read a CSV written by `write_csv` (or any CSV with a header line).

    Lines starting with `#` are skipped. Returns {column: numpy array} (float64 where
    `numeric`, empty cells as NaN), in file order, plus `"__line__"`: the file line number of
    each row, for error messages. Errors name the file, line and column.
    """
    import csv

    import numpy as np

    path = Path(path)
    text = read_text(path)
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip() and
             not ln.lstrip().startswith("#")]
    if not lines:
        raise UserError("no header line (empty file)", where=str(path))
    header_no, header_line = lines[0]
    header = [h.strip() for h in next(csv.reader([header_line]))]
    dup = next((h for i, h in enumerate(header) if h in header[:i]), None)
    if dup is not None:
        raise UserError(f"duplicate column {dup!r} (each column name must appear once)",
                        where=f"{path}:{header_no}")
    missing = [c for c in required if c not in header]
    if missing:
        raise UserError(f"missing column(s) {', '.join(missing)} (has {', '.join(header)})",
                        where=f"{path}:{header_no}")
    cols: dict[str, list[Any]] = {h: [] for h in header}
    line_numbers = [lineno for lineno, _ in lines[1:]]
    for lineno, line in lines[1:]:
        cells = next(csv.reader([line]))
        if len(cells) != len(header):
            raise UserError(f"expected {len(header)} fields, found {len(cells)}",
                            where=f"{path}:{lineno}")
        for name, cell in zip(header, cells):
            cell = cell.strip()
            if numeric:
                if cell == "":
                    cols[name].append(float("nan"))
                    continue
                try:
                    value = float(cell)
                    if math.isinf(value) and cell.lstrip("+-").lower() not in ("inf",
                                                                               "infinity"):
                        raise UserError(f"column '{name}': number does not fit float64: "
                                        f"{cell[:40]!r}", where=f"{path}:{lineno}")
                    cols[name].append(value)
                except ValueError:
                    if name in required:
                        raise UserError(f"column '{name}': not a number: {cell!r}",
                                        where=f"{path}:{lineno}") from None
                    cols[name].append(cell)
            else:
                cols[name].append(cell)
    out: dict[str, Any] = {}
    for name, values in cols.items():
        try:
            out[name] = np.asarray(values, dtype=float) if numeric else np.asarray(values)
        except (TypeError, ValueError):
            out[name] = np.asarray(values, dtype=object)
    out["__line__"] = np.asarray(line_numbers, dtype=np.int64)
    return out
