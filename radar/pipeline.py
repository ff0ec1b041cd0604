"""Per-frame altitude: range-Doppler map, CA-CFAR in a range gate, sub-bin range (numpy only).

Steps for one frame `iq` (rx, chirps, samples):

1. Background: the DC offset and the self-clutter of gondola and envelope (rigid with the
   radar, so the same in every chirp of every frame) are removed in one of three ways, chosen
   by `background`:
   - a calibration (`radar.calibration`, an array): subtracted; the rest of the pipeline is
     the one of the first release, unchanged bit for bit (tests/radar/test_calibrated_regression);
   - "self": a running background learned from the flight itself (`radar.background`): the
     clutter keeps its phase while the floor's turns with every millimetre of motion. Until it
     is learned (and after a reset) the frame is handled as with "none". When neither reading
     is valid, the frame minus the one `motion_lag` (5) frames before is read the same way
     (the "difference reading": the rigid clutter, and whatever the background holds
     wrongly, cancel; a floor that turned its phase stays), if the chirp mean changed by a
     good part of its near-range energy (the background's change test) and the floor moved
     less than `difference_max_shift` (2 cm) in between; a still floor reads invalid;
   - "none": nothing is subtracted; the fit models the near range instead (step 5).
   Nothing is estimated from the frame alone: per-chirp mean removal takes the floor's own mean
   with it (a floor at 0.5 m is under one range bin and loses a large share of its energy to
   the "DC"), and plain static-clutter (MTI) removal would erase the floor, which is static too
   when the blimp hovers still (docs/REFERENCES.md#position2go); the self background stops
   learning then.
2. Hann window, zero-padded range FFT (`range_fft` points), Blackman window and Doppler FFT
   over chirps, non-coherent sum of |.|^2 over RX: the range-Doppler power map. Without a
   background the near-range subspace (below) is first projected out of every chirp, so that
   DC and clutter do not hide the floor; there the map is two matrix products with windows,
   padding, Doppler shift and projection precomputed (the same to rounding; the calibrated
   path keeps the first release's FFTs for its bits). With the self background, the map of
   the frame less the background comes out of the same two products, and the two readings
   (steps 3-6) go through their steps together (`_detect`, `_quality_many`: one solve for
   both fits), in fewer numpy calls (the time per frame: BENCHMARKS).
3. CA-CFAR: the noise level is the mean over Doppler bins of at least `train_doppler_min`
   (fast, nothing indoors moves there) and over ranges up to `noise_range_max`; cells under test
   are the range bins of the gate and the Doppler bins within `max_speed`. The scale factor
   holds `pfa` per frame (false alarms on noise-only frames, see tests/radar/test_cfar.py).
4. Velocity: log-parabolic interpolation of the peak over Doppler.
5. Range: the chirps are summed coherently after removing the measured Doppler, then a
   weighted least-squares fit of tones {f (floor), 2f (multipath at 2R), optional DC} with free
   complex amplitudes per RX is maximised over f near the FFT peak ("fit"); "parabolic" and
   "none" are the cheap alternatives. Without a learned background the fit is joint: the floor
   and multipath tones plus `near_rank` components spanning every tone of 0..`near_range` (DC
   and any clutter there, each with free amplitudes), so that clutter within a resolution cell
   of the floor is estimated with it instead of pulling it. The range-Doppler coupling of FMCW
   (the Doppler shift adds to the beat) is removed with the measured velocity:
   R = c f / 2S - v f0 / S.
6. Quality: `range_sd`, the range's standard deviation predicted from the curvature of the fit
   at its maximum and the noise (inflated by the fit residual when the model leaves more than
   noise); `near_db`, the energy left in the near-range subspace after the background and the
   floor, re the floor's (the clutter-to-target ratio the fit has to live with); `residual_db`,
   the fit's residual re the noise. A reading is valid only when `range_sd <= max_range_sd`
   (3.5 cm for the frame alone, whose fit of the near range is what the sd may miss;
   `max_range_sd_background`, 5 cm = 15 cm / 3, after the self background and for the
   difference reading, where the predicted sd matches the errors: BENCHMARKS' "self, perfect
   bg" rows) and `residual_db <= max_residual_db` (not with a calibration file, whose
   validity is the first release's): a reading the pipeline cannot vouch for is invalid,
   with its reason. Without a background one more: a reading is "uncertain" when the wide
   search saw a point near half its frequency that explains the frame better and that only
   the multipath rule (`max_multipath_db`) ruled out (`half_range_check`): a floor within a
   resolution cell of the near range loses part of itself to the near-range components, so
   its echo can look the stronger, and the best point may be that echo at 2R (at 0.65 m/s
   over 0.6-1.1 m: most of the valid readings at twice the range, BENCHMARKS).

Output: `Detection(range, velocity, snr_db, valid, reason, ..., range_sd, near_db,
residual_db, background)`; `snr_db` is the peak-to-noise ratio of the integrated map (about
30 dB above the per-sample SNR for a Position2Go frame). Reasons: "ok", "no_detection"
(below the CFAR threshold), "outside_gate", "uncertain" (range_sd above the limit: the floor
within a resolution cell of unremoved clutter, or too weak), "mismatch" (the model does not
explain the frame), "warming_up" (uncertain while the self background is still being learned).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nbcore.errors import UserError
from radar.background import BackgroundConfig, SelfBackground
from radar.frames import C, RadarParams

REFINE_METHODS = ("fit", "parabolic", "none")
BACKGROUNDS = ("self", "none")     # or an array: a calibration (radar.calibration)
_FIT_OVERSAMPLE = 32   # fit grid points per padded range bin
_CLIMBS = 4            # re-centred searches when the best point is on the window's edge
_COARSE_STEP = 4       # grid points between the first looks of a wide search
_HALF_FLOOR = 10 ** (-20 / 10)   # the half-range check's floor re its echo (power, -20 dB)
_RIDGE = 1e-9          # relative ridge: keeps f -> 0 (where f, 2f and DC coincide) solvable
_ONE_I = np.array([1.0, 1j])[:, None, None]    # y and i y (`_ToneSearch.real_form`)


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
    # without a calibration file (issue 16):
    near_range: float = 0.35                 # m, the near-range subspace spans tones 0..this
    near_rank: int = 3                       # its dimension (clutter left below -50 dB)
    max_range_sd: float = 0.035              # m, a reading predicted worse is invalid
    max_range_sd_background: float = 0.05    # m, the same after a background (15 cm / 3)
    max_residual_db: float = 6.0             # dB, fit residual re noise above which: mismatch
    ambiguous_range: float = 0.8            # m: a floor this close hides in the near range
    max_near_db: float = 6.0                 # dB re floor: near-range energy (but DC) that
    #                                          makes a reading under 2 ambiguous_range unsure
    max_near_db_background: float = -14.0    # the same after a background (clutter removed)
    max_multipath_db: float = -3.0           # dB re floor: a stronger echo at 2R is no fit
    half_range_check: bool = True            # unsure when only that rule kept a floor at r/2
    difference_reading: bool = True          # self: read the frame minus an earlier one
    difference_max_shift: float = 0.02       # m the floor may move between the two
    fit_taper: float = 0.0                   # Tukey taper of the fit's weights (1: Hann)
    self_background: BackgroundConfig = field(default_factory=BackgroundConfig)


@dataclass
class Detection:
    range: float       # m (NaN when invalid)
    velocity: float    # range rate, m/s, positive when the floor recedes (blimp climbs)
    snr_db: float      # peak-to-noise ratio of the range-Doppler map, dB
    valid: bool
    reason: str        # see the module docstring
    range_bin: int = -1
    doppler_bin: int = -1
    range_sd: float = math.nan      # m, predicted standard deviation of the range
    near_db: float = math.nan       # near-range energy left after background and floor, re floor
    residual_db: float = math.nan   # fit residual re the noise expected of it
    background: str = ""            # "file", "none", or the self background's state
    estimate: float = math.nan      # m, the range whatever the validity (NaN: no detection)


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


@dataclass
class _Fit:
    """What one fit leaves: the frequency, the derotated sum, and the quality measures."""

    f: float
    y: np.ndarray                  # (n, rx) the chirps summed coherently
    range_sd: float = math.nan
    near_db: float = math.nan
    residual_db: float = math.nan
    floor_model: np.ndarray | None = None  # (rx, n) floor + multipath in y
    near_excess_db: float = math.nan      # near-range residual re noise (the reset statistic)
    near_ac_db: float = math.nan          # near-range energy but DC, re the floor (unweighted)
    chirp_sum: complex | None = None       # sum of the derotation (flat Doppler weights)


class AltitudePipeline:
    """Frames of one radar configuration in, `Detection`s out. Precomputes all it can.

    `background`: a calibration array (rx, samples), "self" (`radar.background`) or "none"
    (None means "none"). With "self" the pipeline keeps state between frames: feed it the
    frames in order (`reset()` forgets them).
    """

    def __init__(self, params: RadarParams, config: PipelineConfig | None = None,
                 background: np.ndarray | str | None = None) -> None:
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
        if not 0 <= cfg.near_rank < params.n_samples // 4 or cfg.near_range < 0:
            raise UserError(f"near_rank must lie in 0..{params.n_samples // 4 - 1} and "
                            f"near_range >= 0, got {cfg.near_rank}, {cfg.near_range}")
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
        # without a calibration the near range is projected out of the map's chirps, which
        # takes noise with it there (within a native resolution cell c/2B of near_range):
        # those cells do not train the CFAR
        res_m = float(params.range_of(params.fs / n))
        self.k_train_lo = 0 if background is not None and not isinstance(background, str) \
            else min(int(math.ceil((cfg.near_range + 1.5 * res_m) / self.bin_m)),
                     self.k_noise - 4)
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
        if isinstance(background, str):
            if background not in BACKGROUNDS:
                raise UserError(f"unknown background {background!r} (choose from "
                                f"{', '.join(BACKGROUNDS)}, or a calibration file)")
            self.mode, background = background, None
        elif background is None:
            self.mode = "none"
        else:
            self.mode = "file"
            background = np.asarray(background)
            if background.shape != (params.n_rx, n):
                raise UserError(f"background has shape {background.shape}, the frames need "
                                f"({params.n_rx}, {n})")
            background = background[:, None, :].astype(np.complex64)
        self.background = background
        self._nn = np.arange(n)
        self._chirp_t = np.arange(nc) * params.prt
        self._mean_c = np.full(nc, 1.0 / nc)             # the chirp mean, as a product
        self._wavelength, self._slope = params.wavelength, params.slope
        self._two_slope = 2.0 * self._slope               # range_of(f) = f C / (2 S)
        self.last_map: np.ndarray | None = None   # power map of the last frame (for display)
        self.last_noise = math.nan                 # and its CFAR noise estimate
        if self.mode == "file":
            self.w_fit, self.wd_fit = self.w_r, self.w_d
        else:
            self.w_fit, self.wd_fit = _tukey(n, cfg.fit_taper), _tukey(nc, cfg.fit_taper)
        self._sw = float(self.w_fit.sum())
        self._wd_flat = bool(np.all(self.wd_fit == 1.0))
        # map noise per cell = rx sigma_x^2 sum(w_r^2) sum(w_d^2); y's = sigma_x^2 sum(wd_fit^2)
        self._noise_to_x = 1.0 / float(
            params.n_rx * (self.w_r ** 2).sum() * (self.w_d ** 2).sum())
        self._noise_to_y = float((self.wd_fit ** 2).sum()) * self._noise_to_x
        self._last_noise = 0.0
        self._build_near()
        self._build_quality()
        self._build_dft()
        self._search: dict[bool, _ToneSearch] = {}
        if cfg.refine == "fit":
            self._build_fit_table()
            if self.mode != "file":
                for near in (True, False) if self.mode == "self" else (True,):
                    f = self._fit_f
                    self._search[near] = _ToneSearch(
                        f, self._columns(f, near), self.w_fit, cfg.multipath,
                        10 ** (cfg.max_multipath_db / 10), params.n_rx)
        # the searched Doppler rows are one run of bins: a slice reads them without a copy
        contiguous = bool(np.all(np.diff(self.cut_d) == 1))
        self._cut_rows = slice(int(self.cut_d[0]), int(self.cut_d[-1]) + 1) if contiguous \
            else self.cut_d
        self._n_train = len(self.train_d) * (self.k_noise + 1 - self.k_train_lo)
        # the CFAR's mean over the training cells of a map, as one product with its cells
        noise_w = np.zeros((params.n_chirps, self.k_keep))
        noise_w[self.train_d, self.k_train_lo: self.k_noise + 1] = 1.0 / self._n_train
        self._noise_w = noise_w.ravel()
        self.self_background = SelfBackground(params, cfg.self_background) \
            if self.mode == "self" else None
        # the last frames, for the difference reading (`_difference_reading`)
        self._recent: deque[np.ndarray] = deque(maxlen=cfg.self_background.motion_lag)

    def reset(self) -> None:
        """Forget what the self background learned (a new flight, another recording)."""
        if self.self_background is not None:
            self.self_background.reset()
        self._recent.clear()

    # -- the stages -------------------------------------------------------------------------

    def range_doppler(self, iq: np.ndarray) -> np.ndarray:
        """Power map (doppler, range bins 0..k_keep), Doppler centred (bin nc//2 is 0 m/s).

        With a calibration file, of the frame minus the calibration; otherwise of the frame
        as the detector of `process` sees it when no background is in use (near range
        projected out)."""
        if self.mode == "file":
            return self._power_map(iq - self.background)
        return self._maps(self._chirps(iq), near=True, far=False)[0]

    def _power_map(self, x: np.ndarray) -> np.ndarray:
        """The first release's map (FFTs), kept for the calibrated pipeline's bits."""
        spec = np.fft.fft(x * self.w_r, n=self.config.range_fft, axis=-1)[..., : self.k_keep]
        rd = np.fft.fft(spec * self.w_d[None, :, None], axis=1)
        # fftshift over Doppler: a permutation of the rows, after the sum over RX
        return (rd.real ** 2 + rd.imag ** 2).sum(axis=0)[self._shift_d]

    def _chirps(self, iq: np.ndarray) -> np.ndarray:
        """The frame as the matrix products of the uncalibrated path take it: (chirps, rx,
        samples), complex128 (a product of complex64 with complex128 misses BLAS), chirps
        first so that every product over chirps or samples is one 2-d matrix product."""
        return iq.transpose(1, 0, 2).astype(complex, order="C")

    def _maps(self, xc: np.ndarray, *, near: bool, far: bool,
              bg: np.ndarray | None = None) -> np.ndarray:
        """Power maps (maps, doppler, range bins 0..k_keep) of the chirps `xc` (`_chirps`):
        with the near range projected out of every chirp (when `near`), then of the chirps
        less `bg` (rx, samples; when `far`). The same maps as the FFTs of `_power_map` to
        rounding, in two matrix products for all of them: the range DFT (Hann window, the
        padded bins kept, and the near range's coefficients N^H W x as extra columns), and
        the Doppler DFT (Blackman window, rows in fftshift order). After them the weighted
        projection of the near range (`_build_near`) and the background come off the
        spectra: both are linear, and the background, the same in every chirp, is in the
        Doppler spectrum the outer product of the Doppler DFT of ones and its range DFT."""
        nc, rx, n = xc.shape
        k, m = self.k_keep, int(near) + int(far)
        spec = xc.reshape(nc * rx, n) @ self._dft_rn             # (nc rx, k + K)
        ds = (self._dft_d @ spec.reshape(nc, -1)).reshape(nc * rx, -1)   # (nc rx, k + K)
        buf = np.empty((m, nc, rx, k), complex)
        if near:
            out = buf[0].reshape(nc * rx, k)
            np.matmul(ds[:, k:], self._near_m, out=out)
            np.subtract(ds[:, :k], out, out=out)
        if far:
            out = buf[m - 1].reshape(nc * rx, k)
            if bg is None:
                out[...] = ds[:, :k]
            else:
                np.multiply(self._dft_d1, bg @ self._dft_rn[:, :k], out=buf[m - 1])
                np.subtract(ds[:, :k], out, out=out)
        # |.|^2 summed over RX: additions of whole slices (a sum over an inner axis of a
        # small array is several times slower)
        v = buf.view(np.float64)
        np.square(v, out=v)
        pm = v[:, :, 0]
        for r in range(1, rx):
            pm = pm + v[:, :, r]
        return pm[..., 0::2] + pm[..., 1::2]

    def process(self, iq: np.ndarray) -> Detection:
        p = self.params
        if iq.shape != (p.n_rx, p.n_chirps, p.n_samples):
            raise UserError(f"frame has shape {iq.shape}, expected "
                            f"({p.n_rx}, {p.n_chirps}, {p.n_samples})")
        if self.mode == "file":
            return self._process_file(iq)
        bg = self.self_background
        xc = self._chirps(iq)
        # the background's map is made with the frame's (it needs no reading of the frame)
        bgv = bg.value if bg is not None and bg.usable else None
        pms = self._maps(xc, near=True, far=bgv is not None, bg=bgv)
        found = self._detect(xc, pms, (True, False)[: len(pms)], (None, bgv))
        det, fit = found[0]
        if bg is None:
            det.background = "none"
            return det
        # what the background learns from: the frame less the floor of a valid reading that
        # needed no background (the floor it sees is all of the floor), or else the floor
        # the background's own fit found (what the background holds of it is not learned
        # again; `radar.background`)
        floor_model = self._chirp_mean_model(fit, det) if det.valid else None
        excess = math.nan
        xbar = (self._mean_c @ xc.reshape(p.n_chirps, -1)).reshape(p.n_rx, -1)  # (rx, n)
        if bgv is not None:
            det2, fit2 = found[1]
            if fit2 is None:
                # no reading to fit the floor out first (the map's peak may be the clutter
                # the background misses): the near range of the chirp mean against noise
                excess = self._near_excess_db(xbar - bgv)
            else:
                excess = fit2.near_excess_db
                if floor_model is None:
                    floor_model = self._chirp_mean_model(fit2, det2)
                # a background that no longer explains the near range vouches for nothing
                if det2.valid and not excess <= bg.config.reset_db:
                    det2.valid, det2.reason, det2.range = False, "mismatch", math.nan
                # nor one whose reading the frame alone contradicts (a floor it holds)
                if det2.valid and math.isfinite(det.estimate) and \
                        math.isfinite(det.range_sd) and abs(det2.estimate - det.estimate) > \
                        3 * math.hypot(det.range_sd, det2.range_sd):
                    det2.valid, det2.reason, det2.range = False, "mismatch", math.nan
            if det2.valid and (not det.valid or det2.range_sd <= det.range_sd):
                det, fit = det2, fit2
            elif not det.valid and det.reason in ("uncertain", "no_detection", "outside_gate"):
                det = det2                  # neither is valid: say why with the background
        noise_x = self._last_noise * self._noise_to_x
        c_ac = xbar @ self._near_ac_conj
        near_e = float(np.vdot(c_ac, c_ac).real) - noise_x / p.n_chirps * c_ac.size
        bg.observe(iq, noise_var=noise_x, floor_model=floor_model,
                   near_excess_db=excess, near_energy=near_e, xbar=xbar)
        # the difference of a floor that hardly moved is mostly the clutter's jitter and the
        # speckle's drift: only when the chirp mean changed by a good part of its near-range
        # energy (the background's change test, over the same frames)
        if not det.valid and self.config.difference_reading and bg.moved and \
                len(self._recent) == self._recent.maxlen:
            det3 = self._difference_reading(xc)
            if det3 is not None:
                det = det3
        self._recent.append(xc)            # a copy: the caller may reuse its buffer
        det.background = bg.state
        if not det.valid and det.reason == "uncertain" and not bg.usable:
            det.reason = "warming_up"
        return det

    def _difference_reading(self, xc: np.ndarray) -> Detection | None:
        """The floor read from the frame minus the one `motion_lag` frames before: the rigid
        clutter cancels (and with it whatever the background got wrong), a floor that turned
        its phase is left. Only a valid reading of a floor that moved less than
        `difference_max_shift` in between counts (the two frames then see it at one range);
        None otherwise. The map shown stays the frame's."""
        keep = self.last_map, self.last_noise, self._last_noise
        x = xc - self._recent[0]
        det, _ = self._detect(x, self._maps(x, near=False, far=True), (False,), (None,))[0]
        self.last_map, self.last_noise, self._last_noise = keep
        shift = abs(det.velocity) * self._recent.maxlen * self.params.frame_period
        return det if det.valid and shift <= self.config.difference_max_shift else None

    def _peak(self, pm: np.ndarray, noise: float, at: int | None = None
              ) -> tuple[int, int, float, float, str | None]:
        """The strongest cell in the gate's range bins and searched Doppler cells: (kd, kr,
        power, SNR in dB, the reason it is rejected or None); `at`: its index in them,
        when the caller found it."""
        n_r = self.k_hi + 1 - self.k_lo
        if at is None:
            at = int(pm[self._cut_rows, self.k_lo: self.k_hi + 1].argmax())
        i_d, i_r = divmod(at, n_r)
        kd, kr = int(self.cut_d[i_d]), int(self.k_lo + i_r)
        peak = float(pm[kd, kr])
        snr_db = 10 * math.log10(peak / noise) if noise > 0 and peak > 0 else -math.inf
        if not peak > self.alpha * noise:
            return kd, kr, peak, snr_db, "no_detection"
        # a maximum on the gate's edge that keeps rising outside belongs to something else
        if (kr == self.k_lo and kr > 0 and pm[kd, kr - 1] > peak) or (
                kr == self.k_hi and pm[kd, kr + 1] > peak):
            return kd, kr, peak, snr_db, "outside_gate"
        return kd, kr, peak, snr_db, None

    def _velocity(self, pm: np.ndarray, kd: int, kr: int, peak: float) -> float:
        nc = self.params.n_chirps
        if 0 < kd < nc - 1:      # the neighbours in one conversion
            lo, _, hi = pm[kd - 1: kd + 2, kr].tolist()
        else:
            lo, hi = pm[(kd - 1) % nc, kr], pm[(kd + 1) % nc, kr]
        dd = _parabolic(lo, peak, hi)
        return (kd - nc // 2 + dd) * self.dv

    def _coarse_frequency(self, pm: np.ndarray, kd: int, kr: int, peak: float) -> float | None:
        """The beat frequency of `refine` none or parabolic (and of bin 0); None when the
        caller fits it."""
        if self.config.refine == "none":
            return kr * self.bin_hz
        if self.config.refine == "parabolic" or kr == 0:
            return (kr + _parabolic(pm[kd, kr - 1] if kr else peak, peak, pm[kd, kr + 1])) \
                * self.bin_hz
        return None

    def _process_file(self, iq: np.ndarray) -> Detection:
        """The first release's pipeline with a calibration: output unchanged bit for bit."""
        p, cfg = self.params, self.config
        pm = self.range_doppler(iq)
        noise = self.noise_level(pm)
        self.last_map, self.last_noise = pm, noise
        kd, kr, peak, snr_db, rejected = self._peak(pm, noise)
        if rejected:
            return Detection(math.nan, math.nan, snr_db, False, rejected, kr, kd,
                             background="file")
        v = self._velocity(pm, kd, kr, peak)
        fit = None
        f = self._coarse_frequency(pm, kd, kr, peak)
        if f is None:
            # (wd_fit is w_d with a calibration: the y of the first release's fit)
            y = self._derotated(iq - self.background, v)
            f = self._fit_y(y, kr * self.bin_hz, (self._fit_f, self._fit_bh, self._fit_ginv))
            fit = self._quality(y, f, noise, False)
        r = float(p.range_of(f))
        if cfg.doppler_correction:
            r -= v * p.f0 / p.slope
        q = {} if fit is None else dict(range_sd=fit.range_sd, near_db=fit.near_db,
                                        residual_db=fit.residual_db)
        if not cfg.gate[0] <= r <= cfg.gate[1]:
            return Detection(math.nan, v, snr_db, False, "outside_gate", kr, kd,
                             background="file", estimate=r, **q)
        return Detection(r, v, snr_db, True, "ok", kr, kd, background="file", estimate=r, **q)

    def _detect(self, xc: np.ndarray, pms: np.ndarray, nears: tuple[bool, ...],
                bgs: tuple[np.ndarray | None, ...]) -> list[tuple[Detection, _Fit | None]]:
        """CFAR and velocity on each map `pms[i]` of the chirps `xc` (`_chirps`) less
        `bgs[i]` (with the near range projected out when `nears[i]`: `_maps`), then the fit
        to them (joint with the near-range subspace when `nears[i]`) and the validity of the
        reading; the maps' steps taken together where they are alike."""
        p, cfg = self.params, self.config
        m = len(nears)
        noises = (pms.reshape(m, -1) @ self._noise_w).tolist()
        self._last_noise = noises[-1]
        self.last_map, self.last_noise = pms[-1], noises[-1]   # for display
        at = pms[:, self._cut_rows, self.k_lo: self.k_hi + 1].reshape(m, -1).argmax(
            axis=1).tolist()
        out: list[Any] = []
        todo = []
        for i in range(m):
            kd, kr, peak, snr_db, rejected = self._peak(pms[i], noises[i], at[i])
            if rejected:
                out.append((Detection(math.nan, math.nan, snr_db, False, rejected, kr, kd),
                            None))
                continue
            v = self._velocity(pms[i], kd, kr, peak)
            f = self._coarse_frequency(pms[i], kd, kr, peak)
            out.append([kd, kr, snr_db, v, f, None, False])
            if f is None:
                todo.append(i)
        if todo:
            ys, sums = self._summed(xc, [out[i][3] for i in todo], [bgs[i] for i in todo])
            yr = _ToneSearch.real_form(ys)
            looks = [self._search[nears[i]].run(y, out[i][1] * self.bin_hz, wide=nears[i])
                     for y, i in zip(yr, todo)]
            args = ([look[0] for look in looks], [noises[i] for i in todo],
                    tuple(nears[i] for i in todo), [(look[1], look[2]) for look in looks])
            fits = self._quality_many(ys, *args) if self._batch_fit else [
                self._quality(y.T, f, nz, nr, sr) for y, f, nz, nr, sr in zip(ys, *args)]
            for i, fit, d, look in zip(todo, fits, sums, looks):
                fit.chirp_sum = d if self._wd_flat else None
                out[i][4:] = fit.f, fit, look[3]
        found = []
        for i in range(m):
            if isinstance(out[i], tuple):
                found.append(out[i])
                continue
            kd, kr, snr_db, v, f, fit, half = out[i]
            near = nears[i]
            r = f * C / self._two_slope                     # p.range_of(f), as Python floats
            if cfg.doppler_correction:
                r -= v * p.f0 / self._slope
            det = Detection(r, v, snr_db, True, "ok", kr, kd, estimate=r)
            if fit is not None:
                det.range_sd, det.near_db, det.residual_db = \
                    fit.range_sd, fit.near_db, fit.residual_db
            if not cfg.gate[0] <= r <= cfg.gate[1]:
                det.valid, det.reason = False, "outside_gate"
            elif fit is not None and not fit.range_sd <= (
                    cfg.max_range_sd if near else cfg.max_range_sd_background):
                det.valid, det.reason = False, "uncertain"
            elif fit is not None and not fit.residual_db <= cfg.max_residual_db:
                det.valid, det.reason = False, "mismatch"
            elif fit is not None and r < 2 * cfg.ambiguous_range and not fit.near_ac_db < (
                    cfg.max_near_db if near else cfg.max_near_db_background):
                # so much near-range energy may be a floor at r/2, and this its echo at 2R
                det.valid, det.reason = False, "uncertain"
            elif half and cfg.half_range_check:
                det.valid, det.reason = False, "uncertain"
            if not det.valid:
                det.range = math.nan
            found.append((det, fit))
        return found

    # -- the near-range subspace ------------------------------------------------------------

    def _build_near(self) -> None:
        """An orthonormal basis (n, K) of every tone 0..near_range (DC, gondola, envelope),
        and the weighted projection that removes it from a chirp."""
        cfg, p = self.config, self.params
        k = cfg.near_rank
        f_max = float(p.beat_frequency(cfg.near_range))
        tones = np.exp(2j * np.pi * np.outer(self._nn, np.linspace(0.0, f_max, 4 * k + 8))
                       / p.fs)
        u = np.linalg.svd(tones, full_matrices=False)[0][:, :k] if k else \
            np.zeros((p.n_samples, 0), complex)
        self._near = u                                           # (n, K)
        # the same subspace without its constant (DC) direction, orthonormal: no floor is DC
        if k:
            one = np.ones(p.n_samples) / math.sqrt(p.n_samples)
            rest = u - np.outer(one, one @ u)
            q, sv, _ = np.linalg.svd(rest, full_matrices=False)
            self._near_ac = np.ascontiguousarray(q[:, sv > 1e-6 * sv.max()])
        else:
            self._near_ac = np.zeros((p.n_samples, 0), complex)
        g = u.conj().T @ (self.w_r[:, None] * u)
        ginv = np.linalg.inv(g) if k else np.zeros((0, 0), complex)
        self._near_l = self.w_r[:, None] * u.conj()              # (n, K): x @ -> N^H W x
        self._near_r = ginv.T @ u.T                              # (K, n)
        # the same in the fit's weights, for the near-range energies of `_quality`
        w = self.w_fit
        self._near_g = u.conj().T @ (w[:, None] * u)
        self._near_ginv = np.linalg.inv(self._near_g) if k else np.zeros((0, 0), complex)
        # E[c^H G c] / sigma^2 of the projection c of white noise: tr(N^H W^2 N G^-1)
        self._near_noise = float(np.trace(
            (u.conj().T @ ((w * w)[:, None] * u)) @ self._near_ginv).real) if k else 1.0

    def _build_dft(self) -> None:
        """The matrices of `_maps`: range (n, k_keep + K) with the Hann window, then the
        near range's N^H W; the near range's share of the range bins (K, k_keep); Doppler
        (nc, nc) with the Blackman window, its rows in fftshift order."""
        p, nf = self.params, self.config.range_fft
        nc, k = p.n_chirps, self.k_keep
        self._shift_d = np.fft.fftshift(np.arange(nc))
        r = self.w_r[:, None] * np.exp(-2j * np.pi * np.outer(self._nn, np.arange(k)) / nf)
        self._dft_rn = np.ascontiguousarray(np.concatenate([r, self._near_l], axis=1))
        self._near_m = self._near_r @ r                           # (K, k)
        c = np.arange(nc)
        self._dft_d = self.w_d[None, :] * np.exp(-2j * np.pi * np.outer(self._shift_d, c) / nc)
        self._dft_d1 = self._dft_d.sum(axis=1)[:, None, None]     # the DFT of a constant

    # -- the fit ----------------------------------------------------------------------------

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
        self._fit_step = self.bin_hz / _FIT_OVERSAMPLE
        self._fit_f, self._fit_bh, self._fit_ginv = self._fit_table(near=False)

    def _columns(self, f: np.ndarray, near: bool) -> np.ndarray:
        """The fit's basis at frequencies `f`: (F, K, n)."""
        ph = np.exp(2j * np.pi * np.outer(f / self.params.fs, self._nn))     # (F, n)
        mp, dc = self.config.multipath, self.config.dc_term and not near
        k = 1 + mp + dc
        out = np.empty((len(f), k + (self._near.shape[1] if near else 0), len(self._nn)),
                       complex)
        out[:, 0] = ph
        if mp:
            np.multiply(ph, ph, out=out[:, 1])
        if dc:
            out[:, k - 1] = 1.0
        if near:
            out[:, k:] = self._near.T
        return out

    def _fit_table(self, near: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        f = np.arange(max(self.k_lo - 2, 0.5 / _FIT_OVERSAMPLE) * _FIT_OVERSAMPLE,
                      (self.k_hi + 2) * _FIT_OVERSAMPLE) * self._fit_step
        b = self._columns(f, near)                                      # (F, K, n)
        w = self.w_fit
        g = np.einsum("fkn,n,fln->fkl", b.conj(), w, b)
        # a small ridge keeps f -> 0 (where f, 2f and DC coincide) solvable
        g += _RIDGE * np.trace(g, axis1=1, axis2=2).real[:, None, None] * np.eye(b.shape[1])
        return f, np.ascontiguousarray(b.conj() * w), np.linalg.inv(g)

    def _summed(self, xc: np.ndarray, vs: list[float], bgs: list[np.ndarray | None]
                ) -> tuple[np.ndarray, list[complex]]:
        """The chirps `xc` (`_chirps`) less `bgs[i]` summed coherently after removing the
        Doppler of `vs[i]`: (len(vs), rx, n), each contiguous (`_derotated` of the
        uncalibrated path), and the sums of the derotations. A background is the same in
        every chirp: less its share, the sum of the weights times it."""
        derot = np.exp(np.multiply.outer([-2j * np.pi * (2 * v / self._wavelength)
                                          for v in vs], self._chirp_t))
        if not self._wd_flat:
            derot *= self.wd_fit
        nc, rx, n = xc.shape
        ys = (derot @ xc.reshape(nc, rx * n)).reshape(len(vs), rx, n)
        sums = [sum(d) for d in derot.tolist()]
        for y, d, bg in zip(ys, sums, bgs):
            if bg is not None:
                y -= d * bg
        return ys, sums

    def _derotated(self, x: np.ndarray, v: float) -> np.ndarray:
        """The chirps summed coherently after removing the Doppler of `v`: (n, rx), the
        first release's sum, bit for bit (the calibrated path)."""
        derot = self.wd_fit * np.exp(-2j * np.pi * (2 * v / self.params.wavelength) *
                                     self._chirp_t)
        return np.einsum("rcn,c->nr", x, derot)

    def _fit_y(self, y: np.ndarray, f_coarse: float,
               table: tuple[np.ndarray, np.ndarray, np.ndarray]) -> float:
        fgrid, bh, ginv = table
        i0 = int(round((f_coarse - fgrid[0]) / self._fit_step))
        lo = max(i0 - _FIT_OVERSAMPLE, 0)
        hi = min(i0 + _FIT_OVERSAMPLE + 1, len(fgrid))
        h = bh[lo:hi] @ y                                      # (F, K, rx)
        j = np.einsum("fkr,fkr->f", h.conj(), ginv[lo:hi] @ h).real
        i = int(np.argmax(j))
        off = _parabolic(j[i - 1], j[i], j[i + 1], log=False) if 0 < i < len(j) - 1 else 0.0
        return float(fgrid[lo + i] + off * self._fit_step)

    def _build_quality(self) -> None:
        """The layout of `_quality`'s Gram matrix, per fit (joint with the near range or not).

        Rows of `z` (m, n): the floor tones f, 2f (rows 0..nf-1, filled per call), the DC
        (without the near range, when `dc_term`), the near-range basis N (k), the floor
        tones' derivatives d/df (nf, per call), y (rx, per call), the near range but DC
        (k'). The fit's columns A are rows 0..n_a-1 (tones, then DC or N). `c` (m, 4 rx)
        holds the coefficients of the four vectors whose energies `_quality` needs, in
        groups of rx columns: the part rd of the floor's derivative the other columns
        cannot take, the floor A_f theta_f, the residual e = y - A theta, and y less the
        floor."""
        p, cfg = self.params, self.config
        n, rx, k = p.n_samples, p.n_rx, self._near.shape[1]
        nf = 2 if cfg.multipath else 1
        self._quality_layout: dict[bool, dict[str, Any]] = {}
        for near in (False, True):
            x = int(cfg.dc_term and not near)
            n_a = nf + x + (k if near else 0)
            d0 = nf + x + k
            y0 = d0 + nf
            c0 = y0 + rx
            k_ac = self._near_ac.shape[1]
            z = np.zeros((c0 + k_ac, n), complex)
            if x:
                z[nf] = 1.0
            z[nf + x: d0] = self._near.T
            z[c0:] = self._near_ac.T
            c = np.zeros((len(z), 4 * rx), complex)
            eye = np.eye(rx)
            c[y0: c0, 2 * rx: 3 * rx] = eye              # e = y - A theta
            c[y0: c0, 3 * rx:] = eye                     # rest = y - A_f theta_f
            # the trace of A^H W A: unit tones, then the fixed columns (the same at every f)
            g_trace = nf * self._sw + float((self.w_fit * np.abs(z[nf:n_a]) ** 2).sum())
            self._quality_layout[near] = dict(
                z=z, c=c, nf=nf, n_a=n_a, n=slice(nf + x, d0), d=slice(d0, y0),
                y=slice(y0, c0), ac=slice(c0, None), ridge=_RIDGE * g_trace * np.eye(n_a))
        w = self.w_fit
        self._w_flat = bool(np.all(w == 1.0))
        self._wd_sum = self.wd_fit.sum()
        self._near_ac_conj = self._near_ac.conj()
        self._w2_share = float((w * w).sum() / w.sum())
        self._dn = 2j * np.pi * self._nn / p.fs
        self._dn2 = 2 * self._dn
        # `_quality_many`: flat weights, and the same rows of z with and without the near
        # range in the fit (no DC column); the tones' sample indices and derivatives' factors
        self._batch_fit = self._w_flat and not cfg.dc_term
        self._tone_n = np.stack([self._nn, 2 * self._nn])[:nf]
        self._dn_tones = np.stack([self._dn, self._dn2])[:nf]
        self._batch: dict[tuple[bool, ...], dict[str, Any]] = {}
        for nears in ((True,), (False,), (True, False)):
            lays = [self._quality_layout[near] for near in nears]
            m, na = len(nears), nf + k
            z = np.stack([lay["z"] for lay in lays])
            # G of a fit without the near range in the fit: its N block the identity and
            # apart, and no N rows on the right: the same solution, tr G^-1 + K
            gmask = np.ones((m, na, na))
            gadd = np.zeros((m, na, na), complex)
            # (the derivatives' columns negated: the solve gives -P, whose product with
            # theta_f is rd's share of A as it is)
            rmask = np.ones((m, na, nf + rx))
            rmask[:, :, :nf] = -1.0
            for i, (near, lay) in enumerate(zip(nears, lays)):
                gadd[i, : lay["n_a"], : lay["n_a"]] = lay["ridge"]
                if not near:
                    gmask[i, nf:] = gmask[i, :, nf:] = 0.0
                    gadd[i, nf:, nf:] = np.eye(k)
                    rmask[i, nf:] = 0.0
            rhs = np.zeros((m, na, nf + rx + na), complex)
            rhs[:, :, nf + rx:] = np.eye(na)
            # the energies from pq (rows, 16 rx): per real column of c, c o Hc and |Hc|^2:
            # curv, e_floor, res (c o Hc, all rows), e_near_res, e_near (|Hc|^2 over the
            # near rows) and e_near_ac (over the near-AC rows), one column each
            n_z = len(lays[0]["z"])
            sums = np.zeros((n_z, 16 * rx, 6))
            for j, (rows, cols) in enumerate([
                    (slice(None), slice(0, 2 * rx)), (slice(None), slice(2 * rx, 4 * rx)),
                    (slice(None), slice(4 * rx, 6 * rx)), (lays[0]["n"], slice(12 * rx, 14 * rx)),
                    (lays[0]["n"], slice(14 * rx, 16 * rx)),
                    (lays[0]["ac"], slice(14 * rx, 16 * rx))]):
                sums[rows, cols, j] = 1.0
            # e and y - floor negated (their energies are the same): y's rows -I, so that
            # their coefficients are theta and theta_f as the solve gives them
            c = np.stack([lay["c"] for lay in lays])
            c[:, lays[0]["y"], 2 * rx:] *= -1
            self._batch[nears] = dict(
                z=z, zc=np.empty_like(z), c=c,
                gmask=gmask, gadd=gadd, rmask=rmask, rhs=rhs,
                tr_pad=[0.0 if near else float(k) for near in nears],
                r=[float(lay["ridge"][0, 0].real) for lay in lays],
                n_a=[lay["n_a"] for lay in lays], sums=sums.reshape(-1, 6),
                na=na,
                pq=np.empty((m, len(lays[0]["z"]), 16 * rx)))

    def _quality(self, y: np.ndarray, f: float, noise: float, near: bool,
                 search: tuple[tuple[np.ndarray, np.ndarray], float] | None = None
                 ) -> _Fit:
        """Refit at `f`: the floor's amplitude, the predicted range sd, near-range energy and
        residual (module docstring, step 6). The sd is the larger of the curvature's and a
        third of the half-width of the region within 3 sd of the best criterion, among the
        points `search` looked at, with or without the multipath rule, and `f` (a plateau,
        or a second maximum nearly as good, is no sharp maximum).

        Every energy and projection is a quadratic form in one Gram matrix Z^H W Z of the
        basis, its derivative, y and the near range (`_build_quality`): a few small matrix
        products per frame, whatever the length of a chirp."""
        p, lay = self.params, self._quality_layout[near]
        z, c, nf, n_a, rx = lay["z"], lay["c"], lay["nf"], lay["n_a"], p.n_rx
        w = self.w_fit
        np.exp((2j * np.pi * f / p.fs) * self._nn, out=z[0])
        if nf == 2:
            np.multiply(z[0], z[0], out=z[1])
        sd_ = lay["d"].start
        np.multiply(self._dn, z[0], out=z[sd_])
        if nf == 2:
            np.multiply(self._dn2, z[1], out=z[sd_ + 1])
        z[lay["y"]] = y.T
        zc = z.conj()
        if self._w_flat:
            h = h2 = h0 = zc @ z.T                       # (m, m): Z^H W Z
        else:
            zw = z * w
            h = zc @ zw.T
            h2 = zw.conj() @ zw.T                       # Z^H W^2 Z
            h0 = zc @ z.T                               # Z^H Z
        g = h[:n_a, :n_a] + lay["ridge"]
        ginv = np.linalg.inv(g)
        # [P | theta] = G^-1 A^H W [D | y]: D and y are adjacent rows
        pt = ginv @ h[:n_a, lay["d"].start: lay["y"].stop]
        theta = pt[:, nf:]                                            # (K, rx)
        tf = theta[:nf]
        c[lay["d"], :rx] = tf
        c[:n_a, :rx] = -(pt[:, :nf] @ tf)
        c[:nf, rx: 2 * rx] = tf
        c[:n_a, 2 * rx: 3 * rx] = -theta
        c[:nf, 3 * rx:] = -tf
        hc = h @ c
        # curv = |rd|_W^2, e_floor = |floor|_W^2, res = |e|_W^2
        curv, e_floor, res, _ = (c.conj() * hc).real.reshape(-1, 4, rx).sum(axis=(0, 2)).tolist()
        if self._w_flat:
            spread, e_floor_raw, hc0 = curv, e_floor, hc
        else:
            crd, cf = c[:, :rx], c[:, rx: 2 * rx]
            spread = float((crd.conj() * (h2 @ crd)).real.sum())
            hc0 = h0 @ c
            e_floor_raw = float((cf.conj() * hc0[:, rx: 2 * rx]).real.sum())
        # noise variance per sample of y, per RX, from the CFAR training mean
        sigma2 = noise * self._noise_to_y if noise > 0 else math.inf
        dof = self._sw - float((ginv * h2[:n_a, :n_a].T).real.sum())
        ratio = res / (sigma2 * p.n_rx * max(dof, 1e-9))
        var_f = sigma2 * max(ratio, 1.0) * spread / (2 * curv * curv) if curv > 0 else math.inf
        sd_f = math.sqrt(var_f)
        if search:
            sd_f = max(sd_f, self._search_half(search, f, sigma2 * max(ratio, 1.0)) / 3)
        sd = float(p.range_of(sd_f)) if math.isfinite(sd_f) else math.inf
        # near-range energy not explained by the floor (clutter left), re the floor's energy
        if self._near.shape[1]:
            # N^H W e and N^H W (y - floor); their energies in the subspace
            nw = hc[lay["n"], 2 * rx:]
            e_near_res, e_near = (nw.conj() * (self._near_ginv @ nw)).real.reshape(
                -1, 2, rx).sum(axis=(0, 2)).tolist()
            c_ac = hc0[lay["ac"], 3 * rx:]
            e_near_ac = float((c_ac.conj() * c_ac).real.sum())
            excess = e_near_res / (sigma2 * p.n_rx * self._near_noise)
        else:
            e_near, e_near_ac, excess = 0.0, 0.0, 0.0
        floor = tf.T @ z[:nf]                                           # (rx, n)
        return _Fit(f, y, sd, _db(e_near / e_floor) if e_floor > 0 else math.inf,
                    _db(ratio), floor, _db(excess),
                    _db(e_near_ac / e_floor_raw) if e_floor_raw > 0 else math.inf)

    def _quality_many(self, ys: np.ndarray, fs: list[float], noises: list[float],
                      nears: tuple[bool, ...],
                      searches: list[tuple[tuple[np.ndarray, np.ndarray], float]]
                      ) -> list[_Fit]:
        """`_quality` of several fits at once (y (rx, n) each; flat weights, no DC column:
        the uncalibrated path's default), the same quantities to rounding in fewer, larger
        steps (tests/radar/test_fast_path.py holds them equal). All fits' systems G = A^H A
        + ridge are solved in one batched solve, a fit without the near range padded with
        an identity block apart (a closed form through the Schur complement of the tones'
        block, the near range's block being a constant, takes more numpy calls than the one
        solve and is slower here). Every energy is a column sum of conj(c) o (H c) or of
        |H c|^2 over some rows of the Gram matrix H: one product with a row selector."""
        p, b = self.params, self._batch[nears]
        rx, lay = p.n_rx, self._quality_layout[nears[0]]
        nf, m = len(self._tone_n), len(nears)
        d0, y0, na = lay["d"].start, lay["y"].start, b["na"]
        z, c = b["z"], b["c"]
        # the tones f and 2f (its square: half the complex exponentials)
        np.exp(np.multiply.outer([2j * np.pi * f / p.fs for f in fs], self._nn), out=z[:, 0])
        if nf == 2:
            np.multiply(z[:, 0], z[:, 0], out=z[:, 1])
        np.multiply(self._dn_tones, z[:, :nf], out=z[:, d0: d0 + nf])     # d/df
        z[:, y0: y0 + rx] = ys
        h = np.conjugate(z, out=b["zc"]) @ z.transpose(0, 2, 1)           # Z^H Z
        # [-P | theta | G^-1] = G^-1 [-A^H D | A^H y | I], all fits in one solve: a fit
        # without the near range has it as an identity block, apart (`_build_quality`)
        rhs = b["rhs"]
        np.multiply(h[:, :na, d0: y0 + rx], b["rmask"], out=rhs[:, :, : nf + rx])
        sol = np.linalg.solve(h[:, :na, :na] * b["gmask"] + b["gadd"], rhs)
        tr_g = sol[:, :, nf + rx:].trace(axis1=1, axis2=2).real.tolist()
        theta = sol[:, :, nf: nf + rx]                                    # (m, K, rx)
        tf = theta[:, :nf]
        # the columns of c (`_build_quality`): rd = D theta_f - A P theta_f, the floor,
        # -e = A theta - y and -(y - floor) (signs that leave every energy as it is)
        c[:, d0: d0 + nf, :rx] = tf
        np.matmul(sol[:, :, :nf], tf, out=c[:, :na, :rx])                # -P theta_f
        c[:, :nf, rx: 2 * rx] = tf
        c[:, :na, 2 * rx: 3 * rx] = theta
        c[:, :nf, 3 * rx:] = tf
        hc = h @ c
        # per real column of c: sum over rows of c o Hc (all rows), |Hc|^2 (near, near-AC)
        hv, pq = hc.view(np.float64), b["pq"]
        np.multiply(c.view(np.float64), hv, out=pq[:, :, : 8 * rx])
        np.multiply(hv, hv, out=pq[:, :, 8 * rx:])
        sums = (pq.reshape(m, -1) @ b["sums"]).tolist()
        floors = tf.transpose(0, 2, 1) @ z[:, :nf]                      # (m, rx, n)
        fits = []
        for i in range(m):
            curv, e_floor, res, e_near_res, e_near, e_near_ac = sums[i]
            # noise variance per sample of y, per RX, from the CFAR training mean
            noise = noises[i]
            sigma2 = noise * self._noise_to_y if noise > 0 else math.inf
            dof = self._sw - b["n_a"][i] + b["r"][i] * (tr_g[i] - b["tr_pad"][i])
            ratio = res / (sigma2 * rx * max(dof, 1e-9))
            var_f = sigma2 * max(ratio, 1.0) / (2 * curv) if curv > 0 else math.inf
            sd_f = math.sqrt(var_f)
            if searches[i]:
                sd_f = max(sd_f, self._search_half(searches[i], fs[i],
                                                   sigma2 * max(ratio, 1.0)) / 3)
            sd = sd_f * C / self._two_slope if math.isfinite(sd_f) else math.inf
            excess = e_near_res / (sigma2 * rx * self._near_noise) if self._near.shape[1] \
                else 0.0
            fits.append(_Fit(fs[i], ys[i], sd, _db(e_near / e_floor) if e_floor > 0 else
                             math.inf, _db(ratio), floors[i], _db(excess),
                             _db(e_near_ac / e_floor) if e_floor > 0 else math.inf))
        return fits

    def _search_half(self, search: tuple[tuple[np.ndarray, np.ndarray], float], f: float,
                     s2: float) -> float:
        """Half the width of the region within 3 sd of the best criterion among the points
        the search looked at (and `f`), `s2` the noise variance the residual says."""
        # 3 sd of one parameter: the criterion drops by 9/2 sigma^2 (rect weights)
        (fq, jq), best = search
        sel = jq >= best - 4.5 * s2 * self._w2_share
        # the extremes of the frequencies selected, without a copy of them (inf: none)
        lo = float(np.minimum.reduce(fq, where=sel, initial=math.inf))
        if lo < math.inf:
            hi = float(np.maximum.reduce(fq, where=sel, initial=-math.inf))
            return 0.5 * (max(f, hi) - min(f, lo) + self._fit_step)
        return 0.5 * self._fit_step

    def _near_excess_db(self, xbar: np.ndarray) -> float:
        """Energy of a chirp mean (rx, samples) in the near-range subspace re its noise, dB."""
        if not self._near.shape[1] or not self._last_noise > 0:
            return math.nan
        p, w = self.params, self.w_fit
        xbar = xbar.T                                                 # (n, rx)
        c = self._near_ginv @ (self._near.conj().T @ (w[:, None] * xbar))
        e = float(np.einsum("kr,kl,lr->", c.conj(), self._near_g, c).real)
        sigma2 = self._last_noise * self._noise_to_x / p.n_chirps
        return _db(e / (sigma2 * p.n_rx * self._near_noise))

    def _chirp_mean_model(self, fit: _Fit | None, det: Detection) -> np.ndarray | None:
        """The fitted floor + multipath as it appears in the chirp mean: (rx, n)."""
        if fit is None or fit.floor_model is None:
            return None
        # y sums w_d * derotated chirps: a steady tone a*b becomes a*b*sum(w_d)
        if fit.chirp_sum is not None:     # flat w_d: the chirps' phases, conjugated
            gain = fit.chirp_sum.conjugate() / self.params.n_chirps / self._wd_sum
        else:
            ph = np.exp(2j * np.pi * (2 * det.velocity / self.params.wavelength) *
                        self._chirp_t)
            gain = ph.mean() / self._wd_sum
        return fit.floor_model * gain


class _ToneSearch:
    """The fit's criterion J(f) = max over the amplitudes of the weighted energy the basis
    at f explains (less the share of the columns that do not depend on f: the same at every
    f), on the fine grid `f` (F,), with every basis (F, K, n) orthonormalised once: a frame
    costs one matrix product per looked-at stretch of the grid.

    Rules of the search: grid points whose multipath amplitude would exceed the floor's are
    out (a floor at short range is otherwise as well "explained" as a floor elsewhere plus a
    strong echo at twice that); `wide` looks from the grid's start to a padded bin above
    `f_coarse` (with the near range projected out of the map, the map's peak lies above the
    floor), first at every `_COARSE_STEP`-th point, then around the best one."""

    def __init__(self, f: np.ndarray, basis: np.ndarray, w: np.ndarray,
                 multipath: bool, mp_max: float = 1.0, rx: int = 2) -> None:
        # the tones f (and 2f) are the basis' first columns; the others (DC, near range) are
        # the same at every f. Ordered last, they make J = |L^-1 h|^2 a constant (the fixed
        # columns' share, which the search needs not) plus the floor tones' rows of L^-1
        nt = 2 if multipath else 1
        basis = np.concatenate([basis[:, nt:], basis[:, :nt]], axis=1)
        g = np.einsum("fkn,n,fln->fkl", basis.conj(), w, basis)
        g += _RIDGE * np.trace(g, axis1=1, axis2=2).real[:, None, None] * np.eye(basis.shape[1])
        linv = np.linalg.inv(np.linalg.cholesky(g))            # G = L L^H
        self.f, self.f_start = f, float(f[0])
        self._n, self._f_list = len(f), f.tolist()
        self.f_coarse = f[::_COARSE_STEP]
        self._fc_list = self.f_coarse.tolist()
        self.step = float(f[1] - f[0])
        self._coarse_step = _COARSE_STEP * self.step
        self.half_tolerance = _FIT_OVERSAMPLE * self.step      # one padded range bin
        self.mp_max = mp_max
        q = (linv @ (basis.conj() * w))[:, -nt:]                # (F, nt, n): J = c + |q y|^2
        self.multipath = multipath
        if multipath:
            # the amplitudes theta = G^-1 h = L^-H (L^-1 h): L^-H is upper triangular, so
            # the floor tones' amplitudes take only their own rows of L^-1 h: the floor's is
            # one more row of q, the echo's |r11|^2 times the 2f row's energy. The rule
            # (echo |r11|^2 |q1 y|^2 / mp_max above the floor's |floor y|^2) is read as
            # |q1 y|^2 > |floor y|^2 / mp_w: the floor's row is scaled by mp_w^-1/2
            r = np.swapaxes(linv.conj(), 1, 2)[:, -nt:, -nt:]
            floor_row = r[:, 0, 0, None] * q[:, 0] + r[:, 0, 1, None] * q[:, 1]
            mp_w = np.abs(r[:, 1, 1]) ** 2 / mp_max
            q = np.concatenate([q, (floor_row / np.sqrt(mp_w)[:, None])[:, None]], axis=1)
        self.rows = q.shape[1]
        # q y in real arithmetic, q's rows as reals [Re q_0, Im q_0, Re q_1, ...] times
        # [conj(y) | i conj(y)] as reals (2n, 2 rx): [Re(q y) | Im(q y)] (a complex product
        # with two columns is several times slower in BLAS than this real one, and one
        # with two real columns, or a transposed one, slower than with four)
        n = q.shape[2]
        q = np.ascontiguousarray(q)
        self.q = q.view(np.float64).reshape(-1, 2 * n)
        self.q_coarse = np.ascontiguousarray(q[::_COARSE_STEP]).view(np.float64).reshape(
            -1, 2 * n)
        # |q y|^2 summed per grid point: J = |q0 y|^2 + |q1 y|^2 and, with the multipath,
        # the rule's |q1 y|^2 - |floor y|^2 / mp_w (> 0: out)
        per = 2 * rx
        # the columns: J; the multipath rule (> 0: ruled out); the echo's row alone (so that
        # the floor's, scaled by the rule, is the echo's less the rule's)
        sums = np.zeros((self.rows * per, 3 if multipath else 1))
        sums[: min(self.rows, 2) * per, 0] = 1.0
        if multipath:
            sums[per: 2 * per, 1] = 1.0
            sums[2 * per:, 1] = -1.0
            sums[per: 2 * per, 2] = 1.0
        self._sums = sums

    @staticmethod
    def real_form(ys: np.ndarray) -> np.ndarray:
        """The frames' y (m, rx, n) as the searches take them: [conj(y) | i conj(y)] as
        reals, (m, 2n, 2 rx) each contiguous."""
        m, rx, n = ys.shape
        y2 = np.conjugate(ys)[:, None] * _ONE_I                        # (m, 2, rx, n)
        return np.ascontiguousarray(y2.view(np.float64).reshape(m, 2 * rx, 2 * n)
                                    .transpose(0, 2, 1))

    def _crit(self, q: np.ndarray, lo: int, hi: int, y: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """J on grid points lo..hi of `q` (the fine grid or every `_COARSE_STEP`-th of it):
        the criterion with the multipath rule applied (-inf where it fails), and without;
        and the sums (`_sums`' columns: J, the rule, the echo's row).
        `y`: the real form (2n, 2 rx) of the frame's (rx, n) (`run`)."""
        v = q[lo * self.rows: hi * self.rows] @ y            # (F rows, 2rx): Re, Im
        e = np.square(v, out=v).reshape(hi - lo, -1) @ self._sums
        if not self.multipath:
            return e[:, 0], e[:, 0], e
        return np.where(e[:, 1] > 0, -np.inf, e[:, 0]), e[:, 0], e

    def run(self, y: np.ndarray, f_coarse: float, wide: bool
            ) -> tuple[float, tuple[np.ndarray, np.ndarray], float, bool]:
        """The best frequency for `y` (its `real_form`), the frequencies looked at and J
        there (without the multipath rule where it ruled a point out; two arrays), the
        best J, and whether a wide search saw a better point at half the frequency that the
        multipath rule ruled out (the best may be the echo of a floor there)."""
        n = self._n
        i0 = int(round((f_coarse - self.f_start) / self.step))
        looked = []
        top = 0
        if wide:
            top = -(-min(i0 + _FIT_OVERSAMPLE + 1, n) // _COARSE_STEP)
            jc, _, ec = self._crit(self.q_coarse, 0, top, y)
            looked.append((self.f_coarse[:top], jc))
            i0 = int(jc.argmax()) * _COARSE_STEP
            half = _COARSE_STEP + 1
        else:
            half = _FIT_OVERSAMPLE
        for _ in range(_CLIMBS):
            lo, hi = max(i0 - half, 0), min(i0 + half + 1, n)
            j, j_all, _ = self._crit(self.q, lo, hi, y)
            i = int(j.argmax())
            # a maximum on the window's edge is no maximum: look again around it
            unresolved = (i == 0 and lo > 0) or (i == hi - lo - 1 and hi < n)
            if not unresolved:
                break
            i0, half = lo + i, _FIT_OVERSAMPLE
        looked.append((self.f[lo:hi], j))
        if unresolved:
            looked.append((self.f[[0, -1]], np.full(2, np.inf)))    # unresolved: no sd

        # the best plausible point next to an implausible better one: the data would rather
        # have a floor elsewhere with a strong echo; that is no measurement of the floor
        # (the point and its neighbours as Python floats: one conversion each)
        a = max(i - 1, 0)
        jw, jaw = j[a: i + 2].tolist(), j_all[a: i + 2].tolist()
        ji = jw[i - a]
        last = i == hi - lo - 1
        jl = jw[0] if i > 0 else math.nan
        jr = math.nan if last else jw[i - a + 1]
        edge = (i > 0 and jaw[0] > ji and not math.isfinite(jl)) or (
            not last and jaw[i - a + 1] > ji and not math.isfinite(jr))
        if edge:
            looked.append((self.f[lo:hi], np.where(np.isfinite(j), j, j_all)))
        off = _parabolic(jl, ji, jr, log=False) if math.isfinite(jl + jr) else 0.0
        fq, jq = (np.concatenate(x) for x in zip(*looked)) if len(looked) > 1 else looked[0]
        f_best = self._f_list[lo + i] + off * self.step
        # a floor at half the range that would explain the frame better but for the
        # multipath rule (the near range takes part of a floor within a resolution cell of it,
        # so its echo can look the stronger): the best point may be that echo, at 2R
        half = False
        # (a floor there at least as strong as `_HALF_FLOOR` re its echo: a floor at f alone
        # is also explained by noise at f/2 with the floor as its "echo", as well as by f)
        if top and self.multipath and math.isfinite(f_best):
            # the coarse points within half_tolerance of f_best / 2 (a run of them: the
            # grid is regular; a point more on each side, the test decides), in Python
            fh, tol = f_best / 2, self.half_tolerance
            c0 = max(int((fh - tol - self.f_start) / self._coarse_step) - 1, 0)
            c1 = min(int((fh + tol - self.f_start) / self._coarse_step) + 2, top)
            if c0 < c1:
                lim = _HALF_FLOOR * self.mp_max
                for fc, jc_i, (e0, e1, e2) in zip(self._fc_list[c0:c1], jc[c0:c1].tolist(),
                                                  ec[c0:c1].tolist()):
                    # the floor's squared amplitude re its echo's: (echo - rule) / echo / mp_max
                    if not math.isfinite(jc_i) and abs(fc - fh) <= tol and e0 > ji and \
                            e2 - e1 > lim * e2:
                        half = True
                        break
        return f_best, (fq, jq), ji, half


def _tukey(n: int, taper: float) -> np.ndarray:
    """Tukey window of `n` points: flat, with cosine tapers over `taper` of it (1: Hann)."""
    if taper <= 0:
        return np.ones(n)
    if taper >= 1:
        return np.hanning(n + 2)[1:-1]
    x = (np.arange(n) + 1) / (n + 1)
    w = np.ones(n)
    edge = x < taper / 2
    w[edge] = 0.5 * (1 - np.cos(2 * np.pi * x[edge] / taper))
    edge = x > 1 - taper / 2
    w[edge] = 0.5 * (1 - np.cos(2 * np.pi * (1 - x[edge]) / taper))
    return w


def _db(x: float) -> float:
    return 10 * math.log10(x) if x > 0 else -math.inf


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
        "range_sd": np.array([d.range_sd for d in dets]),
        "near_db": np.array([d.near_db for d in dets]),
        "residual_db": np.array([d.residual_db for d in dets]),
        "background": np.array([d.background for d in dets]),
    }
