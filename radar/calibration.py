"""Calibrated background: the DC offset and self-clutter (gondola, envelope) per RX sample.

Both move with the sensor, so they are the same in every chirp of every frame, while the floor
is not there (a recording with nothing in the gate: radar pointed at open space or an absorber)
or its phase runs through many turns (the floor moves by many wavelengths, 12.5 mm at 24 GHz,
during the recording: the floor term then averages away). The background is the mean over
frames and chirps; the pipeline subtracts it from each frame. It is not MTI: MTI estimates the
static part from the flight data itself and so removes the static floor; a calibration is taken
once, without the floor, and reused.

File: `.npz` with `background` (rx, samples) complex64 and the scalars `fs`, `bandwidth`,
`chirp_time`, `frames` (how many frames went into it).
"""

from __future__ import annotations

import io
import os
import zipfile
from pathlib import Path

import numpy as np

from nbcore.errors import UserError
from radar.frames import RadarParams, Recording


def background_from(rec: Recording) -> np.ndarray:
    """Mean over frames and chirps, (rx, samples) complex64."""
    return rec.iq.mean(axis=(0, 2)).astype(np.complex64)


def save_calibration(path: str | os.PathLike[str], rec: Recording) -> np.ndarray:
    from nbcore.fileio import atomic_open

    bg = background_from(rec)
    buf = io.BytesIO()
    np.savez(buf, background=bg, fs=rec.params.fs, bandwidth=rec.params.bandwidth,
             chirp_time=rec.params.chirp_time, frames=len(rec))
    with atomic_open(path, "wb") as fh:
        fh.write(buf.getvalue())
    return bg


def load_calibration(path: str | os.PathLike[str], params: RadarParams) -> np.ndarray:
    """The background of `path`, checked against the frames it will be subtracted from."""
    where = str(path)
    if not Path(path).is_file():
        raise UserError("calibration file not found", where=where)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise UserError(f"not a readable calibration .npz ({exc.__class__.__name__})",
                        where=where) from None
    bg = data.get("background")
    if bg is None or not np.iscomplexobj(bg) or bg.ndim != 2:
        raise UserError("missing or malformed 'background' (rx, samples) complex array",
                        where=where)
    if bg.shape != (params.n_rx, params.n_samples):
        raise UserError(f"background has shape {bg.shape}, the recording has "
                        f"({params.n_rx}, {params.n_samples}) (rx, samples)", where=where)
    for k in ("fs", "bandwidth", "chirp_time"):
        if k in data and not np.isclose(float(data[k]), getattr(params, k), rtol=1e-6):
            raise UserError(f"calibration taken with {k}={float(data[k])!r}, the recording "
                            f"has {getattr(params, k)!r}", where=where)
    return bg.astype(np.complex64)


BACKGROUND_CHOICES = ("self", "none")


def resolve_background(background: str | None, calibration: str | os.PathLike[str] | None,
                       params: RadarParams) -> np.ndarray | str:
    """What `AltitudePipeline` takes for `--background self|none|CAL.npz` and
    `--calibration CAL.npz`: the calibration file when one is named (either way), else
    "self" (the default) or "none"."""
    if background is not None and calibration is not None and \
            str(background) != str(calibration):
        raise UserError(f"--background {background} and --calibration {calibration}: "
                        "name one background")
    spec = str(calibration) if calibration is not None else \
        ("self" if background is None else str(background))
    if spec in BACKGROUND_CHOICES:
        return spec
    if not spec.endswith(".npz"):
        raise UserError(f"unknown background {spec!r}: self, none or a calibration .npz")
    return load_calibration(spec, params)
