//! `LIF`: the hidden layer (SPEC section 2), float and Lava bit-accurate fixed point.
//!
//! Float, per hidden neuron i, with the input neuron j of this step:
//!
//! ```text
//! v[i] = tau_v[i] * v[i] + aw[j][i]      aw[j][i] = alpha_v[i] * W[i][j] (folded, f64 product)
//! z[i] = v[i] >= theta[i];  v[i] = 0 where z[i]
//! ```
//!
//! The folded weights are stored by input neuron (`aw[j]` is one contiguous column), so the
//! one input spike of a step touches one column: the only synapses touched are those of the
//! neuron that spiked.

use super::fixedpt::{lif_compartment, weight_shift, LifGroup};
use crate::error::{check_all, check_len, invalid, Result};
use crate::real::Real;

#[derive(Debug, Clone)]
pub struct Lif<F: Real> {
    h: usize,
    n: usize,
    aw: Vec<F>, // (N, H): column j of alpha_v * W, contiguous
    theta: Vec<F>,
    tau_v: Vec<F>,
}

impl<F: Real> Lif<F> {
    pub const TYPE: &'static str = "LIF";

    /// `w` is (H, N) row-major (hidden i, input j), as in the IR and the genome.
    pub fn new(
        w: &[f64],
        h: usize,
        n: usize,
        theta: &[f64],
        tau_v: &[f64],
        alpha_v: &[f64],
    ) -> Result<Self> {
        if h == 0 || n == 0 {
            return invalid("weights: must have at least one hidden neuron and input");
        }
        check_len("weights", w, h * n)?;
        check_len("theta", theta, h)?;
        check_len("tau_v", tau_v, h)?;
        check_len("alpha_v", alpha_v, h)?;
        check_all("theta", theta, |t| t > 0.0, "threshold must be > 0")?;
        check_all(
            "tau_v",
            tau_v,
            |t| (0.0..=1.0).contains(&t),
            "decay must be in [0, 1]",
        )?;
        check_all("alpha_v", alpha_v, |a| a >= 0.0, "alpha must be >= 0")?;
        let mut aw = Vec::with_capacity(h * n);
        for j in 0..n {
            for i in 0..h {
                aw.push(F::from_f64(alpha_v[i] * w[i * n + j]));
            }
        }
        Ok(Lif {
            h,
            n,
            aw,
            theta: theta.iter().map(|&t| F::from_f64(t)).collect(),
            tau_v: tau_v.iter().map(|&t| F::from_f64(t)).collect(),
        })
    }

    pub fn n_in(&self) -> usize {
        self.n
    }

    pub fn n_out(&self) -> usize {
        self.h
    }

    /// One step with input neuron `j`: updates `v`, writes the spikes to `z`, returns their number.
    #[inline(always)]
    pub fn step(&self, v: &mut [F], j: usize, z: &mut [bool]) -> u64 {
        let col = &self.aw[j * self.h..(j + 1) * self.h];
        let mut spikes = 0;
        for i in 0..self.h {
            let vi = self.tau_v[i] * v[i] + col[i];
            let zi = vi >= self.theta[i];
            v[i] = if zi { F::ZERO } else { vi };
            z[i] = zi;
            spikes += zi as u64;
        }
        spikes
    }
}

/// The hidden layer in Lava's bit-accurate arithmetic: one `LifGroup` (du, dv, vth, bias,
/// weight_exp) per neuron (copied from its group), 8-bit weight mantissas stored by input
/// neuron. Per neuron i: `a = W[i][j] shifted by weight_exp`, then `lif_compartment`.
#[derive(Debug, Clone)]
pub struct LifFixed {
    h: usize,
    n: usize,
    wq: Vec<i64>, // (N, H) by input neuron
    groups: Vec<LifGroup>,
}

impl LifFixed {
    pub const TYPE: &'static str = "LIF";

    /// `wq` is (H, N) row-major; `groups[i]` the constants of neuron i's group.
    pub fn new(wq: &[i64], h: usize, n: usize, groups: Vec<LifGroup>) -> Result<Self> {
        if wq.len() != h * n || groups.len() != h {
            return invalid(format!(
                "fixed LIF: expected {h}x{n} weights and {h} groups, got {} and {}",
                wq.len(),
                groups.len()
            ));
        }
        check_group_ranges(&groups, "hidden")?;
        let mut col = Vec::with_capacity(h * n);
        for j in 0..n {
            for i in 0..h {
                col.push(wq[i * n + j]);
            }
        }
        Ok(LifFixed {
            h,
            n,
            wq: col,
            groups,
        })
    }

    pub fn n_in(&self) -> usize {
        self.n
    }

    #[inline(always)]
    pub fn step(&self, u: &mut [i64], v: &mut [i64], j: usize, z: &mut [bool]) -> u64 {
        let col = &self.wq[j * self.h..(j + 1) * self.h];
        let mut spikes = 0;
        for i in 0..self.h {
            let g = &self.groups[i];
            let a = weight_shift(col[i], g.weight_exp);
            let zi = lif_compartment(&mut u[i], &mut v[i], a, g);
            z[i] = zi;
            spikes += zi as u64;
        }
        spikes
    }
}

pub(crate) fn check_group_ranges(groups: &[LifGroup], what: &str) -> Result<()> {
    for (i, g) in groups.iter().enumerate() {
        if !(0..=4095).contains(&g.du) || !(0..=4095).contains(&g.dv) {
            return invalid(format!(
                "{what} neuron {i}: du and dv must be 12-bit (0..4095)"
            ));
        }
        if !(0..=131071).contains(&g.vth) {
            return invalid(format!("{what} neuron {i}: vth must be 17-bit (0..131071)"));
        }
        if !(-8..=7).contains(&g.weight_exp) {
            return invalid(format!("{what} neuron {i}: weight_exp must be in [-8, 7]"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn float_step_folds_alpha_and_resets() {
        // H = 2, N = 2; W = [[1, 2], [3, 4]], alpha_v = [0.5, 1].
        let lif = Lif::<f64>::new(
            &[1.0, 2.0, 3.0, 4.0],
            2,
            2,
            &[1.0, 10.0],
            &[0.5, 1.0],
            &[0.5, 1.0],
        )
        .unwrap();
        let mut v = [0.0, 0.0];
        let mut z = [false; 2];
        assert_eq!(lif.step(&mut v, 1, &mut z), 1); // v = [1.0, 4.0]: neuron 0 fires (>=)
        assert_eq!(v, [0.0, 4.0]);
        assert_eq!(z, [true, false]);
        assert_eq!(lif.step(&mut v, 0, &mut z), 0); // v = [0.5, 7.0]
        assert_eq!(v, [0.5, 7.0]);
    }

    #[test]
    fn rejects_bad_parameters() {
        assert!(Lif::<f64>::new(&[1.0], 1, 1, &[0.0], &[0.5], &[1.0]).is_err());
        assert!(Lif::<f64>::new(&[1.0], 1, 1, &[1.0], &[1.5], &[1.0]).is_err());
        assert!(Lif::<f64>::new(&[1.0], 1, 1, &[1.0], &[0.5], &[-1.0]).is_err());
        assert!(Lif::<f64>::new(&[1.0, 2.0], 1, 1, &[1.0], &[0.5], &[1.0]).is_err());
    }

    #[test]
    fn fixed_step_is_lavas_compartment() {
        let g = LifGroup {
            du: 4095,
            dv: 2048,
            vth: 10,
            bias: 0,
            weight_exp: 1,
        };
        let lif = LifFixed::new(&[3, -3], 1, 2, vec![g]).unwrap();
        let (mut u, mut v, mut z) = ([0i64], [0i64], [false]);
        lif.step(&mut u, &mut v, 0, &mut z); // a = 3 << 1 = 6, u = 384, v = 384
        assert_eq!((u[0], v[0], z[0]), (384, 384, false));
        lif.step(&mut u, &mut v, 1, &mut z); // a = -6, u = -384, v = 192 - 384
        assert_eq!((u[0], v[0]), (-384, -192));
        for _ in 0..3 {
            lif.step(&mut u, &mut v, 0, &mut z);
        }
        // v: -96 + 384 = 288, 144 + 384 = 528, 264 + 384 = 648 > 640 -> spike, reset
        assert!(z[0]);
        assert_eq!(v[0], 0);
    }
}
