//! `TanhReadout`: the non-spiking output neuron (SPEC section 2).
//!
//! Float: `u = u_max * tanh(sum_i w[i] * X[i])`, summed left to right.
//! Fixed: `acc = sum_i w_q[i] * X_q[i]` (i64), `idx = clamp((acc + 2^(k-1)) >> k, +-M)`,
//! `u = sign(idx) * LUT[|idx|] * u_scale` with `u_scale = u_max / 32767` and snnir's 16-bit
//! table `LUT[i] = round(32767 * tanh(i / 2^10))`, `M = len(LUT) - 1`.

use crate::error::{check_len, invalid, Result};
use crate::real::Real;

#[derive(Debug, Clone)]
pub struct TanhReadout<F: Real> {
    w: Vec<F>,
    u_max: F,
}

impl<F: Real> TanhReadout<F> {
    pub const TYPE: &'static str = "TanhReadout";

    pub fn new(w: &[f64], u_max: f64) -> Result<Self> {
        if w.is_empty() {
            return invalid("readout weights: need at least one");
        }
        check_len("w_out", w, w.len())?;
        check_u_max(u_max)?;
        Ok(TanhReadout {
            w: w.iter().map(|&v| F::from_f64(v)).collect(),
            u_max: F::from_f64(u_max),
        })
    }

    #[inline(always)]
    pub fn output(&self, x: &[F]) -> F {
        let mut acc = self.w[0] * x[0];
        for i in 1..self.w.len() {
            acc = acc + self.w[i] * x[i];
        }
        self.u_max * acc.tanh()
    }
}

pub(crate) fn check_u_max(u_max: f64) -> Result<()> {
    if !(u_max.is_finite() && u_max > 0.0) {
        return invalid(format!("u_max must be a finite number > 0, got {u_max}"));
    }
    Ok(())
}

#[derive(Debug, Clone)]
pub struct TanhReadoutFixed {
    w_q: Vec<i64>,
    shift: u32,
    lut: Vec<i64>,
    u_scale: f64,
}

impl TanhReadoutFixed {
    pub const TYPE: &'static str = "TanhReadout";

    pub fn new(w_q: &[i64], shift: u32, lut: &[i64], u_max: f64) -> Result<Self> {
        check_u_max(u_max)?;
        if w_q.is_empty() || lut.len() < 2 || shift > 62 {
            return invalid("fixed readout: needs weights, a table and a shift in [0, 62]");
        }
        if lut[0] != 0 || lut.iter().any(|&t| !(0..=32767).contains(&t)) {
            return invalid("fixed readout: the tanh table must start at 0 and hold 0..32767");
        }
        Ok(TanhReadoutFixed {
            w_q: w_q.to_vec(),
            shift,
            lut: lut.to_vec(),
            u_scale: u_max / 32767.0,
        })
    }

    /// The table index for accumulator `acc`: rounded shift, then clamp.
    #[inline(always)]
    pub fn index(&self, acc: i64) -> i64 {
        let m = (self.lut.len() - 1) as i64;
        let idx = if self.shift > 0 {
            (acc + (1i64 << (self.shift - 1))) >> self.shift
        } else {
            acc
        };
        idx.clamp(-m, m)
    }

    #[inline(always)]
    pub fn output(&self, x: &[i64]) -> f64 {
        let mut acc = self.w_q[0] * x[0];
        for i in 1..self.w_q.len() {
            acc += self.w_q[i] * x[i];
        }
        let idx = self.index(acc);
        let t = self.lut[idx.unsigned_abs() as usize] * idx.signum();
        t as f64 * self.u_scale
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn float_readout_sums_left_to_right() {
        let r = TanhReadout::<f64>::new(&[1.0, -2.0], 3.3).unwrap();
        assert_eq!(r.output(&[0.5, 0.25]), 3.3 * 0.0f64.tanh());
        assert_eq!(r.output(&[1.0, 0.0]), 3.3 * 1.0f64.tanh());
    }

    #[test]
    fn fixed_readout_rounds_and_clamps() {
        let lut = [0, 100, 200, 300];
        let r = TanhReadoutFixed::new(&[1], 2, &lut, 3.3).unwrap();
        assert_eq!(r.index(5), 1); // (5 + 2) >> 2
        assert_eq!(r.index(6), 2);
        assert_eq!(r.index(-6), -1); // (-6 + 2) >> 2 = -1
        assert_eq!(r.index(1000), 3);
        assert_eq!(r.index(-1000), -3);
        assert_eq!(r.output(&[-1000]), -300.0 * (3.3 / 32767.0));
    }
}
