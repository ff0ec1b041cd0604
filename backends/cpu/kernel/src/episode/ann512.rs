//! SPEC's plain episode (section 5, no delay, no dropout) for a float64 ANN group of the
//! paper's shape (1-3-2-1) and [`WIDE`] lanes in explicit AVX-512F intrinsics (issue 19: the
//! ANN lanes at least as fast per step as the SNN's, `super::snn512`).
//!
//! The group is `R` = 4 registers of 8 lanes, its 17 parameters per register; the step has no
//! state (an ANN is memoryless), so the episode keeps only the plant's in registers (the loop
//! of `snn512::x86::episode`). Every lane does the portable path's float64 operations in its
//! order: the affine sums as separate multiplies and adds left to right, then the bias
//! (`control::affine`); the hidden layers' tanh is `crate::vmath::tanh`'s operations on whole
//! registers, fused where it fuses (`mul_add` is one `vfmadd`), each layer's neurons and
//! registers in lockstep (`tanh_regs`); the output `np.clip` as max then min. So the scores
//! are the same bits (tested below against `spec::plain_portable` and `AnnLanes::step`, NaN,
//! infinities and huge errors included). Other CPUs, other shapes
//! and float32 groups take the portable path.
//!
//! The measured reason for its `unsafe` (the intrinsics need AVX-512F, checked at run time):
//! `target/release/examples/throughput 1|2 500`, the ANN lanes against the SNN lanes in the
//! same process, load 2.2-3.2: one thread 0.76x -> 1.04x, both cores 0.83x -> 1.11x (with
//! Estrin's tanh then 1.10-1.16x and 1.18-1.26x; BENCHMARKS.md, issue 19, "Fifth stop"). The
//! episode is bound by the step's latency: one register after another ran slower.

use super::control::AnnLanes;
use super::lanes::WIDE;
use super::Plant;

/// The specialised shape: (m, n, offset of W) per layer, as `AnnLanes` lays out 1-3-2-1.
#[cfg(target_arch = "x86_64")]
const SHAPE: [(usize, usize, usize); 3] = [(3, 1, 0), (2, 3, 6), (1, 2, 14)];

/// [`Controller::plain_episode`](super::control::Controller::plain_episode) of an ANN group:
/// `Some` for a float64 1-3-2-1 group of [`WIDE`] lanes on a CPU with AVX-512F.
#[inline(always)]
pub(super) fn plain<F: super::lanes::Lane, const L: usize>(
    c: &AnnLanes<F, L>,
    refs: &[f64],
    noise: &[f64],
    pl: Plant,
) -> Option<([f64; L], [f64; L])> {
    #[cfg(target_arch = "x86_64")]
    {
        let c = (c as &dyn std::any::Any).downcast_ref::<AnnLanes<f64, WIDE>>()?;
        if c.layers != SHAPE || !std::is_x86_feature_detected!("avx512f") {
            return None;
        }
        // SAFETY: the CPU has AVX-512F (checked above), the only requirement of `x86::plain`;
        // the shape is the one it reads (checked above).
        let (rms, tv) = unsafe { x86::plain(c, refs, noise, pl) };
        // L == WIDE: the downcast succeeded.
        Some((
            std::array::from_fn(|l| rms[l]),
            std::array::from_fn(|l| tv[l]),
        ))
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (c, refs, noise, pl);
        None
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{AnnLanes, WIDE};
    use crate::episode::snn512::x86::{copysign, doubled, episode, pow2, reg};
    use crate::episode::snn512::R;
    use crate::episode::Plant;
    use crate::tanh::{LN2_HI, LN2_LO, LOG2E, MAGIC};
    use crate::vmath::{TANH_C, TINY};
    use std::arch::x86_64::*;

    /// Genes of a 1-3-2-1 ANN: W1, b1, W2 (row-major), b2, W3, b3.
    pub(super) const P: usize = 17;

    /// A group's parameters in registers' layout: `w[k][r]` is parameter k of register r,
    /// and the clip's bounds (`-u_max` negated as `clip` does: the sign flipped).
    pub(super) struct Packed {
        w: [[__m512d; R]; P],
        lo: __m512d,
        u_max: __m512d,
    }

    impl Packed {
        /// # Safety
        /// The CPU must have AVX-512F; `c` is 1-3-2-1 (`c.p.len() == P`).
        #[target_feature(enable = "avx512f")]
        pub(super) unsafe fn new(c: &AnnLanes<f64, WIDE>) -> Self {
            let mut w = [[_mm512_setzero_pd(); R]; P];
            for (wk, src) in w.iter_mut().zip(&c.p) {
                for (r, v) in wk.iter_mut().enumerate() {
                    *v = reg(src, r);
                }
            }
            Packed {
                w,
                lo: _mm512_set1_pd(-c.u_max),
                u_max: _mm512_set1_pd(c.u_max),
            }
        }
    }

    /// `crate::vmath::tanh` on 8 lanes (the tests' entry to [`tanh_regs`]).
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[cfg(test)]
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn tanh(x: __m512d) -> __m512d {
        tanh_regs([x])[0]
    }

    /// `crate::vmath::tanh` on the 8 lanes of each of `N` registers: its operations, in its
    /// order, `mul_add` as FMA, each on all the registers in turn (as
    /// `snn512::x86::tanh_regs`; BENCHMARKS.md, issue 19, "Seventh stop").
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(super) unsafe fn tanh_regs<const N: usize>(x: [__m512d; N]) -> [__m512d; N] {
        let d = x.map(|v| doubled(v));
        let magic = _mm512_set1_pd(MAGIC);
        let log2e = _mm512_set1_pd(LOG2E);
        let t: [__m512d; N] = std::array::from_fn(|k| _mm512_fmadd_pd(d[k].1, log2e, magic));
        let (hi, lo) = (_mm512_set1_pd(LN2_HI), _mm512_set1_pd(LN2_LO));
        // (-n).mul_add(c, z) = -(n c) + z in one rounding: vfnmadd.
        let r: [__m512d; N] = std::array::from_fn(|k| {
            let n = _mm512_sub_pd(t[k], magic);
            _mm512_fnmadd_pd(n, lo, _mm512_fnmadd_pd(n, hi, d[k].1))
        });
        // Estrin's scheme, as there.
        let c: [__m512d; 12] = std::array::from_fn(|k| _mm512_set1_pd(TANH_C[k]));
        let r2 = r.map(|v| _mm512_mul_pd(v, v));
        let r4 = r2.map(|v| _mm512_mul_pd(v, v));
        let (one, two, tiny) = (
            _mm512_set1_pd(1.0),
            _mm512_set1_pd(2.0),
            _mm512_set1_pd(TINY),
        );
        std::array::from_fn(|k| {
            let e: [__m512d; 6] =
                std::array::from_fn(|j| _mm512_fmadd_pd(c[2 * j + 1], r[k], c[2 * j]));
            let f0 = _mm512_fmadd_pd(e[1], r2[k], e[0]);
            let f1 = _mm512_fmadd_pd(e[3], r2[k], e[2]);
            let f2 = _mm512_fmadd_pd(e[5], r2[k], e[4]);
            let g0 = _mm512_fmadd_pd(f1, r4[k], f0);
            let p = _mm512_fmadd_pd(f2, _mm512_mul_pd(r4[k], r4[k]), g0);
            let q = _mm512_fmadd_pd(p, r2[k], r[k]);
            let scale = pow2(t[k]);
            let m = _mm512_fmadd_pd(q, scale, _mm512_sub_pd(scale, one));
            let th = _mm512_div_pd(m, _mm512_add_pd(m, two));
            let small = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(d[k].0, tiny);
            copysign(_mm512_mask_mov_pd(th, small, d[k].0), x[k])
        })
    }

    /// `control::affine`: `(sum_j w[j] x[j]) + b`, left to right, unfused.
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn affine<const N: usize>(
        w: &[[__m512d; R]],
        b: &[__m512d; R],
        x: &[[__m512d; R]; N],
    ) -> [__m512d; R] {
        let mut acc = [_mm512_setzero_pd(); R];
        for r in 0..R {
            acc[r] = _mm512_mul_pd(w[0][r], x[0][r]);
        }
        for j in 1..N {
            for r in 0..R {
                acc[r] = _mm512_add_pd(acc[r], _mm512_mul_pd(w[j][r], x[j][r]));
            }
        }
        for r in 0..R {
            acc[r] = _mm512_add_pd(acc[r], b[r]);
        }
        acc
    }

    /// The tanh of a layer's `M` neurons on all their registers at once (`N` = `M R` chains
    /// in lockstep): 0.94-1.12x the SNN per step where one neuron's 4 gave 0.87-0.92x.
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn layer_tanh<const M: usize, const N: usize>(
        a: [[__m512d; R]; M],
    ) -> [[__m512d; R]; M] {
        const { assert!(N == M * R) };
        let t = tanh_regs::<N>(std::array::from_fn(|k| a[k / R][k % R]));
        std::array::from_fn(|i| std::array::from_fn(|r| t[i * R + r]))
    }

    /// `AnnLanes::step` on the errors `e` (per register): the commands u.
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(super) unsafe fn step(p: &Packed, e: &[__m512d; R]) -> [__m512d; R] {
        let w = &p.w;
        let x0 = [*e];
        let x1 = layer_tanh::<3, { 3 * R }>(std::array::from_fn(|i| {
            affine::<1>(&w[i..i + 1], &w[3 + i], &x0)
        }));
        let x2 = layer_tanh::<2, { 2 * R }>(std::array::from_fn(|i| {
            affine::<3>(&w[6 + 3 * i..9 + 3 * i], &w[12 + i], &x1)
        }));
        let mut u = affine::<2>(&w[14..16], &w[16], &x2);
        for v in u.iter_mut() {
            // np.clip: lo > y ? lo : y, then u_max < . ? u_max : . (NaN passes through).
            *v = _mm512_min_pd(p.u_max, _mm512_max_pd(p.lo, *v));
        }
        u
    }

    /// `spec::plain_portable` for this group: (RMSAE, TV) per lane.
    ///
    /// # Safety
    /// The CPU must have AVX-512F; `c` is 1-3-2-1.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn plain(
        c: &AnnLanes<f64, WIDE>,
        refs: &[f64],
        noise: &[f64],
        pl: Plant,
    ) -> ([f64; WIDE], [f64; WIDE]) {
        let p = Packed::new(c);
        // SAFETY: AVX-512F (this function's requirement); the closure inherits the feature.
        episode(refs, noise, pl, |e| unsafe { step(&p, e) })
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::super::testkit::has_avx512;
    use super::super::testkit::{
        assert_plain_is_portable, assert_regs_are, assert_step512_is_portable, assert_tanh512,
        paper_ann,
    };
    use super::*;
    use crate::genome::{contiguous, Genes, GenomeLayout};

    /// A group of the paper's ANN, genes uniform on [-5, 5) (the search domain) from `seed`;
    /// every fourth lane with huge weights (its tanh saturated, its u clipped).
    fn group(seed: u64) -> AnnLanes<f64, WIDE> {
        let layout = paper_ann();
        let Genes::Ann { widths, layers } = &layout.genes else {
            panic!("an ANN layout")
        };
        let mut s = seed;
        let g: Vec<f64> = (0..WIDE * 17)
            .map(|k| {
                s = crate::noise::mix64(s);
                let u = (s >> 11) as f64 / 9_007_199_254_740_992.0 * 10.0 - 5.0;
                if (k / 17) % 4 == 3 {
                    u * 1e6
                } else {
                    u
                }
            })
            .collect();
        AnnLanes::new(widths, layers, 17, &g, 3.3, 0).unwrap()
    }

    /// Errors: NaN, the infinities, signed zeros, subnormals, tiny (below vmath's 2^-28
    /// cut-off), huge values, and uniform draws.
    fn errors(s: &mut u64) -> [f64; WIDE] {
        let mut e = [0.0; WIDE];
        for v in e.iter_mut() {
            *s = crate::noise::mix64(*s);
            *v = match (*s >> 8) % 10 {
                0 => f64::NAN,
                1 => f64::INFINITY,
                2 => f64::NEG_INFINITY,
                3 => -0.0,
                4 => f64::from_bits(*s >> 13), // tiny and subnormal up to ~1e-300
                5 => 1e300 * (((*s >> 20) % 3) as f64 - 1.0),
                6 => ((*s >> 11) as f64 / 9_007_199_254_740_992.0 - 0.5) * 1e-8,
                _ => ((*s >> 11) as f64 / 9_007_199_254_740_992.0 - 0.5) * 8.0,
            };
        }
        e
    }

    #[test]
    fn the_avx512_tanh_is_vmath_tanh_bit_for_bit() {
        if !has_avx512() {
            return;
        }
        let near = [crate::tanh::CLAMP, crate::vmath::TINY];
        assert_tanh512(x86::tanh, crate::vmath::tanh, &near);
        // in lockstep (a layer's 3 R registers), every register its own values
        use crate::episode::snn512::R;
        use std::arch::x86_64::*;
        let mut s = 11u64;
        for _ in 0..1000 {
            let x: [f64; 3 * WIDE] = std::array::from_fn(|_| {
                s = crate::noise::mix64(s);
                let u = (s >> 11) as f64 / 9_007_199_254_740_992.0 - 0.5;
                u * [1e-9, 0.3, 4.0, 40.0][(s & 3) as usize]
            });
            // SAFETY: AVX-512F checked above; lanes 8k..8k+8 of x.
            let got = unsafe {
                x86::tanh_regs::<{ 3 * R }>(std::array::from_fn(|k| {
                    _mm512_loadu_pd(x[8 * k..].as_ptr())
                }))
            };
            assert_regs_are(&got, &x, crate::vmath::tanh);
        }
    }

    #[test]
    fn the_avx512_step_is_the_portable_step_bit_for_bit() {
        if !has_avx512() {
            return;
        }
        for seed in 0..4 {
            let c = group(seed);
            // SAFETY (both): AVX-512F checked above; c is 1-3-2-1.
            let p = unsafe { x86::Packed::new(&c) };
            let mut rng = seed;
            assert_step512_is_portable(
                &c,
                400,
                || errors(&mut rng),
                |e| unsafe { x86::step(&p, e) },
            );
        }
    }

    #[test]
    fn the_avx512_episode_is_the_portable_episode_bit_for_bit() {
        if !has_avx512() {
            return;
        }
        let groups: Vec<_> = (0..3).map(|seed| group(seed + 10)).collect();
        assert_plain_is_portable(&groups, plain);
    }

    #[test]
    fn other_shapes_take_the_portable_path() {
        let f = contiguous(&[("W1", 4), ("b1", 4), ("W2", 4), ("b2", 1)]);
        let layout = GenomeLayout::new("ann", 13, &f, &[], &[4], 3.3, 0.2).unwrap();
        let Genes::Ann { widths, layers } = &layout.genes else {
            panic!("an ANN layout")
        };
        let g = vec![0.5; 13];
        let c = AnnLanes::<f64, WIDE>::new(widths, layers, 13, &g, 3.3, 0).unwrap();
        assert!(plain(
            &c,
            &[0.0; 4],
            &[0.0; 4],
            Plant {
                d1: 0.0,
                d2: 0.0,
                n1: 0.0,
                n2: 0.0
            }
        )
        .is_none());
    }
}
