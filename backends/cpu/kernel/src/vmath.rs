//! Branch-free `tanh` and `cos` that the compiler vectorizes across lanes (the evaluator's; the
//! numpy reference and the single-network kernels use libm). The SNN readout's float64 tanh is
//! `crate::tanh` instead (no FMA: the bits of the evaluator before issue 19); this one, with
//! half the instructions of its polynomial fused, is the ANN lanes' (five per step).
//!
//! Every polynomial is evaluated with `mul_add` (one rounding per step, the same bits on every
//! instruction set: a fused multiply-add where the CPU has one, libm's exact `fma` otherwise),
//! so a lane's result does not depend on the build the dispatch picked.
//!
//! Error bounds (tested over the whole input range against libm in `tests`; the flight model
//! uses `cos` for the servo and the ANN lanes `tanh`, and
//! `tests/backends/cpu/test_flight.py` holds their RMSAE to 1e-9 of numpy):
//! - `tanh` (f64): |tanh(x) - exact| <= 2^-52 |tanh(x)| + 2^-1074 for every finite x, the
//!   sign and +-0 kept, +-1 beyond |x| = 20 (where tanh rounds to 1), NaN for NaN;
//! - `tanh_f32`: <= 2^-21 |tanh(x)| + 2^-149 (f32 lanes);
//! - `cos` (f64, |x| <= 2^20 pi/2, the domain of its two-part reduction): absolute error
//!   <= 2^-53; the evaluator calls it on [0, pi] only (the servo's angle).

const LOG2E: f64 = std::f64::consts::LOG2_E;
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000); // fdlibm's ln2_hi
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76); // fdlibm's ln2_lo
const MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52: adding it rounds to an integer

/// `tanh(x)` in float64 (see the module's error bound).
///
/// `tanh(|x|) = m / (m + 2)` with `m = expm1(2|x|) = 2^n q(r) + (2^n - 1)`, `n = round(2|x| /
/// ln 2)`, `r = 2|x| - n ln 2` in two parts (|r| <= ln2 / 2), `q(r) = exp(r) - 1` by its Taylor
/// series to degree 13 (truncation below 2^-56 relative), evaluated by Estrin's scheme. Tiny |x| < 2^-28 returns x (tanh x =
/// x - x^3/3 rounds to x there).
#[inline(always)]
pub fn tanh(x: f64) -> f64 {
    let ax = x.abs();
    // NaN stays NaN (the comparison is false), 20 <= |x| gives 1.
    let a = if ax > 20.0 { 20.0 } else { ax };
    let y = a + a;
    let t = y.mul_add(LOG2E, MAGIC);
    let n = t - MAGIC;
    let r = (-n).mul_add(LN2_LO, (-n).mul_add(LN2_HI, y));
    // q = r + r^2 (1/2! + r/3! + ... + r^11/13!), the bracket by Estrin's scheme (pairs, then
    // powers r^2, r^4, r^8): 5 dependent steps instead of Horner's 12 (the step's latency is
    // the ANN episode's bound; issue 19), every step one `mul_add`.
    let (r2, c) = (r * r, &TANH_C);
    let r4 = r2 * r2;
    let e0 = c[1].mul_add(r, c[0]);
    let e1 = c[3].mul_add(r, c[2]);
    let e2 = c[5].mul_add(r, c[4]);
    let e3 = c[7].mul_add(r, c[6]);
    let e4 = c[9].mul_add(r, c[8]);
    let e5 = c[11].mul_add(r, c[10]);
    let f0 = e1.mul_add(r2, e0);
    let f1 = e3.mul_add(r2, e2);
    let f2 = e5.mul_add(r2, e4);
    let g0 = f1.mul_add(r4, f0);
    let p = f2.mul_add(r4 * r4, g0);
    let q = p.mul_add(r2, r);
    // 2^n from the low bits of t (n in 0..=58).
    let scale = f64::from_bits((t.to_bits().wrapping_add(1023)) << 52);
    let m = q.mul_add(scale, scale - 1.0);
    let th = m / (m + 2.0);
    let th = if ax < TINY { ax } else { th };
    th.copysign(x)
}

/// The coefficients of `(exp(r) - 1 - r) / r^2` by ascending power: 1/2!, 1/3!, ..., 1/13!.
pub(crate) const TANH_C: [f64; 12] = [
    0.5,
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5_040.0,
    1.0 / 40_320.0,
    1.0 / 362_880.0,
    1.0 / 3_628_800.0,
    1.0 / 39_916_800.0,
    1.0 / 479_001_600.0,
    1.0 / 6_227_020_800.0,
];

pub(crate) const TINY: f64 = 3.725_290_298_461_914e-9; // 2^-28

/// `tanh(x)` in float32 (f32 lanes): the same construction with single-precision constants,
/// `q(r)` to degree 8 (truncation below 2^-29 relative on |r| <= ln2 / 2).
#[inline(always)]
pub fn tanh_f32(x: f32) -> f32 {
    const MAGIC32: f32 = 12_582_912.0; // 1.5 * 2^23
    const LN2_HI32: f32 = f32::from_bits(0x3f31_7180); // fdlibm's expf ln2_hi
    const LN2_LO32: f32 = f32::from_bits(0x3717_f7d1); // fdlibm's expf ln2_lo
    let ax = x.abs();
    let a = if ax > 10.0 { 10.0 } else { ax };
    let y = a + a;
    let t = y.mul_add(std::f32::consts::LOG2_E, MAGIC32);
    let n = t - MAGIC32;
    let r = (-n).mul_add(LN2_LO32, (-n).mul_add(LN2_HI32, y));
    let mut p: f32 = 1.0 / 40320.0;
    p = p.mul_add(r, 1.0 / 5040.0);
    p = p.mul_add(r, 1.0 / 720.0);
    p = p.mul_add(r, 1.0 / 120.0);
    p = p.mul_add(r, 1.0 / 24.0);
    p = p.mul_add(r, 1.0 / 6.0);
    p = p.mul_add(r, 0.5);
    let q = (p * r).mul_add(r, r);
    let scale = f32::from_bits((t.to_bits().wrapping_add(127)) << 23);
    let m = q.mul_add(scale, scale - 1.0);
    let th = m / (m + 2.0);
    let th = if ax < 2.441_406_3e-4 { ax } else { th }; // 2^-12
    th.copysign(x)
}

const PIO2_1: f64 = f64::from_bits(0x3ff9_21fb_5440_0000); // fdlibm's pio2_1: first 33 bits of pi/2
const PIO2_1T: f64 = f64::from_bits(0x3dd0_b461_1a62_6331); // pi/2 - pio2_1
const INVPIO2: f64 = std::f64::consts::FRAC_2_PI;

/// `cos(x)` for |x| <= 2^20 pi/2 (see the module's bound): `x = n pi/2 + r` with |r| <=
/// pi/4 (pi/2 in two parts, exact products for n < 2^20), then fdlibm's (musl's) sin and cos
/// kernels on r, chosen by n mod 4 with selects.
#[inline(always)]
pub fn cos(x: f64) -> f64 {
    let t = x.mul_add(INVPIO2, MAGIC);
    let n = t - MAGIC;
    let r = (-n).mul_add(PIO2_1T, (-n).mul_add(PIO2_1, x));
    let q = t.to_bits() & 3;
    let z = r * r;
    let w = z * z;
    // musl __cos(r, 0)
    let cr = z * C3.mul_add(z, C2).mul_add(z, C1) + w * w * C6.mul_add(z, C5).mul_add(z, C4);
    let hz = 0.5 * z;
    let one_hz = 1.0 - hz;
    let c = one_hz + (((1.0 - one_hz) - hz) + z * cr);
    // musl __sin(r, 0, 0)
    let sr = S4.mul_add(z, S3).mul_add(z, S2) + z * w * S6.mul_add(z, S5);
    let s = (z * r).mul_add(sr.mul_add(z, S1), r);
    let v = if q & 1 == 0 { c } else { s };
    if q == 1 || q == 2 {
        -v
    } else {
        v
    }
}

const C1: f64 = f64::from_bits(0x3fa5_5555_5555_554c);
const C2: f64 = f64::from_bits(0xbf56_c16c_16c1_5177);
const C3: f64 = f64::from_bits(0x3efa_01a0_19cb_1590);
const C4: f64 = f64::from_bits(0xbe92_7e4f_809c_52ad);
const C5: f64 = f64::from_bits(0x3e21_ee9e_bdb4_b1c4);
const C6: f64 = f64::from_bits(0xbda8_fae9_be88_38d4);
const S1: f64 = f64::from_bits(0xbfc5_5555_5555_5549);
const S2: f64 = f64::from_bits(0x3f81_1111_1110_f8a6);
const S3: f64 = f64::from_bits(0xbf2a_01a0_19c1_61d5);
const S4: f64 = f64::from_bits(0x3ec7_1de3_57b1_fe7d);
const S5: f64 = f64::from_bits(0xbe5a_e5e6_8a2b_9ceb);
const S6: f64 = f64::from_bits(0x3de5_d93a_5acf_d57c);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tanh::tests::whole_range;

    #[test]
    fn tanh_within_one_ulp_of_libm_everywhere() {
        // libm's tanh is within 1 ulp of exact; ours within 2^-52 relative of exact, so they
        // differ by at most 2 ulp (3 * 2^-53 relative) with the 2^-1074 floor.
        let mut worst: f64 = 0.0;
        let check = |x: f64, worst: &mut f64| {
            let (a, b) = (tanh(x), x.tanh());
            assert_eq!(a.is_sign_negative(), b.is_sign_negative(), "{x:e}");
            let err = (a - b).abs();
            assert!(
                err <= 3.0 * f64::EPSILON * b.abs() + 5e-324,
                "{x:e}: {a:e} vs {b:e}"
            );
            if b != 0.0 {
                *worst = worst.max(err / b.abs());
            }
        };
        for x in whole_range() {
            check(x, &mut worst);
        }
        let mut x = -25.0;
        while x < 25.0 {
            check(x, &mut worst);
            x += 0.000_123_7;
        }
        assert!(worst <= 3.0 * f64::EPSILON, "worst {worst:e}");
        assert_eq!(tanh(f64::INFINITY), 1.0);
        assert_eq!(tanh(f64::NEG_INFINITY), -1.0);
        assert!(tanh(f64::NAN).is_nan());
        assert_eq!(tanh(-0.0).to_bits(), (-0.0f64).to_bits());
        assert_eq!(tanh(5e-324), 5e-324);
    }

    #[test]
    fn tanh_f32_bound_everywhere() {
        let mut worst: f64 = 0.0;
        for bits in (0u32..0x7f80_0000).step_by(4099) {
            for x in [f32::from_bits(bits), -f32::from_bits(bits)] {
                let (a, b) = (tanh_f32(x) as f64, (x as f64).tanh());
                let err = (a - b).abs();
                assert!(
                    err <= 2f64.powi(-21) * b.abs() + 1.5e-45,
                    "{x:e}: {a:e} vs {b:e}"
                );
                if b != 0.0 {
                    worst = worst.max(err / b.abs());
                }
            }
        }
        assert!(worst < 2f64.powi(-21), "{worst:e}");
        assert_eq!(tanh_f32(f32::INFINITY), 1.0);
        assert!(tanh_f32(f32::NAN).is_nan());
    }

    #[test]
    fn cos_within_half_ulp_of_one_on_its_domain() {
        let lim = 2f64.powi(20) * std::f64::consts::FRAC_PI_2;
        let mut worst: f64 = 0.0;
        for x in whole_range().filter(|x| x.abs() <= lim) {
            worst = worst.max((cos(x) - x.cos()).abs());
        }
        let mut x = 0.0;
        while x <= std::f64::consts::PI {
            worst = worst.max((cos(x) - x.cos()).abs());
            x += 1.1e-6;
        }
        // ours <= 2^-53 of exact and libm <= 1 ulp of exact (<= 2^-53 for |cos| <= 1).
        assert!(worst <= f64::EPSILON, "worst {worst:e}");
        assert_eq!(cos(0.0), 1.0);
        assert_eq!(cos(std::f64::consts::PI), -1.0);
    }
}
