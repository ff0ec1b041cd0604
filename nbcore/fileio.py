"""Atomic file writing: a temp file in the same folder, fsync, then rename.

A reader never sees half a file, and a crash leaves the old file or the new one.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from nbcore.provenance import provenance

__all__ = ["atomic_open", "finite", "read_csv", "read_text", "savefig", "write_bytes",
           "write_csv", "write_json", "write_text"]


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w") -> Iterator[IO[Any]]:
    """Open a temp file beside `path`; on success it replaces `path` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        binary = "b" in mode
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"newline": ""})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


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
    from nbcore.errors import UserError

    p = Path(path)
    try:
        return p.read_text()
    except FileNotFoundError:
        raise UserError(f"{what}file not found", where=str(p)) from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as exc:
        raise UserError(f"cannot read {what}({exc.__class__.__name__})", where=str(p)) from None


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

    from nbcore.errors import UserError

    path = Path(path)
    text = read_text(path)
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip() and
             not ln.lstrip().startswith("#")]
    if not lines:
        raise UserError("no header line (empty file)", where=str(path))
    header_no, header_line = lines[0]
    header = [h.strip() for h in next(csv.reader([header_line]))]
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
                    cols[name].append(float(cell))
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
