//! Float64 multiplies and adds whose results may be subnormal, without a subnormal operand
//! or result (AVX-512F): the SNN lanes' careful step (`super::snn512`).
//!
//! Why (issue 19): on x86 every operation with a subnormal operand or result takes a microcode
//! assist, about 180 times a normal operation here (`target/release/examples/parts512`). The
//! traces of silent neurons decay through the subnormals on their way to zero, and so do their
//! readout terms: with the CPU's flush-to-zero set (not the reference's arithmetic) the
//! evaluator ran 1.2-1.3x faster. Flushing would change the scores; this module keeps them.
//!
//! How: a value `x` is held scaled, `X = x 2^K` (K = 600), where every float64 of magnitude
//! below 2^424 is a normal number. Sums of scaled values round as the unscaled ones do (both
//! are either normal, or exact multiples of the subnormal spacing 2^-1074). A product `a x`
//! rounds to 53 bits when it is normal, but to a multiple of 2^-1074 when it is subnormal:
//! [`grid_mul`] rounds `a X` to a multiple of 2^(K-1074) by one fused multiply-add with
//! 2^(K-1022) when `|a X| < 2^(K-1022)`, ties to even as IEEE 754's gradual underflow does.
//! [`to_scaled`] and [`from_scaled`] convert by integer operations on the bits, so that the
//! subnormals themselves are never an operand of a float operation.
//!
//! Exact (bit for bit the plain IEEE operations: tested below) for `|x| < 2^423`, `|a X|` and
//! every sum below 2^1023, and `|a| >= 2^-150` or `a == 0` (so that `a X` is never subnormal
//! itself); `super::snn512` checks its group's bounds before it uses them.

#[cfg(target_arch = "x86_64")]
pub(super) mod x86 {
    use std::arch::x86_64::*;

    /// The scale's exponent: `X = x 2^K`.
    const K: i64 = 600;
    /// 2^(K - 1022): the scaled image of the smallest normal float64 (exponent field K + 1).
    const C_BITS: i64 = (K + 1) << 52;
    /// `x 2^K`, exactly.
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(in crate::episode) unsafe fn to_scaled(x: __m512d) -> __m512d {
        let sign = _mm512_set1_epi64(i64::MIN);
        let b = _mm512_castpd_si512(x);
        let a = _mm512_andnot_si512(sign, b);
        let sub = _mm512_cmplt_epu64_mask(a, _mm512_set1_epi64(1 << 52));
        // A normal |x|: its exponent raised by K. A subnormal (or zero) one, m 2^-1074: the
        // float of mantissa m and exponent K - 1022, less 2^(K - 1022) (exact: Sterbenz).
        let up = _mm512_castsi512_pd(_mm512_add_epi64(a, _mm512_set1_epi64(K << 52)));
        let with_c = _mm512_castsi512_pd(_mm512_or_si512(a, _mm512_set1_epi64(C_BITS)));
        let c = _mm512_castsi512_pd(_mm512_set1_epi64(C_BITS));
        let mag = _mm512_mask_sub_pd(up, sub, with_c, c);
        _mm512_castsi512_pd(_mm512_or_si512(
            _mm512_castpd_si512(mag),
            _mm512_and_si512(sign, b),
        ))
    }

    /// `X 2^-K`, exactly, for `X` a multiple of 2^(K-1074) where it is below 2^(K-1022)
    /// (what [`grid_mul`] and sums of such values give).
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(in crate::episode) unsafe fn from_scaled(xs: __m512d) -> __m512d {
        let sign = _mm512_set1_epi64(i64::MIN);
        let b = _mm512_castpd_si512(xs);
        let a = _mm512_andnot_si512(sign, b);
        let sub = _mm512_cmplt_epu64_mask(a, _mm512_set1_epi64(C_BITS));
        let down = _mm512_sub_epi64(a, _mm512_set1_epi64(K << 52));
        // Below 2^(K-1022): |X| + 2^(K-1022) is exact, and its mantissa is |X| / 2^(K-1074),
        // the subnormal's bits.
        let c = _mm512_castsi512_pd(_mm512_set1_epi64(C_BITS));
        let shifted = _mm512_maskz_add_pd(sub, _mm512_castsi512_pd(a), c);
        let m = _mm512_and_si512(
            _mm512_castpd_si512(shifted),
            _mm512_set1_epi64((1 << 52) - 1),
        );
        let mag = _mm512_mask_mov_epi64(down, sub, m);
        _mm512_castsi512_pd(_mm512_or_si512(mag, _mm512_and_si512(sign, b)))
    }

    /// The scaled image of float64's `a * x` for `xs = x 2^K`: `a xs` rounded to 53 bits
    /// where it is at least 2^(K-1022), else to the nearest multiple of 2^(K-1074) (ties to
    /// even) with the sign of the product, as gradual underflow rounds `a x`.
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(in crate::episode) unsafe fn grid_mul(a: __m512d, xs: __m512d) -> __m512d {
        let sign = _mm512_set1_epi64(i64::MIN);
        let p = _mm512_mul_pd(a, xs);
        let pb = _mm512_castpd_si512(p);
        let small =
            _mm512_cmplt_epu64_mask(_mm512_andnot_si512(sign, pb), _mm512_set1_epi64(C_BITS));
        let s = _mm512_and_si512(sign, pb);
        // One rounding of a xs + c, c = 2^(K-1022) with the product's sign: |a xs + c| lies
        // in [c, 2c), where the spacing is 2^(K-1074), and c is an even multiple of it.
        let c = _mm512_castsi512_pd(_mm512_or_si512(_mm512_set1_epi64(C_BITS), s));
        let g = _mm512_sub_pd(_mm512_fmadd_pd(a, xs, c), c);
        // A product rounded to zero keeps its sign (c - c is +0).
        let g = _mm512_castsi512_pd(_mm512_or_si512(_mm512_castpd_si512(g), s));
        _mm512_mask_mov_pd(p, small, g)
    }

    /// The bound of [`low`] for a trace of decay `tau` and readout weight `w`: a trace of
    /// at least 2^-1021 / min(|tau|, |tau w|) has a normal decay and a normal next product
    /// (0 for a decay of 0: its trace is never low). In [`low`]'s form: the bits less one.
    pub(in crate::episode) fn low_bound(tau: f64, w: f64) -> i64 {
        if tau == 0.0 {
            return 0; // nothing is below it
        }
        let m = tau.abs().min((tau * w).abs());
        let b = f64::MIN_POSITIVE * 2.0 / if m == 0.0 { tau.abs() } else { m };
        (b.to_bits() - 1) as i64
    }

    /// The lanes of `x` that are low: `+0 < x <` the lane's bound (from [`low_bound`]), by
    /// one integer subtraction and compare (no float operation on a subnormal `x`). Traces
    /// are never negative (decays in [0, 1], spikes >= 0): a negative `x` is not low, and
    /// would only take the plain step (the same bits, slower).
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(in crate::episode) unsafe fn low(x: __m512d, bound: __m512i) -> __mmask8 {
        // bits - 1: +0 wraps to the largest value, -0 and negatives are above 2^63 - 1.
        let b = _mm512_sub_epi64(_mm512_castpd_si512(x), _mm512_set1_epi64(1));
        _mm512_cmplt_epu64_mask(b, bound)
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::super::testkit::has_avx512;
    use super::x86::*;
    use std::arch::x86_64::*;

    /// Magnitudes around every boundary the scaled arithmetic has, and across the range.
    fn values(s: &mut u64) -> f64 {
        *s = crate::noise::mix64(*s);
        let u = *s >> 11;
        let sign = if *s & 1 == 1 { -1.0 } else { 1.0 };
        let m = match (*s >> 1) % 8 {
            0 => f64::from_bits(u % (1 << 52)),            // subnormal
            1 => f64::from_bits(u % 8),                    // the smallest subnormals
            2 => f64::from_bits((1 << 52) + (u % 16) - 8), // around 2^-1022
            3 => f64::from_bits(((u % 80) + 1) << 52 | (u >> 12)), // low normals
            4 => 0.0,
            5 => f64::from_bits(((u % 200) + 700) << 52 | (u >> 12)), // near LOW
            _ => f64::from_bits(((u % 1300) + 1) << 52 | (u >> 12)),  // up to 2^277
        };
        sign * m
    }

    fn lanes(f: impl FnMut() -> f64) -> [f64; 8] {
        let mut f = f;
        std::array::from_fn(|_| f())
    }

    /// # Safety
    /// The CPU must have AVX-512F.
    unsafe fn reg(a: &[f64; 8]) -> __m512d {
        _mm512_loadu_pd(a.as_ptr())
    }

    fn out(v: __m512d) -> [f64; 8] {
        let mut o = [0.0; 8];
        // SAFETY: called only where AVX-512F was checked; an 8-lane array.
        unsafe { _mm512_storeu_pd(o.as_mut_ptr(), v) };
        o
    }

    #[test]
    fn scaled_products_and_sums_are_float64_bit_for_bit() {
        if !has_avx512() {
            return;
        }
        let mut s = 7u64;
        // The multipliers of the SNN lanes: decays in [0, 1], weights to 2^100.
        let mult = |s: &mut u64| {
            *s = crate::noise::mix64(*s);
            let u = (*s >> 11) as f64 / 9_007_199_254_740_992.0;
            match *s % 6 {
                0 => 0.0,
                1 => u,
                2 => 2f64.powi(-100) * (1.0 + u),
                3 => -(u * 5.0),
                4 => 2f64.powi(100) * (u - 0.5),
                _ => 0.5 + (*s % 3) as f64 * 0.25,
            }
        };
        for _ in 0..200_000 {
            let x = lanes(|| values(&mut s));
            let y = lanes(|| values(&mut s));
            let a = lanes(|| mult(&mut s));
            // SAFETY: AVX-512F checked above.
            let (xs, ys, ar) = unsafe { (to_scaled(reg(&x)), to_scaled(reg(&y)), reg(&a)) };
            let back = out(unsafe { from_scaled(xs) });
            let prod = out(unsafe { from_scaled(grid_mul(ar, xs)) });
            let sum = out(unsafe { from_scaled(_mm512_add_pd(grid_mul(ar, xs), ys)) });
            for l in 0..8 {
                assert_eq!(back[l].to_bits(), x[l].to_bits(), "x = {:e}", x[l]);
                let p = a[l] * x[l];
                assert_eq!(prod[l].to_bits(), p.to_bits(), "{:e} * {:e}", a[l], x[l]);
                let q = p + y[l];
                assert_eq!(
                    sum[l].to_bits(),
                    q.to_bits(),
                    "{:e} * {:e} + {:e}",
                    a[l],
                    x[l],
                    y[l]
                );
            }
        }
    }

    #[test]
    fn low_is_nonzero_below_the_bound() {
        if !has_avx512() {
            return;
        }
        let b = f64::MIN_POSITIVE * 2.0 / 0.25; // tau 0.5, w 0.5
        assert_eq!(low_bound(0.5, 0.5), b.to_bits() as i64 - 1);
        let below = f64::from_bits(b.to_bits() - 1);
        for (v, want) in [
            (0.0, false),
            (-0.0, false),
            (b, false),
            (-b, false),
            (below, true),
            (-below, false),
            (f64::from_bits(1), true),
            (f64::MIN_POSITIVE, true),
            (-f64::MIN_POSITIVE, false),
            (1.0, false),
            (f64::INFINITY, false),
        ] {
            let mut lanes = [1.0; 8];
            lanes[5] = v;
            // SAFETY: AVX-512F checked above.
            let got = unsafe { low(reg(&lanes), _mm512_set1_epi64(low_bound(0.5, 0.5))) };
            assert_eq!(got, if want { 1 << 5 } else { 0 }, "{v:e}");
            // A decay of zero: never low.
            let never = unsafe { low(reg(&lanes), _mm512_set1_epi64(low_bound(0.0, 3.0))) };
            assert_eq!(never, 0, "{v:e}");
        }
    }
}
