//! One network compiled for the CPU: `Kernel`, the controller protocol of SPEC's executors.
//!
//! `step(e)` runs one control step; nothing is allocated per step (all buffers live in the
//! kernel). Counters follow `crate::counters`: a step only counts itself and its spikes.

pub mod dense;
pub mod encoder;
pub mod fixedpt;
pub mod lif;
pub mod pid;
pub mod readout;
pub mod trace;

use crate::counters::{CountModel, Counts};
use crate::error::{invalid, KernelError, Result};
use crate::real::Real;
use dense::{DenseTanh, LinearClamp};
use encoder::PositionEncoder;
use fixedpt::LifGroup;
use lif::{Lif, LifFixed};
use pid::{Pid, PidState};
use readout::{TanhReadout, TanhReadoutFixed};
use trace::{Trace, TraceFixed};

/// Parameters of a float SNN, shapes as in the IR (`w_in` is (H, N) row-major).
#[derive(Debug, Clone)]
pub struct SnnParams<'a> {
    pub edges: &'a [f64],
    pub w_in: &'a [f64],
    pub theta: &'a [f64],
    pub tau_v: &'a [f64],
    pub alpha_v: &'a [f64],
    pub tau_t: &'a [f64],
    pub alpha_t: &'a [f64],
    pub w_out: &'a [f64],
    pub u_max: f64,
}

/// Parameters of a quantized SNN, flattened per neuron (see FORMATS.md, "Quantized networks").
#[derive(Debug, Clone)]
pub struct FixedSnnParams<'a> {
    pub edges: &'a [f64],
    /// (H, N) row-major integer weight mantissas of the hidden Dense groups.
    pub w_q: &'a [i64],
    /// The constants of each hidden neuron's group.
    pub hidden: Vec<LifGroup>,
    /// Diagonal trace weights (alpha_t mantissas), one per trace.
    pub a_q: &'a [i64],
    pub traces: Vec<LifGroup>,
    pub w_out_q: &'a [i64],
    pub shift: u32,
    pub lut: &'a [i64],
    pub u_max: f64,
}

#[derive(Debug, Clone)]
pub struct Snn<F: Real> {
    enc: PositionEncoder,
    lif: Lif<F>,
    trace: Trace<F>,
    out: TanhReadout<F>,
    v: Vec<F>,
    x: Vec<F>,
    z: Vec<bool>,
}

impl<F: Real> Snn<F> {
    pub fn new(p: &SnnParams) -> Result<Self> {
        let enc = PositionEncoder::new(p.edges)?;
        let n = enc.n_out();
        if !p.w_in.len().is_multiple_of(n) || p.w_in.is_empty() {
            return invalid(format!(
                "weights: expected H x {n} values, got {}",
                p.w_in.len()
            ));
        }
        let h = p.w_in.len() / n;
        let lif = Lif::new(p.w_in, h, n, p.theta, p.tau_v, p.alpha_v)?;
        let trace = Trace::new(p.tau_t, p.alpha_t)?;
        if trace.len() != h || p.w_out.len() != h {
            return invalid(format!(
                "trace and readout need {h} values (one per hidden neuron)"
            ));
        }
        let out = TanhReadout::new(p.w_out, p.u_max)?;
        Ok(Snn {
            enc,
            lif,
            trace,
            out,
            v: vec![F::ZERO; h],
            x: vec![F::ZERO; h],
            z: vec![false; h],
        })
    }

    #[inline(always)]
    fn step(&mut self, e: f64) -> (f64, u64) {
        let j = self.enc.index(e);
        let s = self.lif.step(&mut self.v, j, &mut self.z);
        self.trace.step(&mut self.x, &self.z);
        (self.out.output(&self.x).to_f64(), s)
    }
}

#[derive(Debug, Clone)]
pub struct SnnFixed {
    enc: PositionEncoder,
    lif: LifFixed,
    trace: TraceFixed,
    out: TanhReadoutFixed,
    u: Vec<i64>,
    v: Vec<i64>,
    ut: Vec<i64>,
    x: Vec<i64>,
    z: Vec<bool>,
}

impl SnnFixed {
    pub fn new(p: &FixedSnnParams) -> Result<Self> {
        let enc = PositionEncoder::new(p.edges)?;
        let n = enc.n_out();
        let h = p.hidden.len();
        if h == 0
            || p.w_q.len() != h * n
            || p.traces.len() != h
            || p.a_q.len() != h
            || p.w_out_q.len() != h
        {
            return invalid(format!(
                "fixed SNN: inconsistent sizes for {h} hidden neurons and {n} inputs"
            ));
        }
        let lif = LifFixed::new(p.w_q, h, n, p.hidden.clone())?;
        let trace = TraceFixed::new(p.a_q, p.traces.clone())?;
        let out = TanhReadoutFixed::new(p.w_out_q, p.shift, p.lut, p.u_max)?;
        Ok(SnnFixed {
            enc,
            lif,
            trace,
            out,
            u: vec![0; h],
            v: vec![0; h],
            ut: vec![0; h],
            x: vec![0; h],
            z: vec![false; h],
        })
    }

    #[inline(always)]
    fn step(&mut self, e: f64) -> (f64, u64) {
        let j = self.enc.index(e);
        let s = self.lif.step(&mut self.u, &mut self.v, j, &mut self.z);
        self.trace.step(&mut self.ut, &mut self.x, &self.z);
        (self.out.output(&self.x), s)
    }
}

#[derive(Debug, Clone)]
pub struct Ann<F: Real> {
    hidden: Vec<DenseTanh<F>>,
    out: LinearClamp<F>,
    a: Vec<F>,
    b: Vec<F>,
}

impl<F: Real> Ann<F> {
    /// `layers`: (W row-major, m, n, bias) per layer; the last is the clamped linear output.
    pub fn new(layers: &[(&[f64], usize, usize, &[f64])], u_max: f64) -> Result<Self> {
        let Some(((w_last, m_last, n_last, b_last), hidden)) = layers.split_last() else {
            return invalid("an ANN needs at least one layer");
        };
        if *m_last != 1 || b_last.len() != 1 {
            return invalid("the output layer has one output");
        }
        let mut width = 1;
        let mut hs = Vec::new();
        for (i, (w, m, n, b)) in hidden.iter().enumerate() {
            if *n != width {
                return invalid(format!(
                    "layer {i} expects {n} inputs, the previous layer gives {width}"
                ));
            }
            hs.push(DenseTanh::new(w, *m, *n, b)?);
            width = *m;
        }
        if *n_last != width {
            return invalid(format!(
                "the output layer expects {n_last} inputs, the previous layer gives {width}"
            ));
        }
        let widest = hs.iter().map(|d| d.shape().0).max().unwrap_or(1).max(1);
        Ok(Ann {
            hidden: hs,
            out: LinearClamp::new(w_last, b_last[0], u_max)?,
            a: vec![F::ZERO; widest],
            b: vec![F::ZERO; widest],
        })
    }

    pub fn shapes(&self) -> Vec<(usize, usize)> {
        let mut s: Vec<_> = self.hidden.iter().map(|d| d.shape()).collect();
        s.push((1, self.out.n_in()));
        s
    }

    /// One step (no finiteness check).
    #[inline(always)]
    pub fn step(&mut self, e: f64) -> f64 {
        self.a[0] = F::from_f64(e);
        let mut width = 1;
        for d in &self.hidden {
            let m = d.shape().0;
            d.forward(&self.a[..width], &mut self.b[..m]);
            std::mem::swap(&mut self.a, &mut self.b);
            width = m;
        }
        self.out.output(&self.a[..width]).to_f64()
    }
}

/// The executable of one network.
#[derive(Debug, Clone)]
pub enum Net {
    Snn64(Snn<f64>),
    Snn32(Snn<f32>),
    SnnFixed(SnnFixed),
    Ann64(Ann<f64>),
    Ann32(Ann<f32>),
    Pid64(Pid<f64>, PidState<f64>),
    Pid32(Pid<f32>, PidState<f32>),
}

/// A named piece of state, for `state()` / `set_state()`.
#[derive(Debug, Clone, PartialEq)]
pub enum StateValue {
    Float(Vec<f64>),
    Int(Vec<i64>),
    Bool(bool),
}

/// A compiled network with the controller protocol and SPEC's op counters.
#[derive(Debug, Clone)]
pub struct Kernel {
    net: Net,
    counts: CountModel,
    steps: u64,
    spikes: u64,
    last_spikes: u64,
    stepped: bool,
}

impl Kernel {
    pub fn snn_f64(p: &SnnParams) -> Result<Self> {
        let s = Snn::<f64>::new(p)?;
        let cm = CountModel::snn_float(s.enc.n_edges() as u64, s.v.len() as u64);
        Ok(Self::with(Net::Snn64(s), cm))
    }

    pub fn snn_f32(p: &SnnParams) -> Result<Self> {
        let s = Snn::<f32>::new(p)?;
        let cm = CountModel::snn_float(s.enc.n_edges() as u64, s.v.len() as u64);
        Ok(Self::with(Net::Snn32(s), cm))
    }

    pub fn snn_fixed(p: &FixedSnnParams) -> Result<Self> {
        let s = SnnFixed::new(p)?;
        let cm = CountModel::snn_fixed(s.enc.n_edges() as u64, s.v.len() as u64);
        Ok(Self::with(Net::SnnFixed(s), cm))
    }

    pub fn ann(
        layers: &[(&[f64], usize, usize, &[f64])],
        u_max: f64,
        f32_mode: bool,
    ) -> Result<Self> {
        if f32_mode {
            let a = Ann::<f32>::new(layers, u_max)?;
            let cm = CountModel::ann(&a.shapes());
            Ok(Self::with(Net::Ann32(a), cm))
        } else {
            let a = Ann::<f64>::new(layers, u_max)?;
            let cm = CountModel::ann(&a.shapes());
            Ok(Self::with(Net::Ann64(a), cm))
        }
    }

    pub fn pid(kp: f64, ki: f64, kd: f64, dt: f64, u_max: f64, f32_mode: bool) -> Result<Self> {
        let net = if f32_mode {
            Net::Pid32(Pid::new(kp, ki, kd, dt, u_max)?, PidState::default())
        } else {
            Net::Pid64(Pid::new(kp, ki, kd, dt, u_max)?, PidState::default())
        };
        Ok(Self::with(net, CountModel::pid()))
    }

    fn with(net: Net, counts: CountModel) -> Self {
        Kernel {
            net,
            counts,
            steps: 0,
            spikes: 0,
            last_spikes: 0,
            stepped: false,
        }
    }

    pub fn net(&self) -> &Net {
        &self.net
    }

    /// "snn", "ann" or "pid".
    pub fn kind(&self) -> &'static str {
        match self.net {
            Net::Snn64(_) | Net::Snn32(_) | Net::SnnFixed(_) => "snn",
            Net::Ann64(_) | Net::Ann32(_) => "ann",
            Net::Pid64(..) | Net::Pid32(..) => "pid",
        }
    }

    /// "f64", "f32" or "fixed".
    pub fn mode(&self) -> &'static str {
        match self.net {
            Net::Snn64(_) | Net::Ann64(_) | Net::Pid64(..) => "f64",
            Net::Snn32(_) | Net::Ann32(_) | Net::Pid32(..) => "f32",
            Net::SnnFixed(_) => "fixed",
        }
    }

    /// Number of hidden spiking neurons (0 for ANN and PID).
    pub fn n_hidden(&self) -> usize {
        match &self.net {
            Net::Snn64(s) => s.z.len(),
            Net::Snn32(s) => s.z.len(),
            Net::SnnFixed(s) => s.z.len(),
            _ => 0,
        }
    }

    /// The hidden spikes of the last step (empty for ANN and PID).
    pub fn last_spikes(&self) -> &[bool] {
        match &self.net {
            Net::Snn64(s) => &s.z,
            Net::Snn32(s) => &s.z,
            Net::SnnFixed(s) => &s.z,
            _ => &[],
        }
    }

    pub fn reset(&mut self) {
        match &mut self.net {
            Net::Snn64(s) => {
                s.v.fill(0.0);
                s.x.fill(0.0);
                s.z.fill(false);
            }
            Net::Snn32(s) => {
                s.v.fill(0.0);
                s.x.fill(0.0);
                s.z.fill(false);
            }
            Net::SnnFixed(s) => {
                for a in [&mut s.u, &mut s.v, &mut s.ut, &mut s.x] {
                    a.fill(0);
                }
                s.z.fill(false);
            }
            Net::Ann64(_) | Net::Ann32(_) => {}
            Net::Pid64(_, st) => *st = PidState::default(),
            Net::Pid32(_, st) => *st = PidState::default(),
        }
        self.steps = 0;
        self.spikes = 0;
        self.last_spikes = 0;
        self.stepped = false;
    }

    /// One step without the finiteness check (callers check; see `step`).
    #[inline(always)]
    pub fn step_unchecked(&mut self, e: f64) -> f64 {
        let (u, s) = match &mut self.net {
            Net::Snn64(n) => n.step(e),
            Net::Snn32(n) => n.step(e),
            Net::SnnFixed(n) => n.step(e),
            Net::Ann64(n) => (n.step(e), 0),
            Net::Ann32(n) => (n.step(e), 0),
            Net::Pid64(p, st) => (p.step(st, e), 0),
            Net::Pid32(p, st) => (p.step(st, e as f32).to_f64(), 0),
        };
        self.steps += 1;
        self.spikes += s;
        self.last_spikes = s;
        self.stepped = true;
        u
    }

    /// One control step: `u` for error `e`; a NaN or infinite error is an error.
    pub fn step(&mut self, e: f64) -> Result<f64> {
        if !e.is_finite() {
            return Err(KernelError::NonFinite { index: 0, value: e });
        }
        Ok(self.step_unchecked(e))
    }

    /// Many steps; `out[k]` is u for `errors[k]`. All errors are checked before any step.
    pub fn run(&mut self, errors: &[f64], out: &mut [f64]) -> Result<()> {
        check_errors(errors)?;
        for (o, &e) in out.iter_mut().zip(errors) {
            *o = self.step_unchecked(e);
        }
        Ok(())
    }

    /// Like `run`, also writing the hidden spikes of each step to `spikes` (T x H row-major).
    pub fn run_record(
        &mut self,
        errors: &[f64],
        out: &mut [f64],
        spikes: &mut [bool],
    ) -> Result<()> {
        check_errors(errors)?;
        let h = self.n_hidden();
        for (k, &e) in errors.iter().enumerate() {
            out[k] = self.step_unchecked(e);
            spikes[k * h..(k + 1) * h].copy_from_slice(self.last_spikes());
        }
        Ok(())
    }

    /// Op counters summed since the last reset.
    pub fn counters(&self) -> Counts {
        self.counts.total(self.steps, self.spikes)
    }

    /// Op counters of the last step (zeros before the first).
    pub fn step_counters(&self) -> Counts {
        if self.stepped {
            self.counts.step(self.last_spikes)
        } else {
            [0; 13]
        }
    }

    /// The state as named arrays.
    pub fn state(&self) -> Vec<(&'static str, StateValue)> {
        use StateValue::*;
        match &self.net {
            Net::Snn64(s) => vec![("v", Float(s.v.clone())), ("x", Float(s.x.clone()))],
            Net::Snn32(s) => vec![
                ("v", Float(s.v.iter().map(|&a| a as f64).collect())),
                ("x", Float(s.x.iter().map(|&a| a as f64).collect())),
            ],
            Net::SnnFixed(s) => vec![
                ("u", Int(s.u.clone())),
                ("v", Int(s.v.clone())),
                ("u_trace", Int(s.ut.clone())),
                ("x", Int(s.x.clone())),
            ],
            Net::Ann64(_) | Net::Ann32(_) => vec![],
            Net::Pid64(_, st) => vec![
                ("integral", Float(vec![st.integral])),
                ("e_prev", Float(vec![st.e_prev])),
                ("started", Bool(st.started)),
            ],
            Net::Pid32(_, st) => vec![
                ("integral", Float(vec![st.integral as f64])),
                ("e_prev", Float(vec![st.e_prev as f64])),
                ("started", Bool(st.started)),
            ],
        }
    }

    /// Set one named piece of state (same names and lengths as `state()`).
    pub fn set_state(&mut self, name: &str, value: StateValue) -> Result<()> {
        let current = self.state();
        let Some((_, cur)) = current.iter().find(|(n, _)| *n == name) else {
            let names: Vec<_> = current.iter().map(|(n, _)| *n).collect();
            return invalid(format!(
                "unknown state {name:?} (this kernel has {names:?})"
            ));
        };
        let ok = matches!(
            (cur, &value),
            (StateValue::Float(a), StateValue::Float(b)) if a.len() == b.len()
        ) || matches!((cur, &value), (StateValue::Int(a), StateValue::Int(b)) if a.len() == b.len())
            || matches!((cur, &value), (StateValue::Bool(_), StateValue::Bool(_)));
        if !ok {
            return invalid(format!("state {name:?}: expected a value like {cur:?}"));
        }
        if let StateValue::Float(b) = &value {
            if b.iter().any(|v| !v.is_finite()) {
                return invalid(format!("state {name:?} must be finite"));
            }
        }
        match (&mut self.net, name, value) {
            (Net::Snn64(s), "v", StateValue::Float(b)) => s.v.copy_from_slice(&b),
            (Net::Snn64(s), "x", StateValue::Float(b)) => s.x.copy_from_slice(&b),
            (Net::Snn32(s), "v", StateValue::Float(b)) => {
                s.v.iter_mut().zip(b).for_each(|(a, b)| *a = b as f32)
            }
            (Net::Snn32(s), "x", StateValue::Float(b)) => {
                s.x.iter_mut().zip(b).for_each(|(a, b)| *a = b as f32)
            }
            (Net::SnnFixed(s), n, StateValue::Int(b)) => {
                let dst = match n {
                    "u" => &mut s.u,
                    "v" => &mut s.v,
                    "u_trace" => &mut s.ut,
                    _ => &mut s.x,
                };
                if b.iter().any(|&q| !(-(1 << 23)..=(1 << 23)).contains(&q)) {
                    return invalid(format!("state {n:?} must be 24-bit"));
                }
                dst.copy_from_slice(&b);
            }
            (Net::Pid64(_, st), n, v) => match (n, v) {
                ("integral", StateValue::Float(b)) => st.integral = b[0],
                ("e_prev", StateValue::Float(b)) => st.e_prev = b[0],
                (_, StateValue::Bool(b)) => st.started = b,
                _ => unreachable!("checked above"),
            },
            (Net::Pid32(_, st), n, v) => match (n, v) {
                ("integral", StateValue::Float(b)) => st.integral = b[0] as f32,
                ("e_prev", StateValue::Float(b)) => st.e_prev = b[0] as f32,
                (_, StateValue::Bool(b)) => st.started = b,
                _ => unreachable!("checked above"),
            },
            _ => unreachable!("checked above"),
        }
        Ok(())
    }
}

/// The first non-finite error, as `KernelError::NonFinite`.
pub fn check_errors(errors: &[f64]) -> Result<()> {
    if let Some((index, &value)) = errors.iter().enumerate().find(|(_, e)| !e.is_finite()) {
        return Err(KernelError::NonFinite { index, value });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::counters::NAMES;
    use crate::genome::PAPER_EDGES as EDGES;

    fn paper_like() -> Kernel {
        let w: Vec<f64> = (0..50)
            .map(|k| ((k * 37) % 11) as f64 * 0.3 - 1.5)
            .collect();
        let p = SnnParams {
            edges: &EDGES,
            w_in: &w,
            theta: &[0.5, 0.3, 0.8, 0.1, 1.0],
            tau_v: &[0.9, 0.5, 0.0, 1.0, 0.7],
            alpha_v: &[1.0, 0.5, 2.0, 0.1, 1.5],
            tau_t: &[0.8, 0.2, 1.0, 0.5, 0.0],
            alpha_t: &[0.3, 1.0, 0.05, 2.0, 0.7],
            w_out: &[1.0, -0.5, 0.3, 0.2, -1.0],
            u_max: 3.3,
        };
        Kernel::snn_f64(&p).unwrap()
    }

    #[test]
    fn counters_are_linear_in_spikes() {
        let mut k = paper_like();
        let mut sum = [0u64; 13];
        for t in 0..100 {
            k.step((t as f64 * 0.37).sin()).unwrap();
            let c = k.step_counters();
            assert_eq!(c[4], k.last_spikes().iter().filter(|&&z| z).count() as u64);
            for (a, b) in sum.iter_mut().zip(c) {
                *a += b;
            }
        }
        assert_eq!(sum, k.counters());
        assert_eq!(NAMES[0], "steps");
        assert_eq!(k.counters()[0], 100);
    }

    #[test]
    fn reset_restores_the_first_run() {
        let mut k = paper_like();
        let errs: Vec<f64> = (0..200).map(|t| (t as f64 * 0.11).cos() * 0.6).collect();
        let mut a = vec![0.0; 200];
        let mut b = vec![0.0; 200];
        k.run(&errs, &mut a).unwrap();
        k.reset();
        k.run(&errs, &mut b).unwrap();
        assert_eq!(a, b);
        assert_eq!(k.counters()[0], 200);
    }

    #[test]
    fn nan_is_an_error_and_changes_nothing() {
        let mut k = paper_like();
        let mut out = [0.0; 3];
        assert!(matches!(
            k.run(&[0.1, f64::NAN, 0.2], &mut out),
            Err(KernelError::NonFinite { index: 1, .. })
        ));
        assert_eq!(k.counters()[0], 0);
        assert!(k.step(f64::INFINITY).is_err());
    }

    #[test]
    fn state_round_trips() {
        let mut k = paper_like();
        k.step(0.3).unwrap();
        let st = k.state();
        let mut k2 = paper_like();
        for (n, v) in st {
            k2.set_state(n, v).unwrap();
        }
        assert_eq!(k.step(0.1).unwrap(), k2.step(0.1).unwrap());
        assert!(k2.set_state("nope", StateValue::Float(vec![])).is_err());
        assert!(k2.set_state("v", StateValue::Float(vec![0.0])).is_err());
    }

    #[test]
    fn ann_and_pid_run() {
        let mut a = Kernel::ann(
            &[
                (&[1.0, -1.0, 0.5], 3, 1, &[0.0, 0.1, 0.2]),
                (&[1.0, 1.0, 1.0], 1, 3, &[0.0]),
            ],
            3.3,
            false,
        )
        .unwrap();
        let u = a.step(0.5).unwrap();
        let want = 0.5f64.tanh() + ((-0.5f64) + 0.1).tanh() + (0.25f64 + 0.2).tanh();
        assert_eq!(u, want);
        let mut p = Kernel::pid(1.0, 0.0, 0.0, 0.2, 3.3, true).unwrap();
        assert_eq!(p.step(0.25).unwrap(), 0.25);
        assert_eq!(p.counters()[5], 5);
    }
}
