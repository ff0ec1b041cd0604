//! The branch-free float64 tanh of the SNN lanes' readout (SPEC's episode and the flight
//! model): plain loops over lanes of it vectorize; the numpy reference and the single-network
//! kernels use libm's, the ANN lanes `crate::vmath::tanh` (with FMA).
//!
//! `tanh(|x|) = m / (m + 2)` with `m = expm1(2|x|)`; `expm1(y) = 2^n q(r) + (2^n - 1)` where
//! `n = round(y / ln 2)`, `r = y - n ln 2` (two-part ln 2) and `q(r) = exp(r) - 1` by its Taylor
//! series to degree 13 (|r| <= ln2/2: truncation below 2^-56), evaluated with separate
//! multiplies and adds (no FMA: the same bits in every build, and those of the evaluator
//! before issue 19, so the paper preset's digests hold). Arguments are clamped to |x| <= 20,
//! where tanh is 1.0 in float64.
//!
//! Error bound (`BOUND`, tested against libm over every binade of the finite range, both
//! signs, and densely on [-25, 25]): |tanh(x) - libm tanh(x)| <= 2^-50 |tanh(x)| + 2^-1074 for
//! every finite x (measured worst 2.3 * 2^-52); the sign and +-0 kept; +-1 for +-inf; NaN for
//! NaN. In the closed loop the 1e-9 agreement with numpy is tested on the RMSAE
//! (tests/backends/cpu).

pub(crate) const LOG2E: f64 = std::f64::consts::LOG2_E;
pub(crate) const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000); // fdlibm's ln2_hi
pub(crate) const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76); // fdlibm's ln2_lo
pub(crate) const MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52: adding it rounds to an integer
/// Where the argument is clamped (tanh is 1.0 in float64 beyond it).
pub(crate) const CLAMP: f64 = 20.0;
/// The Horner coefficients of `q(r) / r^2`, highest degree first: 1/13!, 1/12!, ..., 1/2!.
/// (`crate::episode::snn512` evaluates the same ones in the same order.)
pub(crate) const Q: [f64; 12] = [
    1.0 / 6_227_020_800.0,
    1.0 / 479_001_600.0,
    1.0 / 39_916_800.0,
    1.0 / 3_628_800.0,
    1.0 / 362_880.0,
    1.0 / 40_320.0,
    1.0 / 5_040.0,
    1.0 / 720.0,
    1.0 / 120.0,
    1.0 / 24.0,
    1.0 / 6.0,
    0.5,
];

/// The bound of [`tanh`] against libm's tanh, relative (see the module comment).
pub const BOUND: f64 = 4.0 * f64::EPSILON;

#[inline(always)]
pub fn tanh(x: f64) -> f64 {
    let ax = x.abs();
    // NaN stays NaN (the comparison is false; `f64::min` would give 20 and so +-1).
    let a = if ax > CLAMP { CLAMP } else { ax };
    let y = a + a;
    let t = y * LOG2E + MAGIC;
    let n = t - MAGIC;
    let r = (y - n * LN2_HI) - n * LN2_LO;
    // q = r + r^2/2! + ... + r^13/13!  (Horner)
    let mut p = Q[0];
    for &c in &Q[1..] {
        p = p * r + c;
    }
    let q = (p * r) * r + r;
    // 2^n from the low bits of t (n in 0..=58).
    let scale = f64::from_bits((t.to_bits().wrapping_add(1023)) << 52);
    let m = q * scale + (scale - 1.0);
    (m / (m + 2.0)).copysign(x)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::{tanh, BOUND};

    /// x at every binade of the finite range, 64 mantissa patterns each, both signs.
    pub(crate) fn whole_range() -> impl Iterator<Item = f64> {
        (0u64..2047).flat_map(|e| {
            (0u64..64).flat_map(move |m| {
                let bits = (e << 52) | (m.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 12);
                let x = f64::from_bits(bits);
                [x, -x]
            })
        })
    }

    #[test]
    fn within_its_bound_of_libm_over_the_whole_range() {
        let mut worst: f64 = 0.0;
        let mut check = |x: f64| {
            let (a, b) = (tanh(x), x.tanh());
            assert_eq!(a.is_sign_negative(), b.is_sign_negative(), "{x:e}");
            let err = (a - b).abs();
            assert!(err <= BOUND * b.abs() + 5e-324, "{x:e}: {a:e} vs {b:e}");
            if b != 0.0 {
                worst = worst.max(err / b.abs());
            }
        };
        for x in whole_range() {
            check(x);
        }
        let mut x = -25.0;
        while x < 25.0 {
            check(x);
            x += 0.000_123_7;
        }
        for k in -1074..10 {
            check(2f64.powi(k));
            check(-(2f64.powi(k)));
        }
        eprintln!(
            "worst relative difference to libm: {worst:e} = {} eps",
            worst / f64::EPSILON
        );
        assert_eq!(tanh(0.0).to_bits(), 0);
        assert_eq!(tanh(-0.0).to_bits(), (-0.0f64).to_bits());
        assert_eq!(tanh(30.0), 1.0);
        assert_eq!(tanh(-30.0), -1.0);
        assert_eq!(tanh(f64::INFINITY), 1.0);
        assert_eq!(tanh(f64::NEG_INFINITY), -1.0);
        assert!(tanh(f64::NAN).is_nan());
    }
}
