"""Position2Go frame simulator: the floor as an extended target, plus what spoils it.

Signal model of one scatterer at range r(t) (beat convention of FORMATS.md):

    x[rx, c, n] = a * exp(j 2 pi (2 S r t_n / c0 + 2 f0 r / c0) + j phi_rx)

with fast time t_n = n / fs, chirp slope S = bandwidth / chirp_time and r(t) = r + v tau, where
tau runs over the whole frame (chirp c starts (c - (C-1)/2) prt from the frame's centre time),
so the mean range over a frame is the truth of that frame and Doppler falls out of the phase.

The scene:
- floor: `n_scatterers` random-phase scatterers over the footprint; polar angles are Rayleigh
  with `footprint_deg` (the two-way beam weighted by quasi-specular backscatter of an indoor
  floor), at range h / cos(theta), with per-RX phase from a half-wavelength baseline plus a fixed
  per-RX hardware phase. With `floor_memory` 0 (the default) every frame draws a new floor;
  with `floor_memory` rho > 0 the scatterers are drawn once and their amplitudes change as
  a_k <- rho a_k + sqrt(1 - rho^2) new_k per frame (slow horizontal drift), so that a blimp
  hovering still sees a floor that keeps its phase, as a real one does;
- the floor's power per complex sample is exactly `snr_db + floor_db` above the complex noise
  variance (realised power over the frame, so speckle fading does not blur what the SNR
  means; `floor_db` is the floor's reflectivity re nominal, clutter levels stay re nominal);
  with `snr_ref_range` set, this holds at that range and the power falls as 1/R^2 (a flat
  floor behaves like an image source);
- multipath: a second echo at 2R (floor -> gondola/envelope -> floor), `multipath_db` below the
  floor, moving at 2v;
- near clutter: fixed scatterers that move with the sensor (gondola, envelope), each at
  `clutter` (range m, level dB re the nominal floor return), with a small per-frame jitter
  (`clutter_jitter`, relative complex rms) so that a calibration is never exact;
- a DC offset per RX (`dc_codes`), thermal noise (`noise_codes` rms per I and Q), and a
  12-bit ADC (rounding, clipping at the rails, mid-scale removed).

`random_scene(seed)` draws the scene of one recording (issue 16): the gondola's clutter at a
random range 3-15 cm and strength -12..0 dB, a second clutter tone (the envelope and frame) at
15-35 cm and 6-18 dB below the first, the floor's reflectivity +-6 dB, a persistent floor.
`Scene()` itself keeps the fixed scene of the first benchmarks (8 cm at 0 dB, 22 cm at -12 dB,
a new floor every frame), so that figures made with it stay reproducible.

Uses numpy only, so it can also stand in for the sensor (`SimulatedRadar`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from nbcore.errors import UserError
from radar.frames import C, Frame, RadarParams, Recording


@dataclass(frozen=True)
class Scene:
    """Everything about the simulated world except the blimp's trajectory."""

    snr_db: float = 0.0                  # floor power per complex ADC sample / noise variance
    snr_ref_range: float | None = None   # None: snr_db holds at every range
    n_scatterers: int = 64
    footprint_deg: float = 3.0           # rms polar angle of the floor's scatterers
    multipath_db: float | None = -12.0   # echo at 2R re the floor; None: off
    clutter: tuple[tuple[float, float], ...] = ((0.08, 0.0), (0.22, -12.0))
    clutter_jitter: float = 0.02
    dc_codes: float = 20.0               # |DC offset| per RX, ADC codes
    noise_codes: float = 3.0             # thermal noise rms per I and per Q, ADC codes
    adc: bool = True                     # quantize to `adc_bits` and clip
    floor: bool = True                   # False: a calibration scene (nothing in view)
    hardware_seed: int = 0               # fixes DC, RX phases, clutter phases
    floor_db: float = 0.0                # floor reflectivity re nominal (clutter stays put)
    floor_memory: float = 0.0            # per-frame correlation of the floor's scatterers

    def without_floor(self) -> Scene:
        return replace(self, floor=False)


#: what `random_scene` draws, per recording (documented in FORMATS.md)
CLUTTER_RANGE = (0.03, 0.15)      # m, the gondola's reflection
CLUTTER_DB = (-12.0, 0.0)         # dB re the nominal floor return
CLUTTER2_RANGE = (0.15, 0.35)     # m, envelope and frame
CLUTTER2_BELOW = (6.0, 18.0)      # dB below the first tone
FLOOR_DB = (-6.0, 6.0)            # floor reflectivity re nominal
FLOOR_MEMORY = 0.98               # speckle decorrelates over ~50 frames (7.5 s) of drift


def random_scene(seed: int, **fixed: object) -> Scene:
    """The scene of one recording, drawn from `seed` (ranges and levels above); `fixed`
    overrides any field (e.g. `snr_db`, `multipath_db`) after the draw."""
    rng = np.random.default_rng([int(seed), 0xC1A7])
    r1, db1 = rng.uniform(*CLUTTER_RANGE), rng.uniform(*CLUTTER_DB)
    r2, db2 = rng.uniform(*CLUTTER2_RANGE), db1 - rng.uniform(*CLUTTER2_BELOW)
    drawn: dict[str, object] = dict(
        clutter=((float(r1), float(db1)), (float(r2), float(db2))),
        floor_db=float(rng.uniform(*FLOOR_DB)), floor_memory=FLOOR_MEMORY,
        hardware_seed=int(rng.integers(2**31)))
    drawn.update(fixed)
    return Scene(**drawn)  # type: ignore[arg-type]


@dataclass(frozen=True)
class _Hardware:
    dc: np.ndarray          # (rx,) complex
    rx_phase: np.ndarray    # (rx,) rad
    clutter: np.ndarray     # (k,) complex amplitude re unit floor amplitude
    clutter_r: np.ndarray   # (k,) m


def _hardware(params: RadarParams, scene: Scene) -> _Hardware:
    rng = np.random.default_rng([scene.hardware_seed, 0x5EED])
    dc = scene.dc_codes * np.exp(2j * np.pi * rng.random(params.n_rx))
    rx_phase = np.concatenate([[0.0], rng.uniform(-np.pi, np.pi, params.n_rx - 1)])
    cl = np.array(scene.clutter, dtype=float).reshape(-1, 2)
    amp = 10 ** (cl[:, 1] / 20) * np.exp(2j * np.pi * rng.random(len(cl)))
    return _Hardware(dc, rx_phase, amp, cl[:, 0])


class FrameSimulator:
    """Makes frames of one scene; `frame(r, v, rng)` is one (rx, chirps, samples) frame."""

    def __init__(self, params: RadarParams, scene: Scene) -> None:
        if scene.n_scatterers < 1:
            raise UserError("the floor needs at least one scatterer")
        if scene.noise_codes <= 0:
            raise UserError("noise_codes must be positive")
        self.params = params
        self.scene = scene
        self.hw = _hardware(params, scene)
        p = params
        self.t_n = np.arange(p.n_samples) / p.fs
        c_idx = np.arange(p.n_chirps) - (p.n_chirps - 1) / 2
        # time of each sample from the frame's centre: the mean range is the frame's truth
        self.tau = c_idx[:, None] * p.prt + self.t_n[None, :] - p.chirp_time / 2
        self.k_fast = 2 * np.pi * 2 * p.slope / C * self.t_n      # rad/m per sample
        self.k_carrier = 2 * np.pi * 2 * p.f0 / C                 # rad/m
        self.noise_var = 2 * scene.noise_codes ** 2               # complex noise variance
        self.rx_pos = np.arange(p.n_rx) * p.wavelength / 2
        if not 0.0 <= scene.floor_memory < 1.0:
            raise UserError(f"floor_memory must lie in [0, 1), got {scene.floor_memory}")
        self._floors: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def _motion(self, v: float) -> np.ndarray:
        """Phase of the range change v*tau, common to every scatterer: (chirps, samples)."""
        dr = v * self.tau
        return np.exp(1j * (self.k_fast[None, :] * dr + self.k_carrier * dr))

    def _scatterers(self, rng: np.random.Generator, mult: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Polar angle, azimuth and amplitude of each floor scatterer (of the echo `mult`)."""
        s = self.scene
        k = s.n_scatterers

        def amplitudes() -> np.ndarray:
            return (rng.standard_normal(k) + 1j * rng.standard_normal(k)) / np.sqrt(2 * k)

        rho = s.floor_memory
        if rho > 0 and mult in self._floors:
            theta, psi, a = self._floors[mult]
            a = rho * a + np.sqrt(1 - rho * rho) * amplitudes()
        else:
            theta = np.deg2rad(s.footprint_deg) * np.sqrt(-np.log(1 - rng.random(k)))
            psi = rng.uniform(0, 2 * np.pi, k)
            a = amplitudes()
        if rho > 0:
            self._floors[mult] = (theta, psi, a)
        return theta, psi, a

    def _floor(self, r: float, v: float, rng: np.random.Generator, mult: float) -> np.ndarray:
        p = self.params
        theta, psi, a = self._scatterers(rng, mult)
        rk = mult * r / np.cos(theta)
        # per-RX geometric phase of each scatterer (baseline along x), plus the hardware offset
        geo = (2 * np.pi / p.wavelength) * self.rx_pos[:, None] * (np.sin(theta) * np.cos(psi))
        g = a[None, :] * np.exp(1j * (geo + self.hw.rx_phase[:, None]))        # (rx, k)
        tone = np.exp(1j * (rk[:, None] * self.k_fast[None, :] + self.k_carrier * rk[:, None]))
        sig = (g @ tone)[:, None, :] * self._motion(mult * v)[None, :, :]
        return sig

    def frame(self, r: float, v: float, rng: np.random.Generator) -> np.ndarray:
        """One frame at true range `r` (m) and range rate `v` (m/s), complex64 ADC codes."""
        s, p = self.scene, self.params
        shape = (p.n_rx, p.n_chirps, p.n_samples)
        power = 10 ** (s.snr_db / 10) * self.noise_var
        if s.snr_ref_range is not None:
            power *= (s.snr_ref_range / max(r, 1e-3)) ** 2
        if s.floor_db:
            power *= 10 ** (s.floor_db / 10)
        x = np.zeros(shape, dtype=np.complex128)
        if s.floor:
            if not r > 0:
                raise UserError(f"altitude must be positive, got {r!r} m")
            f = self._floor(r, v, rng, 1.0)
            f *= np.sqrt(power / np.mean(np.abs(f) ** 2))
            x += f
            if s.multipath_db is not None:
                m = self._floor(r, v, rng, 2.0)
                m *= np.sqrt(power * 10 ** (s.multipath_db / 10) / np.mean(np.abs(m) ** 2))
                x += m
        if len(self.hw.clutter):
            jit = 1 + s.clutter_jitter * (rng.standard_normal(len(self.hw.clutter)) + 1j *
                                          rng.standard_normal(len(self.hw.clutter))) / np.sqrt(2)
            # clutter moves with the sensor: no Doppler, the same phase every chirp
            amp = self.hw.clutter * jit * np.sqrt(10 ** (s.snr_db / 10) * self.noise_var)
            tones = np.exp(1j * (self.hw.clutter_r[:, None] * self.k_fast[None, :] +
                                 self.k_carrier * self.hw.clutter_r[:, None]))
            g = amp[None, :] * np.exp(1j * self.hw.rx_phase[:, None])
            x += (g @ tones)[:, None, :]
        x += self.hw.dc[:, None, None]
        x += s.noise_codes * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))
        if s.adc:
            half = 2 ** (p.adc_bits - 1)
            i = np.clip(np.round(x.real), -half, half - 1)
            q = np.clip(np.round(x.imag), -half, half - 1)
            x = i + 1j * q
        return x.astype(np.complex64)


def altitude_profile(
    altitudes: Sequence[float], *, dwell: float, climb_rate: float, frame_period: float,
    wobble: float = 0.0, wobble_period: float = 7.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frame times, ranges and range rates for a waypoint trajectory.

    The blimp holds each altitude for `dwell` s and moves between them at `climb_rate` m/s;
    `wobble` adds a sinusoidal bob of that amplitude (m) so that the floor phase never stalls.
    """
    alts = [float(a) for a in altitudes]
    if not alts:
        raise UserError("--altitudes needs at least one value")
    if any(not a > 0 for a in alts):
        raise UserError("altitudes must be positive (m)")
    if climb_rate <= 0 or dwell <= 0 or frame_period <= 0:
        raise UserError("dwell, climb rate and frame period must be positive")
    knots_t, knots_h = [0.0], [alts[0]]
    for a in alts:
        if a != knots_h[-1]:
            knots_t.append(knots_t[-1] + abs(a - knots_h[-1]) / climb_rate)
            knots_h.append(a)
        knots_t.append(knots_t[-1] + dwell)
        knots_h.append(a)
    t = np.arange(0.0, knots_t[-1], frame_period)
    h = np.interp(t, knots_t, knots_h)
    v = np.gradient(h, t) if len(t) > 1 else np.zeros_like(t)
    if wobble:
        w = 2 * np.pi / wobble_period
        h = h + wobble * np.sin(w * t)
        v = v + wobble * w * np.cos(w * t)
    return t, h, v


def simulate_recording(
    params: RadarParams, scene: Scene, ranges: np.ndarray, velocities: np.ndarray,
    t: np.ndarray | None = None, *, seed: int = 0,
) -> Recording:
    """A recording of one frame per (range, velocity), with the truth stored beside it."""
    ranges = np.asarray(ranges, float)
    velocities = np.broadcast_to(np.asarray(velocities, float), ranges.shape)
    if t is None:
        t = np.arange(len(ranges)) * params.frame_period
    sim = FrameSimulator(params, scene)
    rng = np.random.default_rng(seed)
    iq = np.empty((len(ranges), params.n_rx, params.n_chirps, params.n_samples), np.complex64)
    for i, (r, v) in enumerate(zip(ranges, velocities)):
        iq[i] = sim.frame(float(r), float(v), rng)
    extra = {"truth_range": ranges.copy(), "truth_velocity": np.array(velocities, float),
             "frame_number": np.arange(len(ranges))}
    return Recording(iq, params, np.asarray(t, float), extra)


class SimulatedRadar:
    """The simulator as a live frame source (the interface of `radar.source`)."""

    def __init__(self, params: RadarParams, scene: Scene,
                 altitude: Callable[[float], tuple[float, float]], *,
                 seed: int = 0, realtime: bool = False) -> None:
        self.params = params
        self.skipped = 0
        self._sim = FrameSimulator(params, scene)
        self._rng = np.random.default_rng(seed)
        self._altitude = altitude   # t -> (range m, range rate m/s)
        self._realtime = realtime
        self._n = 0
        self._t0 = time.monotonic()

    def read_frame(self, timeout: float | None = None) -> Frame | None:
        t = self._n * self.params.frame_period
        if self._realtime:
            wait = self._t0 + t - time.monotonic()
            if timeout is not None and wait > timeout:
                time.sleep(max(timeout, 0.0))
                return None
            if wait > 0:
                time.sleep(wait)
        r, v = self._altitude(t)
        frame = Frame(self._sim.frame(float(r), float(v), self._rng), t, self._n)
        self._n += 1
        return frame

    def close(self) -> None:
        pass

    def __enter__(self) -> SimulatedRadar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
