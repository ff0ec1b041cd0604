//! `DenseTanh` and `LinearClamp`: the ANN baseline's layers (SPEC section 3).
//!
//! Per output row i: `y[i] = f((sum_j W[i][j] * x[j]) + b[i])`, summed left to right, with
//! `f = tanh` (DenseTanh) or `clip(., -u_max, u_max)` (LinearClamp, one output).

use super::readout::check_u_max;
use crate::error::{check_len, invalid, Result};
use crate::real::Real;

#[derive(Debug, Clone)]
pub struct DenseTanh<F: Real> {
    m: usize,
    n: usize,
    w: Vec<F>, // (m, n) row-major
    b: Vec<F>,
}

#[inline(always)]
fn affine<F: Real>(w: &[F], b: F, x: &[F]) -> F {
    let mut acc = w[0] * x[0];
    for j in 1..w.len() {
        acc = acc + w[j] * x[j];
    }
    acc + b
}

impl<F: Real> DenseTanh<F> {
    pub const TYPE: &'static str = "DenseTanh";

    pub fn new(w: &[f64], m: usize, n: usize, b: &[f64]) -> Result<Self> {
        if m == 0 || n == 0 {
            return invalid("DenseTanh: needs at least one row and column");
        }
        check_len("weights", w, m * n)?;
        check_len("bias", b, m)?;
        Ok(DenseTanh {
            m,
            n,
            w: w.iter().map(|&v| F::from_f64(v)).collect(),
            b: b.iter().map(|&v| F::from_f64(v)).collect(),
        })
    }

    pub fn shape(&self) -> (usize, usize) {
        (self.m, self.n)
    }

    #[inline(always)]
    pub fn forward(&self, x: &[F], y: &mut [F]) {
        for i in 0..self.m {
            y[i] = affine(&self.w[i * self.n..(i + 1) * self.n], self.b[i], x).tanh();
        }
    }
}

#[derive(Debug, Clone)]
pub struct LinearClamp<F: Real> {
    w: Vec<F>,
    b: F,
    u_max: F,
}

impl<F: Real> LinearClamp<F> {
    pub const TYPE: &'static str = "LinearClamp";

    pub fn new(w: &[f64], b: f64, u_max: f64) -> Result<Self> {
        if w.is_empty() {
            return invalid("LinearClamp: needs at least one input");
        }
        check_len("weights", w, w.len())?;
        check_len("bias", &[b], 1)?;
        check_u_max(u_max)?;
        Ok(LinearClamp {
            w: w.iter().map(|&v| F::from_f64(v)).collect(),
            b: F::from_f64(b),
            u_max: F::from_f64(u_max),
        })
    }

    pub fn n_in(&self) -> usize {
        self.w.len()
    }

    #[inline(always)]
    pub fn output(&self, x: &[F]) -> F {
        clamp(affine(&self.w, self.b, x), self.u_max)
    }
}

/// `np.clip(y, -u_max, u_max)`.
#[inline(always)]
pub(crate) fn clamp<F: Real>(y: F, u_max: F) -> F {
    let lo = F::ZERO - u_max;
    if y < lo {
        lo
    } else if y > u_max {
        u_max
    } else {
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dense_tanh_rows() {
        let d = DenseTanh::<f64>::new(&[1.0, 2.0, -1.0, 0.5], 2, 2, &[0.1, 0.0]).unwrap();
        let mut y = [0.0; 2];
        d.forward(&[0.5, 0.25], &mut y);
        assert_eq!(y, [(0.5f64 + 0.5 + 0.1).tanh(), (-0.5f64 + 0.125).tanh()]);
    }

    #[test]
    fn linear_clamp_clips() {
        let o = LinearClamp::<f64>::new(&[10.0], 0.0, 3.3).unwrap();
        assert_eq!(o.output(&[1.0]), 3.3);
        assert_eq!(o.output(&[-1.0]), -3.3);
        assert_eq!(o.output(&[0.1]), 1.0);
    }
}
