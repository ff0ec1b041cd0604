//! A branch-free float64 tanh that the compiler vectorizes across lanes (the evaluator's).
//!
//! `tanh(|x|) = m / (m + 2)` with `m = expm1(2|x|)`; `expm1(y) = 2^n q(r) + (2^n - 1)` where
//! `n = round(y / ln 2)`, `r = y - n ln 2` (two-part ln 2) and `q(r) = exp(r) - 1` by its Taylor
//! series to degree 13 (|r| <= ln2/2: truncation below 2^-56). Arguments are clamped to
//! |x| <= 20, where tanh is 1.0 in float64. Accuracy: a few ulp against libm (tested against
//! `f64::tanh` to 4e-16 absolute); the reference tolerance of the evaluator is 1e-9.

const LOG2E: f64 = std::f64::consts::LOG2_E;
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000); // fdlibm's ln2_hi
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76); // fdlibm's ln2_lo
const MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52: adding it rounds to an integer

#[inline(always)]
pub fn tanh(x: f64) -> f64 {
    let a = x.abs().min(20.0);
    let y = a + a;
    let t = y * LOG2E + MAGIC;
    let n = t - MAGIC;
    let r = (y - n * LN2_HI) - n * LN2_LO;
    // q = r + r^2/2! + ... + r^13/13!  (Horner)
    let mut p = 1.0 / 6_227_020_800.0;
    p = p * r + 1.0 / 479_001_600.0;
    p = p * r + 1.0 / 39_916_800.0;
    p = p * r + 1.0 / 3_628_800.0;
    p = p * r + 1.0 / 362_880.0;
    p = p * r + 1.0 / 40_320.0;
    p = p * r + 1.0 / 5_040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    let q = (p * r) * r + r;
    // 2^n from the low bits of t (n in 0..=58).
    let scale = f64::from_bits((t.to_bits().wrapping_add(1023)) << 52);
    let m = q * scale + (scale - 1.0);
    (m / (m + 2.0)).copysign(x)
}

#[cfg(test)]
mod tests {
    #[test]
    fn close_to_libm_everywhere() {
        let mut worst: f64 = 0.0;
        let mut x = -25.0;
        while x < 25.0 {
            worst = worst.max((super::tanh(x) - x.tanh()).abs());
            x += 0.000_123_7;
        }
        for k in -300..10 {
            let x = 2f64.powi(k);
            worst = worst.max((super::tanh(x) - x.tanh()).abs() / x.tanh().abs());
            worst = worst.max((super::tanh(-x) - (-x).tanh()).abs() / x.tanh().abs());
        }
        assert!(worst < 4e-16, "worst error {worst:e}");
        assert_eq!(super::tanh(0.0), 0.0);
        assert_eq!(super::tanh(30.0), 1.0);
        assert_eq!(super::tanh(-30.0), -1.0);
    }
}
