//! `Trace`: spike traces of the hidden layer (SPEC section 2).
//!
//! Float: `X[i] = tau_t[i] * X[i]`, then `X[i] += alpha_t[i]` only where `z[i]` (adding
//! `alpha_t * 0` adds nothing, so this equals `tau_t * X + alpha_t * z` bit for bit).
//! Fixed: a non-spiking Lava LIF compartment per trace, fed through a diagonal Dense whose
//! weight is the trace's 8-bit `alpha_t` mantissa; the quantization pass guarantees that the
//! trace never reaches `vth << 6`.

use super::fixedpt::{lif_compartment, weight_shift, LifGroup};
use super::lif::check_group_ranges;
use crate::error::{check_all, check_len, invalid, Result};
use crate::real::Real;

#[derive(Debug, Clone)]
pub struct Trace<F: Real> {
    tau_t: Vec<F>,
    alpha_t: Vec<F>,
}

impl<F: Real> Trace<F> {
    pub const TYPE: &'static str = "Trace";

    pub fn new(tau_t: &[f64], alpha_t: &[f64]) -> Result<Self> {
        check_len("tau_t", tau_t, tau_t.len())?;
        check_len("alpha_t", alpha_t, tau_t.len())?;
        check_all(
            "tau_t",
            tau_t,
            |t| (0.0..=1.0).contains(&t),
            "decay must be in [0, 1]",
        )?;
        check_all("alpha_t", alpha_t, |a| a >= 0.0, "alpha must be >= 0")?;
        Ok(Trace {
            tau_t: tau_t.iter().map(|&t| F::from_f64(t)).collect(),
            alpha_t: alpha_t.iter().map(|&t| F::from_f64(t)).collect(),
        })
    }

    pub fn len(&self) -> usize {
        self.tau_t.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tau_t.is_empty()
    }

    #[inline(always)]
    pub fn step(&self, x: &mut [F], z: &[bool]) {
        for i in 0..self.tau_t.len() {
            let xi = self.tau_t[i] * x[i];
            x[i] = if z[i] { xi + self.alpha_t[i] } else { xi };
        }
    }
}

#[derive(Debug, Clone)]
pub struct TraceFixed {
    a_q: Vec<i64>,
    groups: Vec<LifGroup>,
}

impl TraceFixed {
    pub const TYPE: &'static str = "Trace";

    pub fn new(a_q: &[i64], groups: Vec<LifGroup>) -> Result<Self> {
        if a_q.len() != groups.len() {
            return invalid("fixed Trace: one weight and one group per trace");
        }
        check_group_ranges(&groups, "trace")?;
        Ok(TraceFixed {
            a_q: a_q.to_vec(),
            groups,
        })
    }

    /// Returns the number of trace spikes (zero for a network from the quantization pass).
    #[inline(always)]
    pub fn step(&self, u: &mut [i64], x: &mut [i64], z: &[bool]) -> u64 {
        let mut spikes = 0;
        for i in 0..self.a_q.len() {
            let g = &self.groups[i];
            let a = if z[i] {
                weight_shift(self.a_q[i], g.weight_exp)
            } else {
                0
            };
            spikes += lif_compartment(&mut u[i], &mut x[i], a, g) as u64;
        }
        spikes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn float_trace_adds_alpha_on_spikes_only() {
        let tr = Trace::<f64>::new(&[0.5, 1.0], &[2.0, 0.25]).unwrap();
        let mut x = [1.0, 1.0];
        tr.step(&mut x, &[true, false]);
        assert_eq!(x, [2.5, 1.0]);
        tr.step(&mut x, &[false, true]);
        assert_eq!(x, [1.25, 1.25]);
    }

    #[test]
    fn fixed_trace_integrates_without_spiking() {
        let g = LifGroup {
            du: 4095,
            dv: 1,
            vth: 131071,
            bias: 0,
            weight_exp: 0,
        };
        let tr = TraceFixed::new(&[31], vec![g]).unwrap();
        let (mut u, mut x) = ([0i64], [0i64]);
        let mut spikes = 0;
        for _ in 0..200_000 {
            spikes += tr.step(&mut u, &mut x, &[true]);
        }
        assert_eq!(spikes, 0);
        assert!(x[0] < 131071 << 6);
        assert!(x[0] > 31 * 64 * 4000);
    }
}
