//! The flight model's episode (SPEC section 5b, `snnir/flight.py`) for a whole population:
//! the world `fly --sim` flies (fine plant, radar frames on their own clock, the on-board
//! filter, the supervisor, the loop's mapping and the simulator's actuator) around the lane
//! controllers of [`super::control`].
//!
//! Every lane is one network on one episode; the world of a lane is scalar code that does the
//! numpy model's float64 operations in its order (the model is mostly branches: gates,
//! rejections, modes, the servo), and the controllers of a lane group step together, masked
//! where the supervisor overrides them. The random draws (radar error, validity, dropout,
//! extra noise) are SPEC section 6's generator on their own streams, computed once per
//! episode and shared by every network (common random numbers); the frame timeline and the
//! fine plant of each episode come from the caller (`snnir.flight.timeline` and
//! `FlightModel.fine_plants`: one definition).

use super::control::{Controller, Groups};
use super::lanes::LANES;
use super::{check_genomes, run_groups, LaneEpisodes};
use crate::error::{invalid, Result};
use crate::genome::GenomeLayout;
use crate::noise::{gaussian, stream_seed, uniform};

/// Streams of the flight model's draws (`snnir.flight`).
pub const STREAM_RADAR_ERROR: u64 = 1;
pub const STREAM_RADAR_VALID: u64 = 2;
pub const STREAM_DROPOUT: u64 = 3;
pub const STREAM_PLANT: u64 = 4;

/// The largest filter window and reacquire count a lane holds.
pub const MAX_WINDOW: usize = 16;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FilterMethod {
    Median,
    Authors,
    Last,
}

/// `snnir.flight.FilterSpec`.
#[derive(Debug, Clone)]
pub struct FilterSpec {
    pub method: FilterMethod,
    pub window: usize,
    pub keep: usize,
    pub min_readings: usize,
    pub max_climb_rate: f64,
    pub margin: f64,
    pub stale_timeout: f64,
    pub reacquire: usize,
    pub gate: (f64, f64),
}

/// `snnir.flight.ActuatorSpec`; `duty_levels` 0 is none.
#[derive(Debug, Clone)]
pub struct ActuatorSpec {
    pub u_max: f64,
    pub speed_max: f64,
    pub dead_zone: f64,
    pub hysteresis: f64,
    pub duty_levels: u32,
    pub servo_flip_s: f64,
    pub up_deg: f64,
    pub down_deg: f64,
    pub substep: f64,
}

/// `snnir.flight.SupervisorSpec`.
#[derive(Debug, Clone)]
pub struct SupervisorSpec {
    pub stale_timeout: f64,
    pub zero_s: f64,
    pub descent_u: f64,
    pub descent_s: f64,
    pub resume_valid: u32,
    pub envelope: (f64, f64),
    pub envelope_u: f64,
}

/// The radar error table (`snnir.flight.RadarErrorModel`), interpolated as `np.interp`.
#[derive(Debug, Clone)]
pub struct RadarTable {
    pub altitude: Vec<f64>,
    pub p_valid: Vec<f64>,
    pub bias: Vec<f64>,
    pub sd: Vec<f64>,
}

/// A radar frame: the tick k (1-based) it belongs to, its time, the fine steps of tick k done
/// when it is taken (`snnir.flight.timeline`).
#[derive(Debug, Clone, Copy)]
pub struct Frame {
    pub tick: usize,
    pub t: f64,
    pub j: usize,
}

/// Everything of `snnir.flight.FlightModel` the episode reads, resolved for R episodes.
#[derive(Debug, Clone)]
pub struct FlightModel {
    pub dt: f64,
    pub fine_steps: usize,
    /// Fine plant (d1, d2, n1, n2) of each episode.
    pub plants: Vec<[f64; 4]>,
    /// Start altitude of each episode.
    pub h0: Vec<f64>,
    pub floor: f64,
    /// Frames in order, frame n (1-based) at index n - 1.
    pub frames: Vec<Frame>,
    pub radar: RadarTable,
    pub noise_std: f64,
    pub dropout: f64,
    pub filter: FilterSpec,
    pub actuator: ActuatorSpec,
    pub supervisor: SupervisorSpec,
}

/// The episodes: `refs` is (R, K) row-major, the set-points at ticks 1 .. K.
#[derive(Debug, Clone)]
pub struct Flight<'a> {
    pub model: &'a FlightModel,
    pub refs: &'a [f64],
    pub n_episodes: usize,
    pub n_ticks: usize,
    pub seed: u64,
}

/// Per genome and episode, (N, R) row-major: RMSAE (+inf where it diverged) and the total
/// variation of the saturated command.
#[derive(Debug, Clone, PartialEq)]
pub struct Scores {
    pub rmsae: Vec<f64>,
    pub tv: Vec<f64>,
}

/// The draws of every episode and frame, (R, F) row-major (`snnir.flight._Draws`).
#[derive(Debug, Clone, PartialEq)]
pub struct Draws {
    pub error: Vec<f64>,
    pub valid: Vec<f64>,
    pub dropout: Vec<f64>,
    pub noise: Vec<f64>,
    pub n_frames: usize,
}

impl Draws {
    pub fn new(seed: u64, n_episodes: usize, n_frames: usize, dropout: bool, noise: bool) -> Self {
        let (se, sv, sd) = (
            stream_seed(seed, STREAM_RADAR_ERROR),
            stream_seed(seed, STREAM_RADAR_VALID),
            stream_seed(seed, STREAM_DROPOUT),
        );
        let all = |f: &dyn Fn(u64, u64) -> f64| -> Vec<f64> {
            (0..n_episodes as u64)
                .flat_map(|r| (1..=n_frames as u64).map(move |n| (r, n)))
                .map(|(r, n)| f(r, n))
                .collect()
        };
        let zeros = vec![0.0; n_episodes * n_frames];
        Draws {
            error: all(&|r, n| gaussian(se, r, n)),
            valid: all(&|r, n| uniform(sv, r, n)),
            dropout: if dropout {
                all(&|r, n| uniform(sd, r, n))
            } else {
                vec![1.0; n_episodes * n_frames]
            },
            noise: if noise {
                all(&|r, n| gaussian(seed, r, n))
            } else {
                zeros
            },
            n_frames,
        }
    }
}

/// The plant factors of episode r under randomization: `1 + pct/100 (2 U_i - 1)`, i = gain,
/// tau1, tau2, zero (`FlightModel.fine_plants`).
pub fn plant_factors(seed: u64, r: u64, pct: f64) -> [f64; 4] {
    let s = stream_seed(seed, STREAM_PLANT);
    let mut f = [0.0; 4];
    for (i, fi) in f.iter_mut().enumerate() {
        *fi = 1.0 + pct / 100.0 * (2.0 * uniform(s, r, i as u64) - 1.0);
    }
    f
}

impl FlightModel {
    /// `fly --sim`'s defaults with a flat radar table (examples and tests; the real table is
    /// `snnir/radar_error_model.json`); frames every 150 ms (n P M / dt = 9 n / 2 fine steps).
    pub fn flat_radar(n_ticks: usize, n_episodes: usize) -> FlightModel {
        let mut frames = Vec::new();
        for n in 1usize.. {
            let t = n as f64 * 0.15;
            let tick = (3 * n).div_ceil(4);
            if tick > n_ticks {
                break;
            }
            frames.push(Frame {
                tick,
                t,
                j: (9 * n / 2 - 6 * (tick - 1)).min(6),
            });
        }
        FlightModel {
            dt: 0.2,
            fine_steps: 6,
            plants: vec![
                [
                    -1.990293321618669,
                    0.990311599031747,
                    -0.000969428630164 * 10.0 / 3.3,
                    0.001018772629138 * 10.0 / 3.3
                ];
                n_episodes
            ],
            h0: vec![1.0; n_episodes],
            floor: 0.0,
            frames,
            radar: RadarTable {
                altitude: vec![0.05, 0.2, 4.5],
                p_valid: vec![0.0, 0.95, 0.95],
                bias: vec![0.0, 0.0, 0.01],
                sd: vec![0.05, 0.02, 0.03],
            },
            noise_std: 0.0,
            dropout: 0.05,
            filter: FilterSpec {
                method: FilterMethod::Median,
                window: 3,
                keep: 3,
                min_readings: 3,
                max_climb_rate: 1.0,
                margin: 0.15,
                stale_timeout: 1.0,
                reacquire: 5,
                gate: (0.2, 4.0),
            },
            actuator: ActuatorSpec {
                u_max: 3.3,
                speed_max: 10.0,
                dead_zone: 0.9,
                hysteresis: 0.3,
                duty_levels: 0,
                servo_flip_s: 0.3,
                up_deg: 0.0,
                down_deg: 180.0,
                substep: 0.01,
            },
            supervisor: SupervisorSpec {
                stale_timeout: 0.5,
                zero_s: 1.0,
                descent_u: -0.35,
                descent_s: 20.0,
                resume_valid: 3,
                envelope: (0.0, 4.0),
                envelope_u: 0.5,
            },
        }
    }

    fn check(&self, n_episodes: usize, n_ticks: usize) -> Result<()> {
        if self.plants.len() != n_episodes || self.h0.len() != n_episodes {
            return invalid(format!(
                "the flight model needs a plant and a start altitude per episode ({n_episodes})"
            ));
        }
        if self.fine_steps == 0 || self.dt.is_nan() || self.dt <= 0.0 {
            return invalid("the flight model needs dt > 0 and fine_steps >= 1");
        }
        let f = &self.filter;
        if !(1..=MAX_WINDOW).contains(&f.window) || !(1..=MAX_WINDOW).contains(&f.reacquire) {
            return invalid(format!(
                "filter window and reacquire must be in 1..={MAX_WINDOW}"
            ));
        }
        let t = &self.radar;
        let n = t.altitude.len();
        if n == 0 || t.p_valid.len() != n || t.bias.len() != n || t.sd.len() != n {
            return invalid("the radar table's columns must have one equal, non-zero length");
        }
        if t.altitude.windows(2).any(|w| w[0] >= w[1] || w[1].is_nan()) {
            return invalid("the radar table's altitudes must increase");
        }
        let mut prev = (1, 0);
        for fr in &self.frames {
            if fr.tick < prev.0 || fr.tick > n_ticks || fr.j > self.fine_steps {
                return invalid("the frame timeline must be in tick order within the ticks");
            }
            prev = (fr.tick, fr.j);
        }
        let a = &self.actuator;
        if !(a.u_max > 0.0 && a.speed_max > 0.0 && a.substep > 0.0 && a.servo_flip_s >= 0.0) {
            return invalid("actuator u_max, speed_max and substep must be > 0, flip time >= 0");
        }
        Ok(())
    }
}

/// Flight-model scores of each genome on each episode.
pub fn evaluate(
    layout: &GenomeLayout,
    genomes: &[f64],
    fl: &Flight,
    parallel: bool,
) -> Result<Scores> {
    let n = check_genomes(genomes, layout.size)?;
    let (r, k) = (fl.n_episodes, fl.n_ticks);
    if r == 0 || k == 0 || fl.refs.len() != r * k {
        return invalid(format!(
            "references must be (episodes, ticks), got {} values for {r}x{k}",
            fl.refs.len()
        ));
    }
    if let Some(i) = fl.refs.iter().position(|v| !v.is_finite()) {
        return invalid(format!("references must be finite (index {i})"));
    }
    fl.model.check(r, k)?;
    let m = fl.model;
    let draws = Draws::new(
        fl.seed,
        r,
        m.frames.len(),
        m.dropout > 0.0,
        m.noise_std != 0.0,
    );
    let groups = Groups::<f64, LANES>::new(&layout.genes, layout.size, genomes, layout.u_max)?;
    let ctx = Ctx {
        fl,
        draws: &draws,
        table: Table::new(&m.radar),
    };
    Ok(run_groups(&groups, n, &ctx, parallel))
}

struct Ctx<'a> {
    fl: &'a Flight<'a>,
    draws: &'a Draws,
    table: Table<'a>,
}

impl LaneEpisodes<LANES> for Ctx<'_> {
    fn n_episodes(&self) -> usize {
        self.fl.n_episodes
    }

    #[inline(always)]
    fn episode<C: Controller<LANES>>(&self, c: &C, e: usize) -> ([f64; LANES], [f64; LANES]) {
        episode(c, self, e)
    }
}

const WAIT: u8 = 0;
const FLY: u8 = 1;
const ZERO: u8 = 2;
const DESCENT: u8 = 3;
const OFF: u8 = 4;
const ENVELOPE: u8 = 5;

/// The bodies of a lane group, structure of arrays: the fine plant (h = h0 + x), the
/// simulator's actuator (its servo side, angle, command and the volts it gives), stepped
/// together with selects (the servo's travel and the floor are per-lane masks).
struct Body<const L: usize> {
    h0: [f64; L],
    x: [f64; L],
    x_prev: [f64; L],
    v_prev: [f64; L],
    sim_dir: [f64; L],
    angle: [f64; L],
    u: [f64; L],
    volts: [f64; L],
    target: [f64; L],
    sign: [f64; L],
    /// The command must be mapped again (a new u, a floor contact) before the next step.
    dirty: bool,
}

/// Constants of the fine steps.
struct Fine {
    d: [f64; 4],
    n: usize,
    n_sub: usize,
    /// The servo's travel per substep (degrees).
    travel: f64,
}

impl Fine {
    fn new(m: &FlightModel, d: [f64; 4]) -> Self {
        let s = &m.actuator;
        let dt_f = m.dt / m.fine_steps as f64;
        let n_sub = ((dt_f / s.substep - 1e-9).ceil() as usize).max(1);
        let rate = (s.down_deg - s.up_deg).abs() / s.servo_flip_s;
        Fine {
            d,
            n: m.fine_steps,
            n_sub,
            travel: rate * (dt_f / n_sub as f64),
        }
    }
}

impl<const L: usize> Body<L> {
    fn new(h0: f64, up_deg: f64) -> Self {
        Body {
            h0: [h0; L],
            x: [0.0; L],
            x_prev: [0.0; L],
            v_prev: [0.0; L],
            sim_dir: [1.0; L],
            angle: [up_deg; L],
            u: [0.0; L],
            volts: [0.0; L],
            target: [up_deg; L],
            sign: [1.0; L],
            dirty: true,
        }
    }

    #[inline(always)]
    fn h(&self, l: usize) -> f64 {
        self.h0[l] + self.x[l]
    }

    /// `_Actuator._command` on every lane.
    #[inline(always)]
    fn command(&mut self, s: &ActuatorSpec) {
        for l in 0..L {
            let (u, dir) = saturate(s, self.u[l], self.sim_dir[l]);
            self.sim_dir[l] = dir;
            let (speed, duty) = duty_of(s, u, dir);
            let mut speed = speed;
            if s.duty_levels != 0 {
                let sp = (45.0 * duty - 6.375) / 3.625;
                speed = if duty <= 0.0 || sp < s.dead_zone || sp <= 0.0 {
                    0.0
                } else {
                    min(sp, s.speed_max)
                };
            }
            self.volts[l] = (if duty == 0.0 { 0.0 } else { speed }) * s.u_max / s.speed_max;
            let up = dir > 0.0;
            self.target[l] = if up { s.up_deg } else { s.down_deg };
            self.sign[l] = if s.down_deg != s.up_deg && !up {
                -1.0
            } else {
                1.0
            };
        }
        self.dirty = false;
    }

    /// Fine steps `from .. to` of this tick, then the floor (`_World.advance_to`).
    #[inline(always)]
    fn advance(&mut self, m: &FlightModel, f: &Fine, from: usize, to: usize) {
        let s = &m.actuator;
        let [d1, d2, n1, n2] = f.d;
        for _ in from..to.min(f.n) {
            if self.dirty {
                self.command(s);
            }
            let mut v = [0.0; L];
            let mut moving = false;
            for l in 0..L {
                moving |= self.angle[l] != self.target[l];
            }
            if s.servo_flip_s == 0.0 || !moving {
                for l in 0..L {
                    self.angle[l] = self.target[l];
                    v[l] = self.volts[l] * self.sign[l];
                }
            } else {
                let mut acc = [0.0; L];
                let mut a = self.angle;
                for _ in 0..f.n_sub {
                    for l in 0..L {
                        let a0 = a[l];
                        let d = self.target[l] - a0;
                        a[l] = if d.abs() <= f.travel {
                            self.target[l]
                        } else {
                            a0 + f.travel.copysign(d)
                        };
                        acc[l] += vertical(s, 0.5 * (a0 + a[l]));
                    }
                }
                for l in 0..L {
                    let mv = self.angle[l] != self.target[l];
                    v[l] = self.volts[l]
                        * if mv {
                            acc[l] / f.n_sub as f64
                        } else {
                            self.sign[l]
                        };
                    self.angle[l] = if mv { a[l] } else { self.target[l] };
                }
            }
            for l in 0..L {
                let x_new = -d1 * self.x[l] - d2 * self.x_prev[l] + n1 * v[l] + n2 * self.v_prev[l];
                self.x_prev[l] = self.x[l];
                self.x[l] = x_new;
                self.v_prev[l] = v[l];
            }
        }
        let mut hit_any = false;
        for l in 0..L {
            let hit = self.h0[l] + self.x[l] < m.floor;
            hit_any |= hit;
            self.h0[l] = if hit { m.floor } else { self.h0[l] };
            self.x[l] = if hit { 0.0 } else { self.x[l] };
            self.x_prev[l] = if hit { 0.0 } else { self.x_prev[l] };
            self.v_prev[l] = if hit { 0.0 } else { self.v_prev[l] };
            self.sim_dir[l] = if hit { 1.0 } else { self.sim_dir[l] };
            self.angle[l] = if hit { s.up_deg } else { self.angle[l] };
        }
        self.dirty |= hit_any;
    }
}

/// The sensing side of one lane: the loop's mapping, filter, last valid frame, supervisor.
#[derive(Clone, Copy)]
struct World {
    // the loop's mapping
    loop_dir: f64,
    // the filter
    buf: [f64; MAX_WINDOW],
    count: usize,
    t_last: f64,
    est: f64,
    t_est: f64,
    rej_t: [f64; MAX_WINDOW],
    rej_r: [f64; MAX_WINDOW],
    n_rej: usize,
    altitude: f64,
    t_valid: f64,
    // the supervisor
    mode: u8,
    t_fault: f64,
    valid_run: u32,
    resumed: bool,
}

impl World {
    fn new() -> Self {
        World {
            loop_dir: 1.0,
            buf: [f64::NAN; MAX_WINDOW],
            count: 0,
            t_last: f64::NAN,
            est: f64::NAN,
            t_est: f64::NAN,
            rej_t: [f64::NAN; MAX_WINDOW],
            rej_r: [f64::NAN; MAX_WINDOW],
            n_rej: 0,
            altitude: f64::NAN,
            t_valid: f64::NEG_INFINITY,
            mode: WAIT,
            t_fault: f64::NAN,
            valid_run: 0,
            resumed: false,
        }
    }

    /// A radar frame at `t` (`run_flight`'s frame body and `_Filter.update`).
    #[allow(clippy::too_many_arguments)]
    fn frame(
        &mut self,
        m: &FlightModel,
        table: &Table,
        h: f64,
        t: f64,
        g: f64,
        u: f64,
        d: f64,
        nz: f64,
    ) {
        let keep = m.dropout <= 0.0 || m.dropout.is_nan() || d >= m.dropout;
        let hr = max(h, 0.05);
        let (pv, bias, sd) = table.at(hr);
        let mut reading = hr + bias + sd * g;
        if m.noise_std != 0.0 {
            reading += m.noise_std * nz;
        }
        let f = &m.filter;
        let valid = u < pv && reading >= f.gate.0 && reading <= f.gate.1;
        self.filter(f, t, reading, valid, keep);
        if valid && keep {
            self.t_valid = t;
        }
    }

    fn accept(&mut self, w: usize, t: f64, r: f64) {
        if self.count >= w {
            self.buf.copy_within(1..w, 0);
        }
        self.buf[self.count.min(w - 1)] = r;
        self.count = (self.count + 1).min(w);
        self.t_last = t;
        self.n_rej = 0;
    }

    fn filter(&mut self, s: &FilterSpec, t: f64, r: f64, valid: bool, live: bool) {
        let (w, q) = (s.window, s.reacquire);
        let inside = valid && live && r.is_finite() && r >= s.gate.0 && r <= s.gate.1;
        let has_est = !self.est.is_nan();
        let plaus = !has_est
            || (r - self.est).abs()
                <= s.margin + s.max_climb_rate * (t - if has_est { self.t_est } else { t }).abs();
        if inside && plaus {
            self.accept(w, t, r);
        }
        if inside && !plaus {
            if self.n_rej >= q {
                self.rej_t.copy_within(1..q, 0);
                self.rej_r.copy_within(1..q, 0);
            }
            let pos = self.n_rej.min(q - 1);
            self.rej_t[pos] = t;
            self.rej_r[pos] = r;
            self.n_rej = (self.n_rej + 1).min(q);
            if self.n_rej >= q {
                let (r0, t0) = (self.rej_r[0], self.rej_t[0]);
                let ok = (1..q).all(|i| {
                    (self.rej_r[i] - r0).abs()
                        <= s.margin + s.max_climb_rate * (self.rej_t[i] - t0).abs()
                });
                if ok {
                    self.buf = [f64::NAN; MAX_WINDOW];
                    self.count = 0;
                    let (rt, rr) = (self.rej_t, self.rej_r);
                    for i in 0..q {
                        self.accept(w, rt[i], rr[i]);
                    }
                }
            }
        }
        // staleness and the estimate run for every frame that arrived (a dropped one: none)
        let stale = live && !self.t_last.is_nan() && t - self.t_last > s.stale_timeout;
        if stale {
            self.buf = [f64::NAN; MAX_WINDOW];
            self.count = 0;
            self.t_last = f64::NAN;
            self.est = f64::NAN;
        }
        let ready = live && !stale && self.count >= s.min_readings;
        if ready {
            let est = self.combine(s);
            self.est = est;
            self.t_est = t;
            self.altitude = est;
        } else if live {
            self.altitude = f64::NAN;
        }
    }

    /// `_Filter._combine` (numpy sorts NaN, the empty slots, last).
    fn combine(&self, s: &FilterSpec) -> f64 {
        let w = s.window;
        let c = self.count.max(1);
        if s.method == FilterMethod::Last {
            return self.buf[c - 1];
        }
        // numpy sorts NaN (the empty slots) last; readings are finite (the gate), so NaN as
        // +inf sorts the same, with a branch-free odd-even transposition network
        let mut v = [f64::INFINITY; MAX_WINDOW];
        for i in 0..w {
            v[i] = if self.buf[i].is_nan() {
                f64::INFINITY
            } else {
                self.buf[i]
            };
        }
        let v = &mut v[..w];
        for pass in 0..w {
            let mut i = pass % 2;
            while i + 1 < w {
                let (a, b) = (v[i], v[i + 1]);
                v[i] = a.min(b);
                v[i + 1] = a.max(b);
                i += 2;
            }
        }
        if s.method == FilterMethod::Median {
            return 0.5 * (v[(c - 1) / 2] + v[c / 2]);
        }
        let k = ((c * s.keep) as f64 / w as f64).round_ties_even().max(1.0) as usize;
        let lo = (c - k.min(c)) / 2;
        let mut acc = 0.0;
        for (i, &x) in v.iter().enumerate() {
            let x = if x == f64::INFINITY { 0.0 } else { x };
            acc += if i >= lo && i < lo + k { x } else { 0.0 };
        }
        acc / k as f64
    }

    /// `_Supervisor.update`: the override (NaN: none); sets mode and resumed.
    fn supervise(&mut self, s: &SupervisorSpec, t: f64, alt: f64, fresh: bool) -> f64 {
        let (lo, hi) = s.envelope;
        let mut out = f64::NAN;
        self.resumed = false;
        if !fresh {
            if self.mode == FLY || self.mode == ENVELOPE {
                self.t_fault = t;
                self.mode = ZERO;
            }
            if self.mode == ZERO && t - self.t_fault >= s.zero_s - 1e-9 {
                self.mode = DESCENT;
            }
            if self.mode == DESCENT && t - self.t_fault >= s.zero_s + s.descent_s - 1e-9 {
                self.mode = OFF;
            }
            self.valid_run = 0;
            return if self.mode == DESCENT {
                s.descent_u
            } else {
                0.0
            };
        }
        let waiting = matches!(self.mode, WAIT | ZERO | DESCENT | OFF);
        if waiting {
            self.valid_run += 1;
            if self.valid_run < s.resume_valid {
                return if self.mode == DESCENT {
                    s.descent_u
                } else {
                    0.0
                };
            }
            self.resumed = true;
            self.mode = FLY;
        }
        if !(alt >= lo && alt <= hi) {
            self.mode = ENVELOPE;
            out = if alt < lo {
                s.envelope_u
            } else {
                -s.envelope_u
            };
        } else if self.mode == ENVELOPE {
            self.resumed = true;
            self.mode = FLY;
        }
        out
    }
}

/// numpy's `minimum` / `maximum` on finite values.
#[inline(always)]
fn min(a: f64, b: f64) -> f64 {
    if a < b {
        a
    } else {
        b
    }
}

#[inline(always)]
fn max(a: f64, b: f64) -> f64 {
    if a > b {
        a
    } else {
        b
    }
}

/// The mapping's saturation and servo side (`_Mapping.command`): (u_s, direction).
#[inline(always)]
fn saturate(s: &ActuatorSpec, u: f64, dir: f64) -> (f64, f64) {
    let u = min(max(u, -s.u_max), s.u_max);
    let dir = if u > s.hysteresis {
        1.0
    } else if u < -s.hysteresis {
        -1.0
    } else {
        dir
    };
    (u, dir)
}

/// `_Mapping.duty_of`: (speed, duty).
#[inline(always)]
fn duty_of(s: &ActuatorSpec, u: f64, dir: f64) -> (f64, f64) {
    let speed = if u * dir > 0.0 {
        u.abs() * s.speed_max / s.u_max
    } else {
        0.0
    };
    let on = !(speed <= 0.0 || speed < s.dead_zone);
    let mut duty = (6.375 + 3.625 * min(speed, s.speed_max)) / 45.0;
    if s.duty_levels != 0 {
        let lv = s.duty_levels as f64;
        duty = (duty * lv).round_ties_even() / lv;
    }
    let duty = if on { min(max(duty, 0.0), 1.0) } else { 0.0 };
    (if duty == 0.0 { 0.0 } else { speed }, duty)
}

/// The vertical part of the thrust at a servo angle (`_Actuator._vertical`).
#[inline(always)]
fn vertical(s: &ActuatorSpec, angle: f64) -> f64 {
    let span = s.down_deg - s.up_deg;
    if span == 0.0 {
        return 1.0;
    }
    let x = (angle - s.up_deg) / span;
    if x <= 0.0 {
        1.0
    } else if x >= 1.0 {
        -1.0
    } else {
        crate::vmath::cos(std::f64::consts::PI * x)
    }
}

/// The radar table with numpy's interpolation slopes computed once (the same expression,
/// so the same bits) and an index guess for the search.
struct Table<'a> {
    t: &'a RadarTable,
    slopes: [Vec<f64>; 3],
    a0: f64,
    inv_step: f64,
}

impl<'a> Table<'a> {
    fn new(t: &'a RadarTable) -> Self {
        let a = &t.altitude;
        let n = a.len();
        let slope = |fp: &[f64]| -> Vec<f64> {
            (0..n.saturating_sub(1))
                .map(|j| (fp[j + 1] - fp[j]) / (a[j + 1] - a[j]))
                .collect()
        };
        Table {
            t,
            slopes: [slope(&t.p_valid), slope(&t.bias), slope(&t.sd)],
            a0: a[0],
            inv_step: if n > 1 {
                (n - 1) as f64 / (a[n - 1] - a[0])
            } else {
                0.0
            },
        }
    }

    /// `np.interp` of the three columns at `x`.
    #[inline(always)]
    fn at(&self, x: f64) -> (f64, f64, f64) {
        let t = self.t;
        let a = &t.altitude;
        let n = a.len();
        if x.is_nan() {
            return (f64::NAN, f64::NAN, f64::NAN);
        }
        if x < a[0] {
            return (t.p_valid[0], t.bias[0], t.sd[0]);
        }
        if x >= a[n - 1] {
            return (t.p_valid[n - 1], t.bias[n - 1], t.sd[n - 1]);
        }
        // the largest j with a[j] <= x (j < n - 1), from a guess on an even grid
        let mut j = (((x - self.a0) * self.inv_step) as usize).min(n - 2);
        while j > 0 && a[j] > x {
            j -= 1;
        }
        while j + 2 < n && a[j + 1] <= x {
            j += 1;
        }
        if a[j] == x {
            return (t.p_valid[j], t.bias[j], t.sd[j]);
        }
        let dx = x - a[j];
        (
            self.slopes[0][j] * dx + t.p_valid[j],
            self.slopes[1][j] * dx + t.bias[j],
            self.slopes[2][j] * dx + t.sd[j],
        )
    }
}

/// Episode `e` of a lane group: (RMSAE, TV) per lane.
#[inline(always)]
fn episode<C: Controller<LANES>>(c: &C, ctx: &Ctx, e: usize) -> ([f64; LANES], [f64; LANES]) {
    let fl = ctx.fl;
    let m = fl.model;
    let d = ctx.draws;
    let k_max = fl.n_ticks;
    let refs = &fl.refs[e * k_max..(e + 1) * k_max];
    let (lo, hi) = m.supervisor.envelope;
    let mut w = [World::new(); LANES];
    let mut body = Body::<LANES>::new(m.h0[e], m.actuator.up_deg);
    let fine = Fine::new(m, m.plants[e]);
    let mut st = c.state();
    let mut old = c.state();
    let mut sq = [0.0; LANES];
    let mut tv = [0.0; LANES];
    let mut u_prev = [0.0; LANES];
    let mut bad = [false; LANES];
    let row = e * d.n_frames;
    let mut fi = 0;
    let a = &m.actuator;
    for k in 1..=k_max {
        let mut j_done = 0;
        while fi < m.frames.len() && m.frames[fi].tick == k {
            let fr = m.frames[fi];
            let i = row + fi;
            let (g, u, dr, nz) = (d.error[i], d.valid[i], d.dropout[i], d.noise[i]);
            body.advance(m, &fine, j_done, fr.j);
            for (l, wl) in w.iter_mut().enumerate() {
                wl.frame(m, &ctx.table, body.h(l), fr.t, g, u, dr, nz);
            }
            j_done = j_done.max(fr.j);
            fi += 1;
        }
        let t_k = k as f64 * m.dt;
        let r_k = min(max(refs[k - 1], lo), hi);
        let mut active = [false; LANES];
        let mut reset = [false; LANES];
        let mut over = [0.0; LANES];
        let mut err = [0.0; LANES];
        body.advance(m, &fine, j_done, m.fine_steps);
        for l in 0..LANES {
            let wl = &mut w[l];
            let alt = wl.altitude;
            let has = !alt.is_nan();
            let fresh = has && t_k - wl.t_valid <= m.supervisor.stale_timeout + 1e-9;
            over[l] = wl.supervise(&m.supervisor, t_k, alt, fresh);
            active[l] = over[l].is_nan();
            reset[l] = active[l] && wl.resumed;
            err[l] = if active[l] {
                r_k - if has { alt } else { 0.0 }
            } else {
                0.0
            };
        }
        let n_active = active.iter().filter(|&&b| b).count();
        let mut u = [0.0; LANES];
        if n_active > 0 {
            if n_active == LANES {
                c.reset(&mut st, &reset);
                u = c.step(&mut st, &err);
            } else {
                old.clone_from(&st);
                c.reset(&mut st, &reset);
                u = c.step(&mut st, &err);
                let idle = active.map(|b| !b);
                c.keep(&mut st, &old, &idle);
            }
        }
        for l in 0..LANES {
            let wl = &mut w[l];
            let ul = if active[l] {
                bad[l] |= !u[l].is_finite();
                if u[l].is_finite() {
                    u[l]
                } else {
                    0.0
                }
            } else {
                over[l]
            };
            let (u_s, dir) = saturate(a, ul, wl.loop_dir);
            wl.loop_dir = dir;
            let (_, duty) = duty_of(a, u_s, dir);
            body.u[l] = if duty > 0.0 { u_s } else { 0.0 };
            let dd = r_k - body.h(l);
            sq[l] += dd * dd;
            tv[l] += (u_s - u_prev[l]).abs();
            u_prev[l] = u_s;
        }
        body.dirty = true;
    }
    let mut rms = [0.0; LANES];
    for l in 0..LANES {
        let v = (sq[l] / k_max as f64).sqrt();
        rms[l] = if bad[l] || !v.is_finite() {
            f64::INFINITY
        } else {
            v
        };
    }
    (rms, tv)
}

#[cfg(test)]
mod tests {
    use super::super::testkit::{genomes, paper_snn};
    use super::*;

    fn run(n: usize, ticks: usize, parallel: bool) -> Scores {
        let m = FlightModel::flat_radar(ticks, 2);
        let refs: Vec<f64> = (0..2 * ticks)
            .map(|k| 0.5 + ((k / 75) % 4) as f64 * 0.5)
            .collect();
        let fl = Flight {
            model: &m,
            refs: &refs,
            n_episodes: 2,
            n_ticks: ticks,
            seed: 7,
        };
        evaluate(&paper_snn(), &genomes(n, 99), &fl, parallel).unwrap()
    }

    #[test]
    fn lanes_do_not_depend_on_neighbours_or_threads() {
        let a = run(19, 300, true);
        let b = run(19, 300, false);
        assert_eq!(a, b);
        let one = run(1, 300, false);
        assert_eq!(one.rmsae[..], a.rmsae[..2]);
        assert!(a.rmsae.iter().all(|v| v.is_finite() && *v > 0.0), "{a:?}");
    }

    /// `cargo test --release -p neuroblimp-kernel flight_profile -- --ignored`, under
    /// callgrind for the instructions per network step (BENCHMARKS.md).
    #[test]
    #[ignore]
    fn flight_profile() {
        let s = run(96, 750, false);
        assert!(s.rmsae.iter().all(|v| !v.is_nan()));
    }
}
