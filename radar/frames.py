"""Radar frames, their parameters and the `.npz` recording format (numpy only).

A frame is complex I/Q in ADC codes with the mid-scale removed, shape `(rx, chirps, samples)`.
A recording is an `.npz` holding `iq` (frames, rx, chirps, samples; complex64) and the scalars
`f0`, `bandwidth`, `chirp_time`, `fs`, `prt` (SI units), with optional `t` (frame times, s),
`frame_period`, `adc_bits`, `frame_number`, `skipped`, and, from the simulator, the truth
`truth_range`, `truth_velocity`. FORMATS.md ("Radar recordings") is the reference.

Every bin the pipeline uses is computed from these parameters, never from constants: the
Position2Go's ADC rate is quoted two ways in public code (docs/REFERENCES.md).
"""

from __future__ import annotations

import io
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nbcore.errors import UserError

C = 299_792_458.0  # speed of light, m/s

#: Scalars every recording must hold, in SI units.
REQUIRED_SCALARS = ("f0", "bandwidth", "chirp_time", "fs", "prt")
#: Per-frame arrays a recording may hold (length = number of frames).
OPTIONAL_PER_FRAME = ("t", "frame_number", "truth_range", "truth_velocity")


@dataclass(frozen=True)
class RadarParams:
    """What it takes to turn samples into metres: the chirp and the ADC, plus the frame shape."""

    f0: float = 24.025e9        # start frequency of the chirp, Hz
    bandwidth: float = 200e6    # swept bandwidth, Hz
    chirp_time: float = 300e-6  # duration of the sampled up-chirp, s
    fs: float = 64 / 300e-6     # ADC sample rate, Hz (64 samples span the sweep; REFERENCES)
    prt: float = 0.5e-3         # pulse (chirp) repetition time, s
    n_rx: int = 2
    n_chirps: int = 16
    n_samples: int = 64
    frame_period: float = 0.150  # s
    adc_bits: int = 12

    @property
    def slope(self) -> float:
        """Chirp slope S = bandwidth / chirp_time, Hz/s."""
        return self.bandwidth / self.chirp_time

    @property
    def wavelength(self) -> float:
        return C / self.f0

    def beat_frequency(self, r: float | np.ndarray) -> float | np.ndarray:
        """f_b = 2 S R / c: the beat of a target at range R (positive, `exp(+j 2 pi f_b t)`)."""
        return 2.0 * self.slope * np.asarray(r) / C

    def range_of(self, f_beat: float | np.ndarray) -> float | np.ndarray:
        return np.asarray(f_beat) * C / (2.0 * self.slope)

    @property
    def range_resolution(self) -> float:
        """c / 2B' where B' is the bandwidth the samples actually span."""
        return C / (2.0 * self.slope * self.n_samples / self.fs)

    @property
    def max_velocity(self) -> float:
        """Unambiguous range rate, +-lambda / (4 prt)."""
        return self.wavelength / (4.0 * self.prt)

    def to_dict(self) -> dict[str, float | int]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass
class Frame:
    """One frame: `iq` (rx, chirps, samples) complex64 in ADC codes, time `t` (s), number."""

    iq: np.ndarray
    t: float
    number: int = 0


@dataclass
class Recording:
    """Frames with the parameters they were taken with (and truth, when simulated)."""

    iq: np.ndarray                     # (frames, rx, chirps, samples) complex64
    params: RadarParams
    t: np.ndarray                      # (frames,) s
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.iq.shape[0])

    def frame(self, i: int) -> Frame:
        numbers = self.extra.get("frame_number")
        number = int(numbers[i]) if numbers is not None else i
        return Frame(self.iq[i], float(self.t[i]), number)


def save_recording(path: str | os.PathLike[str], rec: Recording) -> None:
    """Write `rec` as `.npz` atomically (through `nbcore.fileio`)."""
    from nbcore.fileio import atomic_open

    p = rec.params
    arrays: dict[str, Any] = {
        "iq": np.ascontiguousarray(rec.iq, dtype=np.complex64),
        "t": np.asarray(rec.t, dtype=np.float64),
        **{k: np.float64(getattr(p, k)) for k in REQUIRED_SCALARS},
        "frame_period": np.float64(p.frame_period),
        "adc_bits": np.int64(p.adc_bits),
    }
    for k, v in rec.extra.items():
        arrays[k] = np.asarray(v)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    with atomic_open(path, "wb") as fh:
        fh.write(buf.getvalue())


def load_recording(path: str | os.PathLike[str]) -> Recording:
    """Read and validate a recording; anything malformed is a one-line `UserError`."""
    where = str(path)
    if not Path(path).is_file():
        raise UserError("file not found" if not Path(path).exists() else "not a file",
                        where=where)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise UserError(f"not a readable .npz recording ({exc.__class__.__name__})",
                        where=where) from None
    return recording_from_arrays(data, where=where)


def recording_from_arrays(data: dict[str, np.ndarray], *, where: str = "recording") -> Recording:
    if "iq" not in data:
        raise UserError("missing array 'iq'", where=where)
    iq = data["iq"]
    if iq.ndim != 4:
        raise UserError(f"'iq' must have 4 dimensions (frames, rx, chirps, samples), "
                        f"has shape {iq.shape}", where=where)
    if not np.iscomplexobj(iq):
        raise UserError(f"'iq' must be complex (complex64), is {iq.dtype}", where=where)
    if 0 in iq.shape:
        raise UserError(f"'iq' is empty (shape {iq.shape})", where=where)
    if not np.all(np.isfinite(iq)):
        raise UserError("'iq' holds NaN or infinite samples", where=where)
    n = iq.shape[0]
    scalars: dict[str, float] = {}
    for k in REQUIRED_SCALARS + ("frame_period", "adc_bits"):
        if k not in data:
            if k in REQUIRED_SCALARS:
                raise UserError(f"missing scalar '{k}'", where=where)
            continue
        v = data[k]
        if v.shape != () or not np.issubdtype(v.dtype, np.number) or np.iscomplexobj(v):
            raise UserError(f"'{k}' must be a real scalar, has shape {v.shape} "
                            f"dtype {v.dtype}", where=where)
        x = float(v)
        if not np.isfinite(x) or x <= 0:
            raise UserError(f"'{k}' must be positive and finite, is {x!r}", where=where)
        scalars[k] = x
    if scalars["prt"] < scalars["chirp_time"]:
        raise UserError(f"'prt' ({scalars['prt']!r} s) is shorter than 'chirp_time' "
                        f"({scalars['chirp_time']!r} s)", where=where)
    extra: dict[str, np.ndarray] = {}
    for k in OPTIONAL_PER_FRAME:
        if k not in data:
            continue
        v = np.asarray(data[k])
        if v.shape != (n,) or not np.issubdtype(v.dtype, np.number) or np.iscomplexobj(v):
            raise UserError(f"'{k}' must be a real array of {n} values (one per frame), "
                            f"has shape {v.shape}", where=where)
        if k == "t" and (not np.all(np.isfinite(v)) or np.any(np.diff(v) < 0)):
            raise UserError("'t' must be finite and non-decreasing", where=where)
        extra[k] = v
    if "skipped" in data:
        extra["skipped"] = np.asarray(data["skipped"])
    frame_period = scalars.get("frame_period")
    t = extra.pop("t", None)
    if t is None:
        t = np.arange(n) * (frame_period or 0.150)
    if frame_period is None:
        frame_period = float(np.median(np.diff(t))) if n > 1 else 0.150
    params = RadarParams(
        f0=scalars["f0"], bandwidth=scalars["bandwidth"], chirp_time=scalars["chirp_time"],
        fs=scalars["fs"], prt=scalars["prt"], n_rx=iq.shape[1], n_chirps=iq.shape[2],
        n_samples=iq.shape[3], frame_period=frame_period or 0.150,
        adc_bits=int(scalars.get("adc_bits", 12)),
    )
    return Recording(iq.astype(np.complex64, copy=False), params, np.asarray(t, float), extra)
