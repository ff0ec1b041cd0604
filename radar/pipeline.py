"""Per-frame altitude: range-Doppler map, CA-CFAR in a range gate, sub-bin range (numpy only).

Steps for one frame `iq` (rx, chirps, samples):

1. Background: subtract a calibrated background (DC offset + self-clutter of gondola and
   envelope, `radar.calibration`) when one is given. Nothing is estimated from the frame itself:
   per-chirp mean removal takes the floor's own mean with it (a floor at 0.5 m is under one
   range bin and loses a large share of its energy to the "DC"), and static-clutter (MTI)
   removal would erase the floor, which is static too.
2. Hann window, zero-padded range FFT (`range_fft` points), Blackman window and Doppler FFT
   over chirps, non-coherent sum of |.|^2 over RX: the range-Doppler power map.
3. CA-CFAR: the noise level is the mean over Doppler bins of at least `train_doppler_min`
   (fast, nothing indoors moves there) and over ranges up to `noise_range_max`; cells under test
   are the range bins of the gate and the Doppler bins within `max_speed`. The scale factor
   holds `pfa` per frame (false alarms on noise-only frames, see tests/radar/test_cfar.py).
4. Velocity: log-parabolic interpolation of the peak over Doppler.
5. Range: the chirps are summed coherently after removing the measured Doppler, then a
   weighted least-squares fit of tones {f (floor), 2f (multipath at 2R), optional DC} with free
   complex amplitudes per RX is maximised over f near the FFT peak ("fit"); "parabolic" and
   "none" are the cheap alternatives. The range-Doppler coupling of FMCW (the Doppler shift
   adds to the beat) is removed with the measured velocity: R = c f / 2S - v f0 / S.

Output: `Detection(range, velocity, snr_db, valid, reason)`; `snr_db` is the peak-to-noise
ratio of the integrated map (about 30 dB above the per-sample SNR for a Position2Go frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nbcore.errors import UserError
from radar.frames import RadarParams

REFINE_METHODS = ("fit", "parabolic", "none")
_FIT_OVERSAMPLE = 32   # fit grid points per padded range bin


@dataclass(frozen=True)
class PipelineConfig:
    range_fft: int = 256                     # zero-padded range FFT length
    gate: tuple[float, float] = (0.2, 4.0)   # m, detections outside are invalid
    max_speed: float = 1.6                   # m/s, |range rate| searched for the floor
    pfa: float = 1e-3                        # false detections per noise-only frame
    refine: str = "fit"
    multipath: bool = True                   # model the echo at 2R in the fit
    dc_term: bool = False                    # free DC amplitude in the fit (no calibration)
    doppler_correction: bool = True
    train_doppler_min: int = 5               # Doppler bins |d| >= this train the CFAR
    noise_range_max: float = 8.0             # m, training cells span 0 .. this range


@dataclass
class Detection:
    range: float       # m (NaN when invalid)
    velocity: float    # range rate, m/s, positive when the floor recedes (blimp climbs)
    snr_db: float      # peak-to-noise ratio of the range-Doppler map, dB
    valid: bool
    reason: str        # "ok", "no_detection", "outside_gate"
    range_bin: int = -1
    doppler_bin: int = -1


def cfar_scale(pfa_cell: float, n_train: float, k: int) -> float:
    """CA-CFAR factor alpha: P(X > alpha * mean(Y)) = pfa_cell.

    X and the n_train training cells are Gamma(k) (|.|^2 summed over k channels of complex
    Gaussian noise); with M = n_train*k, P = sum_{i<k} C(M+i-1, i) b^i (1+b)^-(M+i), b = alpha/n.
    """
    m = n_train * k

    def pfa(alpha: float) -> float:
        b = alpha / n_train
        total = 0.0
        for i in range(k):
            logc = math.lgamma(m + i) - math.lgamma(i + 1) - math.lgamma(m)
            total += math.exp(logc + i * math.log(b) - (m + i) * math.log1p(b))
        return total

    lo, hi = 1e-3, 1e6
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        if pfa(mid) > pfa_cell:
            lo = mid
        else:
            hi = mid
    return hi


class AltitudePipeline:
    """Frames of one radar configuration in, `Detection`s out. Precomputes all it can."""

    def __init__(self, params: RadarParams, config: PipelineConfig | None = None,
                 background: np.ndarray | None = None) -> None:
        cfg = config or PipelineConfig()
        if cfg.refine not in REFINE_METHODS:
            raise UserError(f"unknown refinement {cfg.refine!r} (choose from "
                            f"{', '.join(REFINE_METHODS)})")
        if cfg.range_fft < params.n_samples:
            raise UserError(f"range FFT ({cfg.range_fft}) shorter than a chirp "
                            f"({params.n_samples} samples)")
        lo, hi = cfg.gate
        if not 0 <= lo < hi:
            raise UserError(f"range gate must satisfy 0 <= min < max, got {lo}..{hi} m")
        if not 0 < cfg.pfa < 1:
            raise UserError(f"pfa must lie in (0, 1), got {cfg.pfa}")
        self.params, self.config = params, cfg
        n, nf, nc = params.n_samples, cfg.range_fft, params.n_chirps
        self.bin_hz = params.fs / nf
        self.bin_m = float(params.range_of(self.bin_hz))
        r_max = float(params.range_of(params.fs / 2))
        if hi > r_max:
            raise UserError(f"range gate max {hi} m beyond the unambiguous range "
                            f"{r_max:.2f} m of fs={params.fs:g} Hz")
        self.k_lo = max(int(math.floor(lo / self.bin_m)), 0)
        self.k_hi = int(math.ceil(hi / self.bin_m))
        self.k_noise = max(int(math.ceil(min(cfg.noise_range_max, r_max) / self.bin_m)),
                           self.k_hi)
        self.k_keep = self.k_noise + 2
        self.w_r = np.hanning(n + 2)[1:-1]
        self.w_d = np.blackman(nc + 2)[1:-1]
        self.dv = params.wavelength / (2 * nc * params.prt)   # m/s per Doppler bin
        d = np.arange(nc) - nc // 2
        self.cut_d = np.flatnonzero(np.abs(d) <= max(int(cfg.max_speed / self.dv), 0))
        self.train_d = np.flatnonzero(np.abs(d) >= cfg.train_doppler_min)
        if len(self.train_d) < 2:
            self.train_d = np.flatnonzero(np.abs(d) > np.abs(d[self.cut_d]).max() + 1)
        if len(self.train_d) < 2:
            raise UserError(f"{nc} chirps leave no Doppler bins to estimate the noise from")
        # Independent cells: zero padding and the Doppler window correlate neighbours.
        pad = nf / n
        n_train = len(self.train_d) / 1.7 * (self.k_noise + 1) / pad
        n_cut = len(self.cut_d) * max((self.k_hi - self.k_lo + 1) / pad, 1.0)
        # Peaks are searched on the padded grid, which sees the noise between the bins.
        self.alpha = cfar_scale(cfg.pfa / (2.0 * n_cut), n_train, params.n_rx)
        if background is not None:
            background = np.asarray(background)
            if background.shape != (params.n_rx, n):
                raise UserError(f"background has shape {background.shape}, the frames need "
                                f"({params.n_rx}, {n})")
            background = background[:, None, :].astype(np.complex64)
        self.background = background
        self._nn = np.arange(n)
        self._chirp_t = np.arange(nc) * params.prt
        self.last_map: np.ndarray | None = None   # power map of the last frame (for display)
        self.last_noise = math.nan                 # and its CFAR noise estimate
        if cfg.refine == "fit":
            self._build_fit_table()

    # -- the stages -------------------------------------------------------------------------

    def range_doppler(self, iq: np.ndarray) -> np.ndarray:
        """Power map (doppler, range bins 0..k_keep), Doppler centred (bin nc//2 is 0 m/s)."""
        x = iq if self.background is None else iq - self.background
        spec = np.fft.fft(x * self.w_r, n=self.config.range_fft, axis=-1)[..., : self.k_keep]
        rd = np.fft.fftshift(np.fft.fft(spec * self.w_d[None, :, None], axis=1), axes=1)
        return (rd.real ** 2 + rd.imag ** 2).sum(axis=0)

    def process(self, iq: np.ndarray) -> Detection:
        p, cfg = self.params, self.config
        if iq.shape != (p.n_rx, p.n_chirps, p.n_samples):
            raise UserError(f"frame has shape {iq.shape}, expected "
                            f"({p.n_rx}, {p.n_chirps}, {p.n_samples})")
        pm = self.range_doppler(iq)
        noise = self.noise_level(pm)
        self.last_map, self.last_noise = pm, noise
        cut = pm[self.cut_d, self.k_lo: self.k_hi + 1]
        i_d, i_r = np.unravel_index(int(np.argmax(cut)), cut.shape)
        kd, kr = int(self.cut_d[i_d]), int(self.k_lo + i_r)
        peak = float(pm[kd, kr])
        snr_db = 10 * math.log10(peak / noise) if noise > 0 and peak > 0 else -math.inf
        if not peak > self.alpha * noise:
            return Detection(math.nan, math.nan, snr_db, False, "no_detection", kr, kd)
        # a maximum on the gate's edge that keeps rising outside belongs to something else
        if (kr == self.k_lo and kr > 0 and pm[kd, kr - 1] > peak) or (
                kr == self.k_hi and pm[kd, kr + 1] > peak):
            return Detection(math.nan, math.nan, snr_db, False, "outside_gate", kr, kd)
        nc = p.n_chirps
        dd = _parabolic(pm[(kd - 1) % nc, kr], peak, pm[(kd + 1) % nc, kr])
        v = (kd - nc // 2 + dd) * self.dv
        if cfg.refine == "none":
            f = kr * self.bin_hz
        elif cfg.refine == "parabolic" or kr == 0:
            f = (kr + _parabolic(pm[kd, kr - 1] if kr else peak, peak, pm[kd, kr + 1])) \
                * self.bin_hz
        else:
            f = self._fit(iq, kr * self.bin_hz, v)
        r = float(p.range_of(f))
        if cfg.doppler_correction:
            r -= v * p.f0 / p.slope
        if not cfg.gate[0] <= r <= cfg.gate[1]:
            return Detection(math.nan, v, snr_db, False, "outside_gate", kr, kd)
        return Detection(r, v, snr_db, True, "ok", kr, kd)

    def noise_level(self, pm: np.ndarray) -> float:
        """The CA-CFAR noise estimate of a power map (mean over the training cells)."""
        return float(pm[self.train_d, : self.k_noise + 1].mean())

    def range_profile(self, pm: np.ndarray | None = None,
                      noise: float | None = None) -> dict[str, object] | None:
        """What the detector looked at, for display (the ground station): the power per range
        bin (bins 0..k_keep-1, `bin_m` apart) over the Doppler cells searched, and the CFAR
        threshold, in dB; of the last frame processed unless `pm` (and its `noise`) is given."""
        if pm is None:
            pm, noise = self.last_map, self.last_noise
        if pm is None:
            return None
        tiny = 1e-300
        profile = pm[self.cut_d].max(axis=0)
        threshold = self.alpha * (self.noise_level(pm) if noise is None else noise)
        return {"power_db": 10.0 * np.log10(np.maximum(profile, tiny)),
                "threshold_db": 10.0 * math.log10(max(threshold, tiny)),
                "bin_m": self.bin_m, "gate": tuple(self.config.gate)}

    def _build_fit_table(self) -> None:
        """Basis of the fit on a fine frequency grid, so a frame costs two small matmuls."""
        cfg, fs = self.config, self.params.fs
        self._fit_step = self.bin_hz / _FIT_OVERSAMPLE
        f = np.arange(max(self.k_lo - 2, 0.5 / _FIT_OVERSAMPLE) * _FIT_OVERSAMPLE,
                      (self.k_hi + 2) * _FIT_OVERSAMPLE) * self._fit_step
        ph = np.exp(2j * np.pi * np.outer(f / fs, self._nn))            # (F, n)
        cols = [ph]
        if cfg.multipath:
            cols.append(ph * ph)
        if cfg.dc_term:
            cols.append(np.ones_like(ph))
        b = np.stack(cols, axis=1)                                      # (F, K, n)
        g = np.einsum("fkn,n,fln->fkl", b.conj(), self.w_r, b)
        # a small ridge keeps f -> 0 (where f, 2f and DC coincide) solvable
        g += 1e-9 * np.trace(g, axis1=1, axis2=2).real[:, None, None] * np.eye(len(cols))
        self._fit_f = f
        self._fit_bh = np.ascontiguousarray(b.conj() * self.w_r)        # (F, K, n)
        self._fit_ginv = np.linalg.inv(g)

    def _fit(self, iq: np.ndarray, f_coarse: float, v: float) -> float:
        """Beat frequency maximising the weighted LS fit of {f, 2f, DC} tones to the frame."""
        p = self.params
        x = iq if self.background is None else iq - self.background
        derot = self.w_d * np.exp(-2j * np.pi * (2 * v / p.wavelength) * self._chirp_t)
        y = np.einsum("rcn,c->nr", x, derot)                  # (n, rx), coherent over chirps
        i0 = int(round((f_coarse - self._fit_f[0]) / self._fit_step))
        lo = max(i0 - _FIT_OVERSAMPLE, 0)
        hi = min(i0 + _FIT_OVERSAMPLE + 1, len(self._fit_f))
        h = self._fit_bh[lo:hi] @ y                            # (F, K, rx)
        j = np.einsum("fkr,fkr->f", h.conj(), self._fit_ginv[lo:hi] @ h).real
        i = int(np.argmax(j))
        off = _parabolic(j[i - 1], j[i], j[i + 1], log=False) if 0 < i < len(j) - 1 else 0.0
        return float(self._fit_f[lo + i] + off * self._fit_step)


def _parabolic(a: float, b: float, c: float, *, log: bool = True) -> float:
    """Offset of the vertex of the parabola through (-1, a), (0, b), (1, c), in [-0.5, 0.5]."""
    if log:
        tiny = 1e-300
        a, b, c = math.log(max(a, tiny)), math.log(max(b, tiny)), math.log(max(c, tiny))
    den = a - 2 * b + c
    if den >= 0:
        return 0.0
    return float(min(max(0.5 * (a - c) / den, -0.5), 0.5))


def authors_range(iq: np.ndarray, params: RadarParams, gate: tuple[float, float] = (0.0, 4.0),
                  nfft: int = 256) -> float:
    """The authors' estimate: per-chirp mean removal, Hann, 256-point FFT, peak bin, no interp.

    Bins come from the recording's own parameters (0.1875 m for the docs/REFERENCES.md Position2Go).
    """
    x = iq - iq.mean(axis=-1, keepdims=True)
    w = np.hanning(params.n_samples + 2)[1:-1]
    spec = np.fft.fft(x * w, n=nfft, axis=-1)
    prof = (spec.real ** 2 + spec.imag ** 2).sum(axis=(0, 1))
    bin_m = float(params.range_of(params.fs / nfft))
    k0 = max(int(math.ceil(gate[0] / bin_m)), 1)   # bin 0 holds what the mean left
    k1 = int(math.floor(gate[1] / bin_m))
    return (k0 + int(np.argmax(prof[k0: k1 + 1]))) * bin_m


def process_recording(frames: np.ndarray, pipeline: AltitudePipeline) -> dict[str, np.ndarray]:
    """Run the pipeline over (frames, rx, chirps, samples); arrays per output column."""
    dets = [pipeline.process(f) for f in frames]
    return {
        "range": np.array([d.range for d in dets]),
        "velocity": np.array([d.velocity for d in dets]),
        "snr_db": np.array([d.snr_db for d in dets]),
        "valid": np.array([d.valid for d in dets]),
        "reason": np.array([d.reason for d in dets]),
    }
