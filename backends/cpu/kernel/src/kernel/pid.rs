//! `PID`: trapezoidal integral, clamp, anti-windup (SPEC section 4), in the reference's order
//! of operations:
//!
//! ```text
//! I*  = I + ((Ki * T) * (e + e_prev)) / 2
//! u*  = ((Kp * e) + ((Kd * (e - e_prev)) / T)) + I*
//! u   = clip(u*, -u_max, u_max);   I = I* if u == u* else I
//! ```

use super::dense::clamp;
use super::readout::check_u_max;
use crate::error::{invalid, Result};
use crate::real::Real;

#[derive(Debug, Clone)]
pub struct Pid<F: Real> {
    kp: F,
    ki: F,
    kd: F,
    dt: F,
    u_max: F,
}

/// PID state: integral, previous error, and whether a step has run since reset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidState<F: Real> {
    pub integral: F,
    pub e_prev: F,
    pub started: bool,
}

impl<F: Real> Default for PidState<F> {
    fn default() -> Self {
        PidState {
            integral: F::ZERO,
            e_prev: F::ZERO,
            started: false,
        }
    }
}

impl<F: Real> Pid<F> {
    pub const TYPE: &'static str = "PID";

    pub fn new(kp: f64, ki: f64, kd: f64, dt: f64, u_max: f64) -> Result<Self> {
        for (name, v) in [("kp", kp), ("ki", ki), ("kd", kd)] {
            if !v.is_finite() {
                return invalid(format!("{name} must be finite, got {v}"));
            }
        }
        if !(dt.is_finite() && dt > 0.0) {
            return invalid(format!("dt must be a finite number > 0, got {dt}"));
        }
        check_u_max(u_max)?;
        Ok(Pid {
            kp: F::from_f64(kp),
            ki: F::from_f64(ki),
            kd: F::from_f64(kd),
            dt: F::from_f64(dt),
            u_max: F::from_f64(u_max),
        })
    }

    #[inline(always)]
    pub fn step(&self, s: &mut PidState<F>, e: F) -> F {
        let e_prev = if s.started { s.e_prev } else { e };
        let two = F::from_f64(2.0);
        let i_new = s.integral + (self.ki * self.dt * (e + e_prev)).div(two);
        let u_star = self.kp * e + (self.kd * (e - e_prev)).div(self.dt) + i_new;
        let u = clamp(u_star, self.u_max);
        if u == u_star {
            s.integral = i_new;
        }
        s.e_prev = e;
        s.started = true;
        u
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_has_no_derivative_kick() {
        let p = Pid::<f64>::new(1.0, 0.5, 2.0, 0.2, 3.3).unwrap();
        let mut s = PidState::default();
        let u = p.step(&mut s, 1.0);
        assert_eq!(u, 1.0 + 0.5 * 0.2 * 2.0 / 2.0);
    }

    #[test]
    fn anti_windup_keeps_integral_when_saturated() {
        let p = Pid::<f64>::new(10.0, 1.0, 0.0, 0.2, 3.3).unwrap();
        let mut s = PidState::default();
        assert_eq!(p.step(&mut s, 1.0), 3.3);
        assert_eq!(s.integral, 0.0);
        p.step(&mut s, 0.01);
        assert!(s.integral > 0.0);
    }
}
