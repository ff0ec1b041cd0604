//! Lava 0.10's bit-accurate integer rules (`PyLifModelBitAcc`, `PyDenseModelBitAcc`), one
//! function per rule, ported from `lava/proc/lif/models.py` and `lava/proc/dense/models.py`.
//!
//! Widths: u and v are 24-bit signed state (held in i64 here), decays 12-bit, thresholds
//! 17-bit (compared after `<< 6`), synaptic input MSB-aligned by `<< 6`.

/// 2^23: the 24-bit state bound (`max_uv_val` in Lava).
pub const MAX_UV: i64 = 1 << 23;
/// Decays are MSB-aligned to 12 bits (`decay_shift`); 4096 is unity.
pub const DECAY_SHIFT: u32 = 12;
pub const DECAY_UNITY: i64 = 1 << DECAY_SHIFT;
/// Threshold and activation alignment (`vth_shift`, `act_shift`).
pub const VTH_SHIFT: u32 = 6;
pub const ACT_SHIFT: u32 = 6;

/// `sign(x*(4096-d)) * (|x*(4096-d)| >> 12)`: Lava's decay, rounding toward zero. `d` is the
/// effective decay constant (`du + 1` for u, `dv` for v).
#[inline(always)]
pub fn decay(x: i64, d: i64) -> i64 {
    let p = x * (DECAY_UNITY - d);
    p.signum() * (p.abs() >> DECAY_SHIFT)
}

/// Lava's 24-bit wrap of the current, literally: `w = x - 2^24 if x > 2^23`, then
/// `w = x + 2^24 if w <= -2^23` (note: Lava's second test adds to the unwrapped x).
#[inline(always)]
pub fn wrap_u(x: i64) -> i64 {
    let w = if x > MAX_UV { x - 2 * MAX_UV } else { x };
    if w <= -MAX_UV {
        x + 2 * MAX_UV
    } else {
        w
    }
}

/// Lava's voltage clip to `[-(2^23 - 1), 2^23 - 1]`.
#[inline(always)]
pub fn clip_v(x: i64) -> i64 {
    x.clamp(-MAX_UV + 1, MAX_UV - 1)
}

/// Dense's weight exponent on the accumulated sum: `a << e` if `e > 0`, else `a >> -e`
/// (arithmetic, so a negative exponent rounds toward minus infinity).
#[inline(always)]
pub fn weight_shift(a: i64, e: i32) -> i64 {
    if e > 0 {
        a << e
    } else {
        a >> (-e)
    }
}

/// Lava's bias: `bias_mant << bias_exp` (or `>>` for a negative exponent).
#[inline(always)]
pub fn bias(mant: i64, exp: i32) -> i64 {
    if exp >= 0 {
        mant << exp
    } else {
        mant >> (-exp)
    }
}

/// One LIF compartment of Lava's bit-accurate model (`subthr_dynamics`, spike, reset), with
/// the Dense output `a_in` of this step. Returns whether it spiked.
#[inline(always)]
pub fn lif_compartment(u: &mut i64, v: &mut i64, a_in: i64, p: &LifGroup) -> bool {
    *u = wrap_u(decay(*u, p.du + 1) + (a_in << ACT_SHIFT));
    *v = clip_v(decay(*v, p.dv) + *u + p.bias);
    let z = *v > p.vth << VTH_SHIFT;
    if z {
        *v = 0;
    }
    z
}

/// The per-process constants of one Lava LIF group.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LifGroup {
    pub du: i64,
    pub dv: i64,
    pub vth: i64,
    /// `bias_mant << bias_exp`, precomputed as Lava's `scale_bias`.
    pub bias: i64,
    pub weight_exp: i32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decay_rounds_toward_zero() {
        assert_eq!(decay(1000, 1024), 750);
        assert_eq!(decay(-1000, 1024), -750);
        assert_eq!(decay(3, 2048), 1); // 1.5 -> 1
        assert_eq!(decay(-3, 2048), -1); // -1.5 -> -1 (not -2)
        assert_eq!(decay(12345, 4096), 0); // du = 4095 + ds_offset: current gone
        assert_eq!(decay(12345, 0), 12345);
    }

    #[test]
    fn wrap_is_lavas() {
        assert_eq!(wrap_u(MAX_UV), MAX_UV); // strict: 2^23 itself stays
        assert_eq!(wrap_u(MAX_UV + 5), -MAX_UV + 5);
        assert_eq!(wrap_u(-MAX_UV), MAX_UV); // <= -2^23 wraps
        assert_eq!(wrap_u(-MAX_UV - 5), MAX_UV - 5);
        assert_eq!(wrap_u(17), 17);
    }

    #[test]
    fn clip_and_shifts() {
        assert_eq!(clip_v(MAX_UV + 100), MAX_UV - 1);
        assert_eq!(clip_v(-MAX_UV - 100), -MAX_UV + 1);
        assert_eq!(weight_shift(-3, -1), -2); // arithmetic: floor(-1.5)
        assert_eq!(weight_shift(3, -1), 1);
        assert_eq!(weight_shift(3, 2), 12);
        assert_eq!(weight_shift(3, 0), 3);
        assert_eq!(bias(5, 2), 20);
        assert_eq!(bias(-5, -1), -3);
    }

    #[test]
    fn compartment_spikes_strictly_above_threshold() {
        let g = LifGroup {
            du: 4095,
            dv: 0,
            vth: 1,
            bias: 0,
            weight_exp: 0,
        };
        let (mut u, mut v) = (0, 0);
        assert!(!lif_compartment(&mut u, &mut v, 1, &g)); // v = 64 = vth << 6: no spike
        assert_eq!((u, v), (64, 64));
        assert!(lif_compartment(&mut u, &mut v, 1, &g)); // v = 128 > 64
        assert_eq!(v, 0);
    }
}
