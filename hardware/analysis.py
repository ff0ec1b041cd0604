"""Flight logs on the ground: the paper's Fig. 6, and motion-capture ground truth.

`read_optitrack(path)` reads an OptiTrack (Motive) CSV export - the metadata line, the
Type/Name/ID/Position/axis header rows, then `Frame,Time (Seconds),...` - or a plain CSV
with a time and a height column (`time`/`t`/`Time (Seconds)` and `height`/`h`/`z`/`y`), and
returns (time s, height m). `compare(log, mocap)` aligns the two in time and gives the RMSE
of the radar altitude against the motion capture, as the paper validates its radar.

matplotlib is imported only by the plot (the `sim` extra); the rest needs numpy.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from nbcore.errors import UserError, require
from nbcore.outputs import claim, is_stdout

_TIME_NAMES = ("time (seconds)", "time", "t", "time_s", "timestamp")
_HEIGHT_NAMES = ("height", "h", "altitude", "z", "y", "height_m")


def read_optitrack(path: str | os.PathLike[str], *, axis: str = "y",
                   body: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(t [s], height [m]) from a Motive CSV export or a plain time,height CSV."""
    p = Path(path)
    try:
        text = p.read_text(errors="replace")
    except FileNotFoundError:
        raise UserError("file not found", where=str(p)) from None
    rows = list(csv.reader(text.splitlines()))
    if not rows:
        raise UserError("empty file", where=str(p))
    first = [c.strip() for c in rows[0]]
    if first and first[0].lower() == "format version":
        return _motive(rows, p, axis.upper(), body)
    return _plain(rows, p)


def _plain(rows: list[list[str]], p: Path) -> tuple[np.ndarray, np.ndarray]:
    body = [r for r in rows if r and not r[0].lstrip().startswith("#")]
    header = [c.strip().lower() for c in body[0]]
    ti = next((header.index(n) for n in _TIME_NAMES if n in header), None)
    hi = next((header.index(n) for n in _HEIGHT_NAMES if n in header), None)
    if ti is None or hi is None:
        raise UserError(f"need a time and a height column (time/t and height/h/z/y); has "
                        f"{', '.join(body[0])}", where=f"{p}:1")
    t, h = [], []
    for lineno, r in enumerate(body[1:], start=2):
        try:
            t.append(float(r[ti]))
            h.append(float(r[hi]) if r[hi].strip() else math.nan)
        except (ValueError, IndexError):
            raise UserError("not a number", where=f"{p}:{lineno}") from None
    return _check(np.array(t), np.array(h), p)


def _motive(rows: list[list[str]], p: Path, axis: str, body: str | None
            ) -> tuple[np.ndarray, np.ndarray]:
    meta = {rows[0][i].strip(): rows[0][i + 1].strip() for i in range(0, len(rows[0]) - 1, 2)}
    scale = {"millimeters": 1e-3, "centimeters": 1e-2, "meters": 1.0}.get(
        meta.get("Length Units", "Meters").lower())
    if scale is None:
        raise UserError(f"unknown Length Units {meta.get('Length Units')!r}", where=f"{p}:1")
    head = next((i for i, r in enumerate(rows) if r and r[0].strip() == "Frame"), None)
    if head is None or head < 3:
        raise UserError("no 'Frame,Time (Seconds),...' header row in this Motive export",
                        where=str(p))
    labels: dict[str, list[str]] = {}
    for r in rows[1:head]:
        cells = [c.strip() for c in r]
        if len(cells) < 3 or not any(cells):
            continue
        key = cells[1] if cells[0] == "" else cells[0]
        if key in ("Type", "Name", "ID"):
            labels[key] = cells
        elif key == "" and "Position" in cells:
            labels["Kind"] = cells            # the Rotation / Position row
    names, kinds, axes = labels.get("Name", []), labels.get("Kind", []), rows[head]
    col = None
    for j, a in enumerate(axes):
        if a.strip().upper() != axis or j >= len(kinds) or kinds[j] != "Position":
            continue
        if labels.get("Type") and j < len(labels["Type"]) and labels["Type"][j] not in (
                "Rigid Body", ""):
            continue
        if body is not None and (j >= len(names) or names[j] != body):
            continue
        col = j
        break
    if col is None:
        raise UserError(f"no Position {axis} column" + (f" of body {body!r}" if body else "") +
                        " in this Motive export", where=str(p))
    t, h = [], []
    for lineno, r in enumerate(rows[head + 1:], start=head + 2):
        if not r or not r[0].strip():
            continue
        try:
            t.append(float(r[1]))
            h.append(float(r[col]) * scale if col < len(r) and r[col].strip() else math.nan)
        except (ValueError, IndexError):
            raise UserError("not a number", where=f"{p}:{lineno}") from None
    return _check(np.array(t), np.array(h), p)


def _check(t: np.ndarray, h: np.ndarray, p: Path) -> tuple[np.ndarray, np.ndarray]:
    if t.size < 2:
        raise UserError("fewer than 2 samples", where=str(p))
    if np.any(np.diff(t) <= 0):
        raise UserError("time is not increasing", where=str(p))
    return t, h


def compare(t: np.ndarray, alt: np.ndarray, valid: np.ndarray, tm: np.ndarray, hm: np.ndarray,
            *, offset: float | None = None, max_offset: float = 30.0,
            height_offset: float = 0.0) -> dict[str, Any]:
    """RMSE of the radar altitude (valid rows) against the mocap height interpolated at the
    log's times; `offset` None: the time shift (step 0.05 s, within +-max_offset) with the
    least RMSE."""
    ok_m = np.isfinite(hm)
    tm, hm = tm[ok_m], hm[ok_m] + height_offset
    sel = (valid > 0) & np.isfinite(alt)
    t, alt = t[sel], alt[sel]
    if t.size < 2:
        raise UserError("the flight log has fewer than 2 valid altitude rows")

    def rmse_at(off: float) -> tuple[float, np.ndarray]:
        tt = t - off                      # mocap time of each log row
        inside = (tt >= tm[0]) & (tt <= tm[-1])
        if inside.sum() < max(2, 0.2 * t.size):
            return math.inf, inside
        ref = np.interp(tt[inside], tm, hm)
        return float(np.sqrt(np.mean((alt[inside] - ref) ** 2))), inside

    aligned = offset is None
    if offset is None:
        grid = np.arange(-max_offset, max_offset + 1e-9, 0.05)
        scores = [rmse_at(o)[0] for o in grid]
        best = int(np.argmin(scores))
        if not math.isfinite(scores[best]):
            raise UserError("the flight log and the motion capture do not overlap in time")
        offset = float(grid[best])
    score, inside = rmse_at(offset)
    if not math.isfinite(score):
        raise UserError(f"with offset {offset:g} s the logs overlap in too few samples")
    ref = np.interp(t[inside] - offset, tm, hm)
    err = alt[inside] - ref
    return {"rmse_m": score, "bias_m": float(err.mean()), "max_abs_error_m":
            float(np.abs(err).max()), "samples": int(inside.sum()), "offset_s": offset,
            "aligned": aligned, "t": t[inside], "altitude": alt[inside], "mocap": ref}


def cmd_compare(args: argparse.Namespace) -> int:
    from hardware.flightlog import read_flight_log
    from nbcore.console import print_json
    from nbcore.fileio import write_csv

    claim([args.output], force=args.force, inputs=[args.log, args.mocap], stdout=True)
    if is_stdout(args.output) and args.json:
        raise UserError("-o - and --json both write on stdout: choose one")
    log = read_flight_log(args.log)
    tm, hm = read_optitrack(args.mocap, axis=args.axis, body=args.body)
    res = compare(log["t"], log["altitude"], log["valid"], tm, hm, offset=args.offset,
                  max_offset=args.max_offset, height_offset=args.height_offset)
    if args.output:
        rows = [(float(a), float(b), float(c), float(b - c))
                for a, b, c in zip(res["t"], res["altitude"], res["mocap"])]
        write_csv(args.output, ("t", "altitude", "mocap_h", "error"), rows,
                  meta={"flight_log": str(args.log), "mocap": str(args.mocap),
                        "offset_s": res["offset_s"]})
    out = {k: v for k, v in res.items() if not isinstance(v, np.ndarray)}
    out.update(log=str(args.log), mocap=str(args.mocap))
    if args.json:
        print_json(out)
    elif not is_stdout(args.output):
        print(f"radar altitude vs motion capture: RMSE {res['rmse_m']:.3f} m, bias "
              f"{res['bias_m']:+.3f} m over {res['samples']} samples (time offset "
              f"{res['offset_s']:+.2f} s{', aligned' if res['aligned'] else ''})")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from hardware.flightlog import read_flight_log
    from nbcore.console import print_json
    from nbcore.fileio import savefig

    claim([args.output], force=args.force, inputs=[args.log, args.mocap])
    require("matplotlib", "sim")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    log = read_flight_log(args.log)
    t = log["t"]
    if t.size == 0:
        raise UserError("the flight log has no rows", where=str(args.log))
    fig, (ax, axu) = plt.subplots(2, 1, figsize=(8, 5), sharex=True,
                                  gridspec_kw={"height_ratios": [3, 1]})
    ax.step(t, log["h_ref"], where="post", color="k", lw=1.2, ls="--", label="set-point")
    alt = np.where(log["valid"] > 0, log["altitude"], np.nan)
    ax.plot(t, alt, color="C0", lw=1.2, label="radar altitude")
    if "h_true" in log and np.isfinite(log["h_true"]).any():
        ax.plot(t, log["h_true"], color="C1", lw=1.0, alpha=0.8, label="true altitude (sim)")
    if args.mocap:
        tm, hm = read_optitrack(args.mocap, axis=args.axis)
        ax.plot(tm + args.offset, hm, color="C2", lw=1.0, label="motion capture")
    err = log["h_ref"] - alt
    rmsae = float(np.sqrt(np.nanmean(err ** 2))) if np.isfinite(err).any() else math.nan
    for t_ev, text in log["events"]:
        if "-> zero" in text or "-> envelope" in text:
            ax.axvline(t_ev, color="r", lw=0.6, alpha=0.5)
    ax.set_ylabel("altitude [m]")
    ax.set_title(f"{Path(args.log).name}: RMSAE {rmsae:.2f} m (radar vs set-point)")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)
    axu.plot(t, log["u"], color="C3", lw=0.8)
    axu.set_ylabel("u [V]")
    axu.set_xlabel("time [s]")
    axu.grid(alpha=0.3)
    fig.tight_layout()
    savefig(fig, args.output, dpi=120)
    plt.close(fig)
    if args.json:
        print_json({"output": args.output, "rows": int(t.size), "rmsae_m": rmsae
                    if math.isfinite(rmsae) else None})
    else:
        print(f"wrote {args.output}")
    return 0


def controller_ticks(log: dict[str, Any]) -> np.ndarray:
    """True for the ticks the controller drove: the safety supervisor's mode was `fly` (its
    mode changes are the log's `mode A -> B` events; the tick at an event's time is in the new
    mode) and the altitude was valid."""
    t = log["t"]
    mode = np.zeros(t.size, dtype=bool)              # "wait" until the first transition
    for t_ev, text in log["events"]:
        if text.startswith("mode ") and " -> " in text:
            new = text.split(" -> ", 1)[1].split(":", 1)[0].strip()
            mode[t >= t_ev - 5e-4] = new == "fly"
    return mode & (log["valid"] > 0) & np.isfinite(log["altitude"])


def flight_errors(log: dict[str, Any], source: str = "radar") -> dict[str, Any]:
    """The controller's input error of every tick it drove (`controller_ticks`):
    `h_ref - altitude` (`radar`: what the loop gave the controller) or `h_ref - h_true`
    (`true`: simulation only), with the u the loop applied."""
    ok = controller_ticks(log)
    if source == "true":
        if "h_true" not in log or not np.isfinite(log["h_true"]).any():
            raise UserError("--source true needs a simulated flight (h_true is empty)")
        h = log["h_true"]
    else:
        h = log["altitude"]
    err = np.round(log["h_ref"] - h, 4)           # both columns have 4 decimals
    ok &= np.isfinite(err)
    return {"t": log["t"][ok], "error": err[ok], "u_flight": log["u"][ok],
            "skipped": int(ok.size - ok.sum())}


def cmd_errors(args: argparse.Namespace) -> int:
    from hardware.flightlog import read_flight_log
    from nbcore.console import print_json
    from nbcore.fileio import write_csv

    out = Path(args.output)
    if out.exists() and out.resolve() == Path(args.log).resolve():
        raise UserError("the output would replace the flight log", where=str(out))
    if out.exists() and not args.force:
        raise UserError("exists; use --force to replace it", where=str(out))
    log = read_flight_log(args.log)
    for col in ("h_ref", "altitude", "valid", "u"):
        if col not in log:
            raise UserError(f"not a flight log of `neuroblimp fly`: no column {col!r}",
                            where=str(args.log))
    e = flight_errors(log, args.source)
    if e["t"].size == 0:
        raise UserError("no tick the controller drove (safety mode fly, valid altitude)",
                        where=str(args.log))
    write_csv(out, ("t", "error", "u_flight"), zip(e["t"], e["error"], e["u_flight"]),
              meta={"flight_log": str(args.log), "source": args.source})
    summary = {"output": str(out), "rows": int(e["t"].size), "skipped_ticks": e["skipped"],
               "source": args.source}
    if args.json:
        print_json(summary)
    else:
        print(f"wrote {out} ({summary['rows']} ticks; {e['skipped']} ticks of the safety "
              "supervisor or without a valid altitude skipped)")
    return 0
