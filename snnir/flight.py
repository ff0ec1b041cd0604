"""The flight model: the sensor and actuator world of `fly --sim`, as a batched numpy episode.

SPEC section 5 (proposal "5b") is the definition; this module executes it. It imports only
numpy (and `snnir`), so evolution, the Rust evaluator's tests and the on-board simulator can
share it. One episode of a lane (a network on an episode r), ticks k = 1 .. K at t_k = k dt:

    fine plant    x_{j+1} = -d1 x_j - d2 x_{j-1} + n1 v_j + n2 v_{j-1},  h = h0 + x
                  (M fine steps of dt / M per tick, the command held; v_j from the actuator)
    floor         after each advance (a frame, a tick): h < floor -> h0 = floor, x = 0,
                  actuator reset (the linear model knows no floor; `hardware.sim.SimWorld`)
    radar frames  n = 1, 2, ... at t = n P (P = 150 ms, not in step with the 200 ms loop);
                  the altitude seen is h after floor(t M / dt) fine steps
                  dropped with probability p_drop (no frame: the filter is not updated)
                  h_r = max(h, 0.05);  valid = U < p_valid(h_r) and the reading in the gate
                  reading = h_r + bias(h_r) + sd(h_r) G + std N     (RadarErrorModel)
    filter        `radar.filters.AltitudeFilter` (default: median of 3, plausibility gate
                  margin + climb rate * dt, reacquire after 5 consistent rejections, stale
                  after 1 s); the tick uses the latest filtered value
    fresh         a filtered value exists and the last valid frame is <= stale_timeout old
    supervisor    `hardware.safety.Supervisor` (wait, fly, zero, descent, off, envelope):
                  its override replaces the controller; the controller is reset on resume
    controller    u = controller(h_ref_k - altitude) only in fly mode
    actuator      the loop's mapping (saturation, servo hysteresis, dead zone, duty levels)
                  gives u_w = u (or 0 without thrust); the simulator's actuator turns u_w into
                  v_j per fine step: thrust of the (quantized) duty, times the vertical part
                  cos(angle) while the servo flips at 180 degrees per servo_flip_s
    score         RMSAE_k (h_ref_k - h(t_k)) over the ticks; total variation sum |u_k - u_{k-1}|

Random draws come from SPEC section 6's counter-based generator, each on its own stream
(`snnir.noise.stream_seed`), keyed (stream seed, episode r, frame n or parameter index), so
every network of a batch sees the same world on episode r (common random numbers) and another
implementation (Rust) draws the same values:

    stream 1  G   radar error, gaussian(stream_seed(seed, 1), r, n)
    stream 2  U   radar validity, uniform(stream_seed(seed, 2), r, n)
    stream 3  D   frame dropout, uniform(stream_seed(seed, 3), r, n)
    stream 4  plant factors, uniform(stream_seed(seed, 4), r, i), i = 0 gain, 1 tau1, 2 tau2,
              3 zero:  f_i = 1 + pct/100 (2 U_i - 1)
    seed      N   measurement noise, gaussian(seed, r, n) (SPEC section 6 itself)

Where this model knowingly differs from `fly --sim`: the radar frames are replaced by the error
table (no correlation between frames, of the speckle or of the self background's state, no
velocity dependence, no outliers, one table for every scene); after a floor contact the
simulator's fine-step grid restarts at the contact time while here it stays on the tick grid;
random fault bursts (`--sim-fault-rate`) are i.i.d. dropouts here.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from snnir.noise import gaussian, stream_seed, uniform
from snnir.reference import Batch, PIDState, SNNState, ann_step, pid_step, snn_step

STREAM_RADAR_ERROR, STREAM_RADAR_VALID, STREAM_DROPOUT, STREAM_PLANT = 1, 2, 3, 4

#: The authors' identified 30 Hz range model in volts (docs/REFERENCES.md; `blimp.model`'s
#: `authors_30hz("V")`, a test checks they agree): the fine plant of `fly --sim`.
AUTHORS_30HZ_V = (-1.990293321618669, 0.990311599031747,
                  -0.000969428630164 * 10.0 / 3.3, 0.001018772629138 * 10.0 / 3.3)
#: Its continuous form G(s) = gain (1 - s/zero) / ((1 + tau1 s)(1 + tau2 s)), volts
#: (`blimp.model.AUTHORS_CONTINUOUS` with s = 10 u / 3.3): where randomization perturbs.
_B1, _B0 = -0.029969726101803224, 0.04462619605972352
_A1, _A0 = 0.2920691663722472, 0.01652990103026376

DEFAULT_ERROR_MODEL = Path(__file__).with_name("radar_error_model.json")

MODES = ("wait", "fly", "zero", "descent", "off", "envelope")
WAIT, FLY, ZERO, DESCENT, OFF, ENVELOPE = range(6)


# ----------------------------------------------------------------------------- plant


@dataclass(frozen=True)
class ContinuousPlant:
    """G(s) = gain (1 - s/zero) / ((1 + tau1 s)(1 + tau2 s)), input in volts (zero None: none)."""

    gain: float
    tau1: float
    tau2: float
    zero: float | None

    @classmethod
    def authors(cls) -> ContinuousPlant:
        """The authors' model (gain 8.9 m/V, tau 13.0 s and 4.64 s, RHP zero 1.489 rad/s)."""
        r = math.sqrt(_A1 * _A1 - 4 * _A0)
        p1, p2 = (-_A1 + r) / 2, (-_A1 - r) / 2
        gain_speed = _B0 / _A0
        return cls(gain_speed * 10.0 / 3.3, -1 / p1, -1 / p2, _B0 / -_B1)

    def scaled(self, f: np.ndarray) -> ContinuousPlant:
        """Each parameter times its factor f = (gain, tau1, tau2, zero)."""
        return ContinuousPlant(self.gain * f[0], self.tau1 * f[1], self.tau2 * f[2],
                               None if self.zero is None else self.zero * f[3])

    def discretize(self, dt: float) -> tuple[float, float, float, float]:
        """(d1, d2, n1, n2) of the zero-order hold at dt (exact, two distinct real poles):

            p_i = -1/tau_i,  z_i = exp(p_i dt),  d1 = -(z1 + z2),  d2 = z1 z2
            G(s)/s = A0/s + sum_i A_i/(s - p_i),  A0 = G(0),  A_i = (b1 p_i + b0)/(p_i (p_i - p_j))
            n1 = -A0 (z1 + z2) - A1 (1 + z2) - A2 (1 + z1),  n2 = A0 z1 z2 + A1 z2 + A2 z1
        """
        tt = self.tau1 * self.tau2
        b0 = self.gain / tt
        b1 = 0.0 if self.zero is None else -self.gain / (self.zero * tt)
        p1, p2 = -1.0 / self.tau1, -1.0 / self.tau2
        if abs(p1 - p2) < 1e-12 * max(abs(p1), abs(p2)):
            raise ValueError("the plant's time constants must differ")
        z1, z2 = math.exp(p1 * dt), math.exp(p2 * dt)
        a0 = b0 / (p1 * p2)
        a1 = (b1 * p1 + b0) / (p1 * (p1 - p2))
        a2 = (b1 * p2 + b0) / (p2 * (p2 - p1))
        n1 = -a0 * (z1 + z2) - a1 * (1 + z2) - a2 * (1 + z1)
        n2 = a0 * z1 * z2 + a1 * z2 + a2 * z1
        return -(z1 + z2), z1 * z2, n1, n2


# ----------------------------------------------------------------------------- radar


@dataclass(frozen=True)
class RadarErrorModel:
    """Per-reading radar error vs altitude (`bench/radar_error_model.py` measures it from the
    pipeline); linear interpolation in h, clamped to the table's ends."""

    altitude: tuple[float, ...]
    p_valid: tuple[float, ...]
    bias: tuple[float, ...]
    sd: tuple[float, ...]
    version: str = ""

    @classmethod
    def load(cls, path: str | Path = DEFAULT_ERROR_MODEL) -> RadarErrorModel:
        """A table file (FORMATS.md): version 1, or 2 (which adds the `n_frames` and
        `n_outliers` counts, not read here)."""
        obj = json.loads(Path(path).read_text())
        if obj.get("format") != "neuroblimp-radar-error-model":
            raise ValueError(f"{path}: not a radar error model")
        if obj.get("version") not in (1, 2):
            raise ValueError(f"{path}: radar error model version {obj.get('version')!r} is not "
                             "supported (1 or 2)")
        return cls(tuple(obj["altitude"]), tuple(obj["p_valid"]), tuple(obj["bias"]),
                   tuple(obj["sd"]), obj.get("check", {}).get("digest", ""))

    @classmethod
    def ideal(cls) -> RadarErrorModel:
        """Every frame valid inside the gate and exact (the error-free radar)."""
        return cls((0.0, 100.0), (1.0, 1.0), (0.0, 0.0), (0.0, 0.0), "ideal")

    def tables(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = np.asarray(self.altitude)
        return (np.interp(h, a, self.p_valid), np.interp(h, a, self.bias),
                np.interp(h, a, self.sd))


@dataclass(frozen=True)
class FilterSpec:
    """`radar.filters.AltitudeFilter` settings (defaults: `hardware.config.RadarConfig`)."""

    method: str = "median"           # median | authors | none
    window: int = 3
    keep: int = 3
    min_readings: int = 3
    max_climb_rate: float = 1.0
    margin: float = 0.15
    stale_timeout: float = 1.0
    reacquire: int = 5
    gate: tuple[float, float] = (0.2, 4.0)


@dataclass(frozen=True)
class ActuatorSpec:
    """`blimp.actuator.ActuatorConfig` (defaults: `hardware.config`'s, the flip time 0.3 s)."""

    u_max: float = 3.3
    speed_max: float = 10.0
    dead_zone: float = 0.9
    hysteresis: float = 0.3
    duty_levels: int | None = None
    servo_flip_s: float = 0.3
    up_deg: float = 0.0
    down_deg: float = 180.0
    substep: float = 0.01


@dataclass(frozen=True)
class SupervisorSpec:
    """`hardware.config.SafetyConfig` (the parts the supervisor and freshness use)."""

    stale_timeout: float = 0.5
    zero_s: float = 1.0
    descent_u: float = -0.35
    descent_s: float = 20.0
    resume_valid: int = 3
    envelope: tuple[float, float] = (0.0, 4.0)
    envelope_u: float = 0.5


@dataclass(frozen=True)
class FlightModel:
    """Everything the flight episode needs besides the controller, the schedule and the seed.

    `FlightModel()` is `fly --sim` with its defaults (the authors' 30 Hz blimp from 1.0 m, the
    floor at 0, the `fly --sim` radar through the error table, no faults)."""

    dt: float = 0.2
    fine_steps: int = 6                          # fine plant steps per tick (30 Hz)
    plant: tuple[float, float, float, float] | None = None   # fine (d1, d2, n1, n2); None: authors
    continuous: ContinuousPlant | None = None    # used (discretized) when randomizing
    randomize_pct: float = 0.0                   # +-% on gain, tau1, tau2, zero per episode
    h0: float = 1.0
    floor: float = 0.0
    frame_period: float = 0.15
    radar: RadarErrorModel | None = None         # None: the stored table (DEFAULT_ERROR_MODEL)
    noise_std: float = 0.0                       # extra Gaussian on each reading [m]
    dropout: float = 0.0                         # probability that a frame is lost
    filter: FilterSpec = field(default_factory=FilterSpec)
    actuator: ActuatorSpec = field(default_factory=ActuatorSpec)
    supervisor: SupervisorSpec = field(default_factory=SupervisorSpec)

    def replace(self, **changes: Any) -> FlightModel:
        return replace(self, **changes)

    def radar_model(self) -> RadarErrorModel:
        return self.radar if self.radar is not None else _default_radar()

    def fine_plants(self, seed: int, n_episodes: int) -> np.ndarray:
        """Fine plant coefficients per episode (R, 4)."""
        base = self.plant if self.plant is not None else AUTHORS_30HZ_V
        if not self.randomize_pct:
            return np.tile(np.asarray(base, dtype=np.float64), (n_episodes, 1))
        cont = self.continuous or ContinuousPlant.authors()
        u = uniform(stream_seed(seed, STREAM_PLANT), np.arange(n_episodes), np.arange(4))
        f = 1.0 + self.randomize_pct / 100.0 * (2.0 * u - 1.0)
        fdt = self.dt / self.fine_steps
        return np.array([cont.scaled(fi).discretize(fdt) for fi in f])


_RADAR_CACHE: dict[str, RadarErrorModel] = {}


def _default_radar() -> RadarErrorModel:
    key = str(DEFAULT_ERROR_MODEL)
    if key not in _RADAR_CACHE:
        _RADAR_CACHE[key] = RadarErrorModel.load(DEFAULT_ERROR_MODEL)
    return _RADAR_CACHE[key]


# ----------------------------------------------------------------------------- schedule


def flight_references(waypoints: Any, hold: float, dt: float = 0.2,
                      duration: float | None = None) -> np.ndarray:
    """The reference of `fly`'s schedule at its ticks t_k = k dt, k = 1 .. K: waypoint
    min(floor(t_k / hold + 1e-9), n - 1) (`hardware.loop.Schedule`); (1, K)."""
    w = [float(x) for x in np.ravel(waypoints)]
    dur = len(w) * hold if duration is None else duration
    n_ticks = 0
    while (n_ticks + 1) * dt <= dur + 1e-9:
        n_ticks += 1
    out = np.empty(n_ticks)
    for k in range(1, n_ticks + 1):
        out[k - 1] = w[min(int(math.floor(k * dt / hold + 1e-9)), len(w) - 1)]
    return out[None, :]


@dataclass(frozen=True)
class Timeline:
    """Frames of each tick: `ticks[k]` lists (frame number n, time t_n, fine steps of tick k
    done when the frame is taken) for the frames with t_{k-1} < t_n <= t_k."""

    ticks: list[list[tuple[int, float, int]]]
    n_frames: int


def timeline(model: FlightModel, n_ticks: int) -> Timeline:
    """The frame schedule of K ticks: t_n = n P and t_k = k dt in the loop's floats (t0 = 0),
    j_n = floor(n P M / dt) - (k - 1) M in exact rationals (SPEC section 5b)."""
    m = model.fine_steps
    dt_x = Fraction(model.dt).limit_denominator(10**6)
    p_x = Fraction(model.frame_period).limit_denominator(10**6)
    ticks: list[list[tuple[int, float, int]]] = [[] for _ in range(n_ticks + 1)]
    n, k = 1, 1
    while True:
        t = n * model.frame_period                # the loop's float times (t0 = 0)
        while k <= n_ticks and t > k * model.dt:
            k += 1
        if k > n_ticks:
            break
        j = math.floor(n * p_x * m / dt_x) - (k - 1) * m
        ticks[k].append((n, t, min(max(j, 0), m)))
        n += 1
    return Timeline(ticks, n - 1)


# ----------------------------------------------------------------------------- the episode


def run_flight(batch: Batch, model: FlightModel, references: Any, seed: int, *,
               h0: Any = None, record: bool = False) -> dict[str, np.ndarray]:
    """Flight-model episodes of a batch of B networks on R episodes (`references[R, K]`, the
    reference at ticks 1 .. K). Returns `rmsae` (B, R) and `tv` (B, R) (total variation of u);
    with `record` also (B, R, K) arrays `h` (true altitude at the tick), `altitude` (filtered,
    NaN when none), `u` (the command), `mode` (index into MODES).

    `h0`: start altitude per episode (R,) (default `model.h0`)."""
    refs = np.atleast_2d(np.asarray(references, dtype=np.float64))
    n_ep, n_ticks = refs.shape
    b = batch.size
    lanes = b * n_ep
    ep = np.tile(np.arange(n_ep), b)                 # lane l = network l // R, episode l % R
    sim = _World(model, seed, n_ep, ep, h0)
    tl = timeline(model, n_ticks)
    draws = _Draws(model, seed, n_ep, tl.n_frames)
    flt = _Filter(model.filter, lanes)
    sup = _Supervisor(model.supervisor, lanes)
    loop_map = _Mapping(model.actuator, lanes)
    ctrl = _LaneController(batch, n_ep)
    lo, hi = model.supervisor.envelope
    ref_lanes = np.clip(refs[ep], lo, hi)            # (L, K), the loop clips to the envelope
    t_valid = np.full(lanes, -np.inf)
    sq = np.zeros(lanes)
    tv = np.zeros(lanes)
    u_prev = np.zeros(lanes)
    bad = np.zeros(lanes, dtype=bool)
    rec = {k: np.empty((lanes, n_ticks)) for k in ("h", "altitude", "u", "mode")} if record \
        else {}
    radar = model.radar_model()
    for k in range(1, n_ticks + 1):
        for n, t, j in tl.ticks[k]:
            sim.advance_to(j)
            if model.dropout > 0:
                keep = draws.dropout[ep, n - 1] >= model.dropout
            else:
                keep = None
            hr = np.maximum(sim.h, 0.05)
            pv, bias, sd = radar.tables(hr)
            reading = hr + bias + sd * draws.error[ep, n - 1]
            if model.noise_std:
                reading = reading + model.noise_std * draws.noise[ep, n - 1]
            gate0, gate1 = model.filter.gate
            valid = (draws.valid[ep, n - 1] < pv) & (reading >= gate0) & (reading <= gate1)
            flt.update(t, reading, valid, keep)
            ok = valid if keep is None else valid & keep
            t_valid = np.where(ok, t, t_valid)
        sim.advance_to(model.fine_steps)
        sim.next_tick()
        t_k = k * model.dt
        alt = flt.altitude
        has = ~np.isnan(alt)
        fresh = has & (t_k - t_valid <= model.supervisor.stale_timeout + 1e-9)
        override = sup.update(t_k, alt, fresh)       # NaN: the controller flies
        active = np.isnan(override)
        e = np.where(active, ref_lanes[:, k - 1] - np.where(has, alt, 0.0), 0.0)
        u = ctrl.step(e, active, active & sup.resumed)
        bad |= active & ~np.isfinite(u)
        u = np.where(active, np.where(np.isfinite(u), u, 0.0), override)
        u_sat, thrust = loop_map.command(u)
        sim.set_u(np.where(thrust, u_sat, 0.0))
        d = ref_lanes[:, k - 1] - sim.h
        sq += d * d
        tv += np.abs(u_sat - u_prev)
        u_prev = u_sat
        if record:
            rec["h"][:, k - 1] = sim.h
            rec["altitude"][:, k - 1] = alt
            rec["u"][:, k - 1] = u_sat
            rec["mode"][:, k - 1] = sup.mode
    rmsae = np.sqrt(sq / n_ticks)
    rmsae[bad | ~np.isfinite(rmsae)] = np.inf
    out = {"rmsae": rmsae.reshape(b, n_ep), "tv": tv.reshape(b, n_ep)}
    for key, v in rec.items():
        out[key] = v.reshape(b, n_ep, n_ticks)
    return out


# ----------------------------------------------------------------------------- parts


class _Draws:
    """Every random number of the episodes, per episode and frame (R, F)."""

    def __init__(self, model: FlightModel, seed: int, n_ep: int, n_frames: int) -> None:
        eps, fr = np.arange(n_ep), np.arange(1, n_frames + 1)
        f = max(n_frames, 1)
        self.error = gaussian(stream_seed(seed, STREAM_RADAR_ERROR), eps, fr) if n_frames \
            else np.zeros((n_ep, f))
        self.valid = uniform(stream_seed(seed, STREAM_RADAR_VALID), eps, fr) if n_frames \
            else np.zeros((n_ep, f))
        self.dropout = uniform(stream_seed(seed, STREAM_DROPOUT), eps, fr) \
            if model.dropout and n_frames else np.ones((n_ep, f))
        self.noise = gaussian(seed, eps, fr) if model.noise_std and n_frames \
            else np.zeros((n_ep, f))


class _World:
    """The fine plant, the simulator's actuator and the floor, on the tick grid."""

    def __init__(self, model: FlightModel, seed: int, n_ep: int, ep: np.ndarray,
                 h0: Any) -> None:
        coeffs = model.fine_plants(seed, n_ep)[ep]
        self.d1, self.d2, self.n1, self.n2 = (coeffs[:, i].copy() for i in range(4))
        lanes = ep.shape[0]
        start = np.full(n_ep, model.h0) if h0 is None else np.broadcast_to(
            np.asarray(h0, dtype=np.float64), (n_ep,))
        self.h0 = start[ep].copy()
        self.floor = model.floor
        self.x = np.zeros(lanes)
        self.x_prev = np.zeros(lanes)
        self.v_prev = np.zeros(lanes)
        self.act = _Actuator(model.actuator, lanes, model.dt / model.fine_steps)
        self.j = 0                                   # fine steps done in this tick

    @property
    def h(self) -> np.ndarray:
        return self.h0 + self.x

    def advance_to(self, j: int) -> None:
        for _ in range(self.j, j):
            v = self.act.step()
            x_new = -self.d1 * self.x - self.d2 * self.x_prev + self.n1 * v + self.n2 * self.v_prev
            self.x_prev = self.x
            self.x = x_new
            self.v_prev = v
        self.j = max(self.j, j)
        h = self.h0 + self.x
        hit = h < self.floor
        if hit.any():
            self.h0 = np.where(hit, self.floor, self.h0)
            self.x = np.where(hit, 0.0, self.x)
            self.x_prev = np.where(hit, 0.0, self.x_prev)
            self.v_prev = np.where(hit, 0.0, self.v_prev)
            self.act.reset(hit)

    def next_tick(self) -> None:
        self.j = 0

    def set_u(self, u: np.ndarray) -> None:
        self.act.set_u(u)


class _Mapping:
    """`blimp.actuator.ActuatorMapping` per lane: saturation, hysteresis, dead zone, duty."""

    def __init__(self, spec: ActuatorSpec, lanes: int) -> None:
        self.s = spec
        self.direction = np.ones(lanes)

    def reset(self, mask: np.ndarray) -> None:
        self.direction = np.where(mask, 1.0, self.direction)

    def command(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(saturated u, thrust on) and updates the servo side."""
        s = self.s
        u = np.minimum(np.maximum(u, -s.u_max), s.u_max)
        self.direction = np.where(u > s.hysteresis, 1.0,
                                  np.where(u < -s.hysteresis, -1.0, self.direction))
        self.speed, self.duty = self.duty_of(u)
        return u, self.duty > 0.0

    def duty_of(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = self.s
        aligned = u * self.direction > 0
        speed = np.where(aligned, np.abs(u) * s.speed_max / s.u_max, 0.0)
        on = ~((speed <= 0.0) | (speed < s.dead_zone))
        duty = (6.375 + 3.625 * np.minimum(speed, s.speed_max)) / 45.0
        if s.duty_levels:
            duty = np.round(duty * s.duty_levels) / s.duty_levels
        duty = np.where(on, np.minimum(np.maximum(duty, 0.0), 1.0), 0.0)
        return np.where(duty == 0.0, 0.0, speed), duty


class _Actuator:
    """`blimp.actuator.ActuatorModel` per lane: the mapping, the thrust, the servo's travel.

    The simulator calls its mapping at every fine step; for a held u the result changes only
    after a reset (a floor contact), so it is recomputed at the first fine step after `set_u`
    or a reset (the same values, fewer operations)."""

    def __init__(self, spec: ActuatorSpec, lanes: int, dt: float) -> None:
        self.s = spec
        self.map = _Mapping(spec, lanes)
        self.angle = np.full(lanes, spec.up_deg)
        self.dt = dt
        self.n_sub = max(1, math.ceil(dt / spec.substep - 1e-9))
        self.u = np.zeros(lanes)
        self.dirty = True
        self.volts = np.zeros(lanes)
        self.target = self.angle.copy()

    def set_u(self, u: np.ndarray) -> None:
        self.u = u
        self.dirty = True

    def reset(self, mask: np.ndarray) -> None:
        self.map.reset(mask)
        self.angle = np.where(mask, self.s.up_deg, self.angle)
        self.dirty = True

    def _command(self) -> None:
        s = self.s
        self.map.command(self.u)
        duty, speed = self.map.duty, self.map.speed
        if s.duty_levels:
            sp = (45.0 * duty - 6.375) / 3.625
            speed = np.where((duty <= 0.0) | (sp < s.dead_zone) | (sp <= 0), 0.0,
                             np.minimum(sp, s.speed_max))
        self.volts = np.where(duty == 0.0, 0.0, speed) * s.u_max / s.speed_max
        up = self.map.direction > 0
        self.target = np.where(up, s.up_deg, s.down_deg)
        self.sign = np.where(up, 1.0, -1.0) if s.down_deg != s.up_deg else np.ones_like(up)
        self.dirty = False

    def step(self) -> np.ndarray:
        if self.dirty:
            self._command()
        s, target = self.s, self.target
        moving = self.angle != target
        if s.servo_flip_s == 0.0 or not moving.any():
            self.angle = target
            return self.volts * self.sign
        rate = abs(s.down_deg - s.up_deg) / s.servo_flip_s
        h = self.dt / self.n_sub
        acc = np.zeros_like(self.volts)
        a = self.angle
        for _ in range(self.n_sub):
            a0 = a
            d = target - a0
            a = np.where(np.abs(d) <= rate * h, target, a0 + np.copysign(rate * h, d))
            acc = acc + self._vertical(0.5 * (a0 + a))
        self.angle = np.where(moving, a, target)
        return self.volts * np.where(moving, acc / self.n_sub, self.sign)

    def _vertical(self, angle: np.ndarray) -> np.ndarray:
        span = self.s.down_deg - self.s.up_deg
        if span == 0:
            return np.ones_like(angle)
        x = (angle - self.s.up_deg) / span
        return np.where(x <= 0.0, 1.0, np.where(x >= 1.0, -1.0, np.cos(np.pi * x)))


class _Filter:
    """`radar.filters.AltitudeFilter` per lane (NaN: no estimate)."""

    def __init__(self, spec: FilterSpec, lanes: int) -> None:
        if spec.method not in ("median", "authors", "none"):
            raise ValueError(f"unknown filter {spec.method!r}")
        self.s = spec
        w, q = spec.window, spec.reacquire
        self.buf = np.full((lanes, w), np.nan)
        self.count = np.zeros(lanes, dtype=np.int64)
        self.t_last = np.full(lanes, np.nan)
        self.est = np.full(lanes, np.nan)
        self.t_est = np.full(lanes, np.nan)
        self.rej_t = np.full((lanes, q), np.nan)      # the last `reacquire` rejections
        self.rej_r = np.full((lanes, q), np.nan)
        self.n_rej = np.zeros(lanes, dtype=np.int64)
        self.altitude = np.full(lanes, np.nan)

    def _accept(self, mask: np.ndarray, t: float | np.ndarray, r: np.ndarray) -> None:
        w = self.s.window
        full = mask & (self.count >= w)
        if full.any():
            self.buf[full, :-1] = self.buf[full, 1:]
        idx = np.minimum(self.count, w - 1)
        rows = np.flatnonzero(mask)
        self.buf[rows, idx[rows]] = r[rows]
        self.count = np.where(mask, np.minimum(self.count + 1, w), self.count)
        self.t_last = np.where(mask, t, self.t_last)
        self.n_rej = np.where(mask, 0, self.n_rej)

    def update(self, t: float, r: np.ndarray, valid: np.ndarray,
               keep: np.ndarray | None) -> None:
        s = self.s
        q = s.reacquire
        live = np.ones_like(valid) if keep is None else keep
        inside = valid & live & np.isfinite(r) & (r >= s.gate[0]) & (r <= s.gate[1])
        has_est = ~np.isnan(self.est)
        plaus = ~has_est | (np.abs(r - self.est) <= s.margin + s.max_climb_rate *
                            np.abs(t - np.where(has_est, self.t_est, t)))
        self._accept(inside & plaus, t, r)
        rej = inside & ~plaus
        if rej.any():
            rows = np.flatnonzero(rej)
            full = rows[self.n_rej[rows] >= q]
            self.rej_t[full, :-1] = self.rej_t[full, 1:]
            self.rej_r[full, :-1] = self.rej_r[full, 1:]
            pos = np.minimum(self.n_rej[rows], q - 1)
            self.rej_t[rows, pos] = t
            self.rej_r[rows, pos] = r[rows]
            self.n_rej[rows] = np.minimum(self.n_rej[rows] + 1, q)
            cons = rows[self.n_rej[rows] >= q]
            if cons.size:
                r0, t0 = self.rej_r[cons, :1], self.rej_t[cons, :1]
                ok = np.all(np.abs(self.rej_r[cons, 1:] - r0) <= s.margin + s.max_climb_rate
                            * np.abs(self.rej_t[cons, 1:] - t0), axis=1)
                cons = cons[ok]
            if cons.size:
                self.buf[cons] = np.nan
                self.count[cons] = 0
                rt, rr = self.rej_t[cons].copy(), self.rej_r[cons].copy()
                mask = np.zeros_like(rej)
                mask[cons] = True
                for i in range(q):
                    ri = np.zeros_like(r)
                    ri[cons] = rr[:, i]
                    ti = np.full_like(r, t)
                    ti[cons] = rt[:, i]
                    self._accept(mask, ti, ri)
        # staleness and the estimate run for every frame that arrived (a dropped frame: none)
        stale = live & ~np.isnan(self.t_last) & (t - self.t_last > s.stale_timeout)
        if stale.any():
            self.buf[stale] = np.nan
            self.count[stale] = 0
            self.t_last[stale] = np.nan
            self.est[stale] = np.nan
        ready = live & ~stale & (self.count >= s.min_readings)
        est = self._combine()
        self.est = np.where(ready, est, self.est)
        self.t_est = np.where(ready, t, self.t_est)
        self.altitude = np.where(ready, est, np.where(live, np.nan, self.altitude))

    def _combine(self) -> np.ndarray:
        s = self.s
        c = np.maximum(self.count, 1)
        if s.method == "none":
            return self.buf[np.arange(len(c)), c - 1]
        v = np.sort(self.buf, axis=1)                 # NaN (empty slots) sort last
        rows = np.arange(len(c))
        if s.method == "median":
            return 0.5 * (v[rows, (c - 1) // 2] + v[rows, c // 2])
        k = np.maximum(1, np.round(c * s.keep / s.window).astype(np.int64))
        lo = (c - k) // 2
        cols = np.arange(v.shape[1])[None, :]
        m = (cols >= lo[:, None]) & (cols < (lo + k)[:, None])
        return np.where(m, np.nan_to_num(v), 0.0).sum(axis=1) / k


class _Supervisor:
    """`hardware.safety.Supervisor` per lane; `update` returns the override (NaN: none)."""

    def __init__(self, spec: SupervisorSpec, lanes: int) -> None:
        self.s = spec
        self.mode = np.full(lanes, WAIT, dtype=np.int64)
        self.t_fault = np.full(lanes, np.nan)
        self.valid_run = np.zeros(lanes, dtype=np.int64)
        self.resumed = np.zeros(lanes, dtype=bool)

    def update(self, t: float, alt: np.ndarray, fresh: np.ndarray) -> np.ndarray:
        s = self.s
        lo, hi = s.envelope
        mode = self.mode
        out = np.full(mode.shape, np.nan)
        resumed = np.zeros(mode.shape, dtype=bool)
        bad = ~fresh
        # not ok: fault, zero -> descent -> off
        flying = bad & ((mode == FLY) | (mode == ENVELOPE))
        self.t_fault = np.where(flying, t, self.t_fault)
        mode = np.where(flying, ZERO, mode)
        to_descent = bad & (mode == ZERO) & (t - self.t_fault >= s.zero_s - 1e-9)
        mode = np.where(to_descent, DESCENT, mode)
        to_off = bad & (mode == DESCENT) & (t - self.t_fault >= s.zero_s + s.descent_s - 1e-9)
        mode = np.where(to_off, OFF, mode)
        self.valid_run = np.where(bad, 0, self.valid_run)
        out = np.where(bad, np.where(mode == DESCENT, s.descent_u, 0.0), out)
        # ok: resume after resume_valid fresh ticks, then the envelope
        good = fresh
        waiting = good & ((mode == WAIT) | (mode == ZERO) | (mode == DESCENT) | (mode == OFF))
        self.valid_run = np.where(waiting, self.valid_run + 1, self.valid_run)
        hold = waiting & (self.valid_run < s.resume_valid)
        out = np.where(hold, np.where(mode == DESCENT, s.descent_u, 0.0), out)
        resume = waiting & ~hold
        resumed |= resume
        mode = np.where(resume, FLY, mode)
        go = good & ~hold
        inside = (alt >= lo) & (alt <= hi)
        outside = go & ~inside
        mode = np.where(outside, ENVELOPE, mode)
        out = np.where(outside, np.where(alt < lo, s.envelope_u, -s.envelope_u), out)
        back = go & inside & (mode == ENVELOPE)
        resumed |= back
        mode = np.where(back, FLY, mode)
        self.mode = mode
        self.resumed = resumed
        return out


class _LaneController:
    """A `Batch` of B networks on B x R lanes, stepped only where active, reset per lane."""

    def __init__(self, batch: Batch, n_ep: int) -> None:
        self.kind = batch.kind
        p = batch.params
        rep = np.repeat(np.arange(batch.size), n_ep)
        if self.kind == "snn":
            self.p = p._replace(**{f: getattr(p, f)[rep] for f in
                                   ("w", "theta", "tau_v", "alpha_v", "tau_t", "alpha_t",
                                    "w_out")})
            z = np.zeros_like(self.p.theta)
            self.state: Any = SNNState(z, z.copy())
        elif self.kind == "pid":
            self.p = p._replace(kp=p.kp[rep], ki=p.ki[rep], kd=p.kd[rep])
            self.state = PIDState(np.zeros(rep.size), np.zeros(rep.size), True)
        else:
            self.p = p._replace(layers=tuple((w[rep], bb[rep]) for w, bb in p.layers))
            self.state = None

    def step(self, e: np.ndarray, active: np.ndarray, reset: np.ndarray) -> np.ndarray:
        if self.kind == "snn":
            v = np.where(reset[:, None], 0.0, self.state.v)
            x = np.where(reset[:, None], 0.0, self.state.x)
            u, new, _ = snn_step(self.p, SNNState(v, x), e)
            a = active[:, None]
            self.state = SNNState(np.where(a, new.v, v), np.where(a, new.x, x))
            return u
        if self.kind == "pid":
            st = self.state
            st = PIDState(np.where(reset, 0.0, st.integral), np.where(reset, e, st.e_prev), True)
            u, new = pid_step(self.p, st, e)
            self.state = PIDState(np.where(active, new.integral, st.integral),
                                  np.where(active, new.e_prev, st.e_prev), True)
            return u
        return ann_step(self.p, e)
