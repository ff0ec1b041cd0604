//! SPEC's plain episode (section 5, no delay, no dropout) for a float64 SNN group of
//! [`WIDE`] lanes in explicit AVX-512F intrinsics: the evolution's hot path.
//!
//! Why it exists (issue 19): the portable lane loops (`control.rs`, `spec.rs`) run at a
//! quarter of the machine's arithmetic rate; LLVM kept their accumulators and state in memory
//! between neurons and steps. Here the group is `R` = 4 registers of 8 lanes; the encoder's
//! masks `b_m <= e` are computed once per step and register, edge-major (one `__mmask8` live),
//! each neuron's column picked by a masked move; spikes are compare masks, the reset and the
//! trace's `alpha_t * z` masked moves; the readout's tanh is `crate::tanh`'s operations on whole
//! registers, the group's R registers in lockstep (`tanh_regs`); the paper's 9 edges have an
//! unrolled encoder (`step::<H, 9>`), other counts its loop. Every lane does the portable
//! path's float64 operations in its order (separate multiplies and adds, no FMA), so the
//! scores are the same bits (tested below against `spec::plain_portable` and
//! `SnnLanes::step`, NaN, infinities and edge-equal errors included). Other CPUs, other hidden widths and float32 groups take the portable path.
//!
//! The measured reason for its `unsafe` (the intrinsics need AVX-512F, checked at run time):
//! `target/release/examples/throughput 1|2 500` of this build against that of commit 0a51217,
//! alternately, three rounds, load 1.9-2.8, the lanes against the baseline evaluator in the
//! same process: one thread 3.34x -> 4.46x (**1.34x**), both cores 3.60x -> 4.13x (1.15x).
//! The traces of silent neurons decay through the subnormals on their way to zero, and every
//! operation with a subnormal operand or result takes a microcode assist (about 180 normal
//! operations' time here: `examples/parts512`). A register with such a trace, or one a step
//! away (`grid512::low`, from each lane's decay and readout weight), takes the careful step:
//! those traces and the register's readout sum scaled by 2^600 (`grid512`), the same float64
//! results with no subnormal operation: 1.07-1.09x faster than the plain step side by side
//! (`examples/parts512`; flush-to-zero, not the reference's arithmetic, ran the plain step
//! 1.22-1.30x faster; BENCHMARKS.md, issue 19, "Sixth stop").

use super::control::SnnLanes;
use super::lanes::WIDE;
use super::Plant;

/// 8-lane registers per group.
#[cfg(target_arch = "x86_64")]
pub(super) const R: usize = WIDE / 8;

/// The hidden widths with a specialised build (the paper's SNN has 5 neurons).
#[cfg(target_arch = "x86_64")]
const H: usize = 5;

/// [`Controller::plain_episode`](super::control::Controller::plain_episode) of an SNN group:
/// `Some` for a float64 group of [`WIDE`] lanes with [`H`] hidden neurons on a CPU with
/// AVX-512F.
#[inline(always)]
pub(super) fn plain<F: super::lanes::Lane, const L: usize>(
    c: &SnnLanes<F, L>,
    refs: &[f64],
    noise: &[f64],
    pl: Plant,
) -> Option<([f64; L], [f64; L])> {
    #[cfg(target_arch = "x86_64")]
    {
        let c = (c as &dyn std::any::Any).downcast_ref::<SnnLanes<f64, WIDE>>()?;
        if c.h != H || !std::is_x86_feature_detected!("avx512f") {
            return None;
        }
        // SAFETY: the CPU has AVX-512F (checked above), the only requirement of `x86::plain`.
        let (rms, tv) = unsafe { x86::plain::<H>(c, refs, noise, pl) };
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

/// Whether groups take the careful step (on, the default). Off, every register takes the
/// plain step: the path before it, the same bits, kept so that `examples/parts512` can time
/// the two side by side in one process.
pub static CAREFUL_STEP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(true);

#[cfg(target_arch = "x86_64")]
pub(super) mod x86 {
    use super::{SnnLanes, CAREFUL_STEP, R, WIDE};
    use crate::episode::grid512::x86::{from_scaled, grid_mul, low, low_bound, to_scaled};
    use crate::episode::{rmsae, Plant};
    use crate::tanh::{CLAMP, LN2_HI, LN2_LO, LOG2E, MAGIC, Q};
    use std::arch::x86_64::*;
    use std::sync::atomic::Ordering;

    /// One neuron's parameters, per register.
    #[derive(Clone, Copy)]
    pub(super) struct Neuron {
        tau_v: [__m512d; R],
        theta: [__m512d; R],
        tau_t: [__m512d; R],
        alpha_t: [__m512d; R],
        w_out: [__m512d; R],
    }

    /// A group's parameters in registers' layout: `cols[j][i][r]` is column j of neuron i
    /// (edge-major: the step reads them in that order).
    pub(super) struct Packed<const H: usize> {
        edges: Vec<f64>,
        cols: Vec<[[__m512d; R]; H]>,
        neurons: [Neuron; H],
        u_max: __m512d,
        /// `alpha_t 2^K`: the spike's share of a scaled trace (`grid512`).
        alpha_scaled: [[__m512d; R]; H],
        /// Per lane, where a trace is low (`grid512::low_bound`).
        low_bound: [[__m512i; R]; H],
        /// Whether the group's parameters are within `grid512`'s bounds, so that a register
        /// with a low trace may take the careful step.
        pub(super) careful: bool,
    }

    /// The state: `v[i][r]`, `x[i][r]`.
    pub(super) type State<const H: usize> = ([[__m512d; R]; H], [[__m512d; R]; H]);

    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(in crate::episode) unsafe fn reg(a: &[f64; WIDE], r: usize) -> __m512d {
        // SAFETY: lanes 8r..8r+8 of a WIDE array, r < R.
        _mm512_loadu_pd(a[8 * r..8 * r + 8].as_ptr())
    }

    /// The two tanh's first steps (`crate::tanh`, `crate::vmath`): |x| and 2 min(|x|, CLAMP)
    /// (CLAMP < |x| ? CLAMP : |x|, vminpd's operand order: NaN stays NaN, as there).
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(in crate::episode) unsafe fn doubled(x: __m512d) -> (__m512d, __m512d) {
        let ax = _mm512_abs_pd(x);
        let a = _mm512_min_pd(_mm512_set1_pd(CLAMP), ax);
        (ax, _mm512_add_pd(a, a))
    }

    /// Their scale 2^n, from the low bits of `t = y log2(e) + MAGIC`.
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(in crate::episode) unsafe fn pow2(t: __m512d) -> __m512d {
        let bits = _mm512_add_epi64(_mm512_castpd_si512(t), _mm512_set1_epi64(1023));
        _mm512_castsi512_pd(_mm512_slli_epi64::<52>(bits))
    }

    /// `th.copysign(x)`: the magnitude of `th`, the sign of `x`.
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(in crate::episode) unsafe fn copysign(th: __m512d, x: __m512d) -> __m512d {
        let sign = _mm512_set1_epi64(i64::MIN);
        _mm512_castsi512_pd(_mm512_or_epi64(
            _mm512_andnot_epi64(sign, _mm512_castpd_si512(th)),
            _mm512_and_epi64(sign, _mm512_castpd_si512(x)),
        ))
    }

    impl<const H: usize> Packed<H> {
        /// # Safety
        /// The CPU must have AVX-512F; `c.h == H`.
        #[target_feature(enable = "avx512f")]
        pub(super) unsafe fn new(c: &SnnLanes<f64, WIDE>) -> Self {
            let z = [_mm512_setzero_pd(); R];
            let mut cols = vec![[z; H]; c.n];
            for (j, col) in cols.iter_mut().enumerate() {
                for (i, ci) in col.iter_mut().enumerate() {
                    for (r, cr) in ci.iter_mut().enumerate() {
                        *cr = reg(&c.cols[i * c.n + j], r);
                    }
                }
            }
            let zero = Neuron {
                tau_v: z,
                theta: z,
                tau_t: z,
                alpha_t: z,
                w_out: z,
            };
            let mut neurons = [zero; H];
            for (nr, src) in neurons.iter_mut().zip(&c.neurons) {
                for r in 0..R {
                    nr.tau_v[r] = reg(&src.tau_v, r);
                    nr.theta[r] = reg(&src.theta, r);
                    nr.tau_t[r] = reg(&src.tau_t, r);
                    nr.alpha_t[r] = reg(&src.alpha_t, r);
                    nr.w_out[r] = reg(&src.w_out, r);
                }
            }
            let scale = _mm512_set1_pd(SCALE);
            let alpha_scaled = neurons.map(|nr| nr.alpha_t.map(|a| _mm512_mul_pd(a, scale)));
            let mut low_bounds = [[_mm512_setzero_si512(); R]; H];
            for (b, src) in low_bounds.iter_mut().zip(&c.neurons) {
                let lanes: [i64; WIDE] =
                    std::array::from_fn(|l| low_bound(src.tau_t[l], src.w_out[l]));
                for (r, br) in b.iter_mut().enumerate() {
                    // SAFETY: lanes 8r..8r+8 of a WIDE array, r < R.
                    *br = _mm512_loadu_si512(lanes[8 * r..].as_ptr().cast());
                }
            }
            Packed {
                edges: c.edges.clone(),
                cols,
                neurons,
                u_max: _mm512_set1_pd(c.u_max),
                alpha_scaled,
                low_bound: low_bounds,
                careful: CAREFUL_STEP.load(Ordering::Relaxed) && careful_bounds(c),
            }
        }
    }

    /// The encoder's edge count with an unrolled build: the paper's (`genome::PAPER_EDGES`).
    pub(super) const PAPER_E: usize = crate::genome::PAPER_EDGES.len();

    /// 2^K, `grid512`'s scale.
    const SCALE: f64 = 4.149_515_568_880_993e180; // 2^600

    /// `grid512`'s bounds for every lane's trace parameters: decays 0 or 2^-50 <= |tau_t| <=
    /// 1, spikes |alpha_t| <= 2^100 (so traces stay below 2^423 for 2^300 steps), readout
    /// weights 0 or 2^-50 <= |w_out| <= 2^100; all finite.
    fn careful_bounds(c: &SnnLanes<f64, WIDE>) -> bool {
        let (lo, hi) = (2f64.powi(-50), 2f64.powi(100));
        let gain = |w: f64, top: f64| w == 0.0 || (lo..=top).contains(&w.abs());
        c.neurons.iter().all(|nr| {
            (0..WIDE).all(|l| {
                gain(nr.tau_t[l], 1.0) && nr.alpha_t[l].abs() <= hi && gain(nr.w_out[l], hi)
            })
        })
    }

    /// A neuron's membrane on register `r` (SPEC section 2): `v = tau_v v + input`, the spike
    /// mask `v >= theta`, and the reset.
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn membrane(nr: &Neuron, r: usize, v: &mut __m512d, inp: __m512d) -> __mmask8 {
        let vv = _mm512_add_pd(_mm512_mul_pd(nr.tau_v[r], *v), inp);
        let z = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(vv, nr.theta[r]);
        *v = _mm512_mask_mov_pd(vv, z, _mm512_setzero_pd());
        z
    }

    /// A neuron's trace on register `r` after the spikes `z` (SPEC section 2):
    /// `tau_t x + alpha_t z`, with `alpha_t * 0 = +0.0`.
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn trace(nr: &Neuron, r: usize, x: __m512d, z: __mmask8) -> __m512d {
        let spike = _mm512_maskz_mov_pd(z, nr.alpha_t[r]);
        _mm512_add_pd(_mm512_mul_pd(nr.tau_t[r], x), spike)
    }

    /// `crate::tanh::tanh` on 8 lanes (the tests' entry to [`tanh_regs`]).
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[cfg(test)]
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn tanh(x: __m512d) -> __m512d {
        tanh_regs([x])[0]
    }

    /// `crate::tanh::tanh` on the 8 lanes of each of `N` registers: its operations, in its
    /// order, each on all the registers in turn: one broadcast per constant, and `N`
    /// independent chains side by side (the likely reasons; this VM has no counters to show
    /// it) for the whole step 1.16-1.21x (`examples/throughput 1 500`, against the
    /// baseline in the same process; BENCHMARKS.md, issue 19, "Seventh stop").
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(super) unsafe fn tanh_regs<const N: usize>(x: [__m512d; N]) -> [__m512d; N] {
        let y = x.map(|v| doubled(v).1);
        let magic = _mm512_set1_pd(MAGIC);
        let (log2e, hi, lo) = (
            _mm512_set1_pd(LOG2E),
            _mm512_set1_pd(LN2_HI),
            _mm512_set1_pd(LN2_LO),
        );
        let t: [__m512d; N] =
            std::array::from_fn(|k| _mm512_add_pd(_mm512_mul_pd(y[k], log2e), magic));
        let r: [__m512d; N] = std::array::from_fn(|k| {
            let n = _mm512_sub_pd(t[k], magic);
            _mm512_sub_pd(
                _mm512_sub_pd(y[k], _mm512_mul_pd(n, hi)),
                _mm512_mul_pd(n, lo),
            )
        });
        let mut p = [_mm512_set1_pd(Q[0]); N];
        for &c in &Q[1..] {
            let c = _mm512_set1_pd(c);
            for k in 0..N {
                p[k] = _mm512_add_pd(_mm512_mul_pd(p[k], r[k]), c);
            }
        }
        let (one, two) = (_mm512_set1_pd(1.0), _mm512_set1_pd(2.0));
        std::array::from_fn(|k| {
            let q = _mm512_add_pd(_mm512_mul_pd(_mm512_mul_pd(p[k], r[k]), r[k]), r[k]);
            let scale = pow2(t[k]);
            let m = _mm512_add_pd(_mm512_mul_pd(q, scale), _mm512_sub_pd(scale, one));
            copysign(_mm512_div_pd(m, _mm512_add_pd(m, two)), x[k])
        })
    }

    /// `SnnLanes::step` on the errors `e` (per register): the commands u. `E` is the
    /// encoder's edge count, or 0 for any count (`p.edges.len()`, a loop): a constant count
    /// unrolls the encoder, 1.05-1.09x the whole step (`examples/parts512` on a temporary
    /// build with both steps, side by side in one process; BENCHMARKS.md, issue 19, "Seventh
    /// stop"); the encoder over slices instead ran 0.80x.
    ///
    /// # Safety
    /// The CPU must have AVX-512F; `E` is 0 or `p.edges.len()`.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(super) unsafe fn step<const H: usize, const E: usize>(
        p: &Packed<H>,
        s: &mut State<H>,
        e: &[__m512d; R],
    ) -> [__m512d; R] {
        let (v, x) = s;
        let zero = _mm512_setzero_pd();
        let mut u = [zero; R];
        // Empty for E = 0. Arrays, not slices: LLVM unrolls their loops.
        let edges: &[f64; E] = p.edges[..E].try_into().expect("E edges");
        let cols: &[[[__m512d; R]; H]; E] = p.cols[1..=E].try_into().expect("E + 1 columns");
        for r in 0..R {
            // The encoder (SPEC section 1), edge-major: one mask per edge and register,
            // applied to every neuron's column (the last edge b_m <= e picks column m + 1).
            let mut inp = [zero; H];
            for i in 0..H {
                inp[i] = p.cols[0][i][r];
            }
            if E == 0 {
                for (&b, col) in p.edges.iter().zip(&p.cols[1..]) {
                    let k = _mm512_cmp_pd_mask::<_CMP_LE_OQ>(_mm512_set1_pd(b), e[r]);
                    for i in 0..H {
                        inp[i] = _mm512_mask_mov_pd(inp[i], k, col[i][r]);
                    }
                }
            }
            for j in 0..E {
                let k = _mm512_cmp_pd_mask::<_CMP_LE_OQ>(_mm512_set1_pd(edges[j]), e[r]);
                for i in 0..H {
                    inp[i] = _mm512_mask_mov_pd(inp[i], k, cols[j][i][r]);
                }
            }
            // -0.0 + p = p: the readout's sum starts from its first term.
            let mut acc = _mm512_set1_pd(-0.0);
            let lows: [__mmask8; H] = if p.careful {
                std::array::from_fn(|i| low(x[i][r], p.low_bound[i][r]))
            } else {
                [0; H]
            };
            if lows.iter().any(|&m| m != 0) {
                // A trace near the subnormals: that trace, and the readout's sum, scaled by
                // 2^K (`grid512`): the same float64 results without a subnormal operation.
                let scale = _mm512_set1_pd(SCALE);
                for i in 0..H {
                    let nr = &p.neurons[i];
                    let z = membrane(nr, r, &mut v[i][r], inp[i]);
                    let term = if lows[i] != 0 {
                        let spike = _mm512_maskz_mov_pd(z, p.alpha_scaled[i][r]);
                        let xs = _mm512_add_pd(grid_mul(nr.tau_t[r], to_scaled(x[i][r])), spike);
                        x[i][r] = from_scaled(xs);
                        grid_mul(nr.w_out[r], xs)
                    } else {
                        // No low lane: its product is normal, and scales exactly.
                        x[i][r] = trace(nr, r, x[i][r], z);
                        _mm512_mul_pd(_mm512_mul_pd(nr.w_out[r], x[i][r]), scale)
                    };
                    acc = _mm512_add_pd(acc, term);
                }
                u[r] = from_scaled(acc);
                #[cfg(test)]
                super::tests::CAREFUL.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                continue;
            }
            for i in 0..H {
                let nr = &p.neurons[i];
                let z = membrane(nr, r, &mut v[i][r], inp[i]);
                x[i][r] = trace(nr, r, x[i][r], z);
                acc = _mm512_add_pd(acc, _mm512_mul_pd(nr.w_out[r], x[i][r]));
            }
            u[r] = acc;
        }
        tanh_regs(u).map(|t| _mm512_mul_pd(p.u_max, t))
    }

    /// The zero state.
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn state<const H: usize>() -> State<H> {
        let z = [[_mm512_setzero_pd(); R]; H];
        (z, z)
    }

    /// `spec::plain_portable` for this group: (RMSAE, TV) per lane.
    ///
    /// # Safety
    /// The CPU must have AVX-512F; `c.h == H`.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn plain<const H: usize>(
        c: &SnnLanes<f64, WIDE>,
        refs: &[f64],
        noise: &[f64],
        pl: Plant,
    ) -> ([f64; WIDE], [f64; WIDE]) {
        let p = Packed::<H>::new(c);
        let mut s = state::<H>();
        // SAFETY: AVX-512F (this function's requirement); the closures inherit the feature;
        // `E` is 0 or the edge count.
        match p.edges.len() {
            PAPER_E => episode(refs, noise, pl, |e| unsafe {
                step::<H, PAPER_E>(&p, &mut s, e)
            }),
            _ => episode(refs, noise, pl, |e| unsafe { step::<H, 0>(&p, &mut s, e) }),
        }
    }

    /// `spec::plain_portable`'s loop around a controller's step on registers (this SNN's,
    /// `super::super::ann512`'s ANN): (RMSAE, TV) per lane.
    ///
    /// # Safety
    /// The CPU must have AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(in crate::episode) unsafe fn episode(
        refs: &[f64],
        noise: &[f64],
        pl: Plant,
        mut step: impl FnMut(&[__m512d; R]) -> [__m512d; R],
    ) -> ([f64; WIDE], [f64; WIDE]) {
        let zero = _mm512_setzero_pd();
        let (mut h, mut h_prev, mut u_prev) = ([zero; R], [zero; R], [zero; R]);
        let (mut sq, mut tv) = ([zero; R], [zero; R]);
        let mut diverged: [__mmask8; R] = [0; R];
        let inf = _mm512_set1_pd(f64::INFINITY);
        // -d1 * h - d2 * h_prev + n1 * u + n2 * u_prev, left to right (`Plant::step`).
        let (d1, d2) = (_mm512_set1_pd(-pl.d1), _mm512_set1_pd(pl.d2));
        let (n1, n2) = (_mm512_set1_pd(pl.n1), _mm512_set1_pd(pl.n2));
        for (&rk, &nk) in refs.iter().zip(noise) {
            let (rv, nv) = (_mm512_set1_pd(rk), _mm512_set1_pd(nk));
            let mut err = [zero; R];
            for q in 0..R {
                let finite = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(_mm512_abs_pd(h[q]), inf);
                diverged[q] |= !finite;
                err[q] = _mm512_maskz_sub_pd(!diverged[q], rv, _mm512_add_pd(h[q], nv));
            }
            let u = step(&err);
            for q in 0..R {
                let d = _mm512_sub_pd(rv, h[q]);
                sq[q] = _mm512_add_pd(sq[q], _mm512_mul_pd(d, d));
                tv[q] = _mm512_add_pd(tv[q], _mm512_abs_pd(_mm512_sub_pd(u[q], u_prev[q])));
                let next = _mm512_add_pd(
                    _mm512_add_pd(
                        _mm512_sub_pd(_mm512_mul_pd(d1, h[q]), _mm512_mul_pd(d2, h_prev[q])),
                        _mm512_mul_pd(n1, u[q]),
                    ),
                    _mm512_mul_pd(n2, u_prev[q]),
                );
                h_prev[q] = h[q];
                h[q] = next;
                u_prev[q] = u[q];
            }
        }
        let (mut rms, mut tvs) = ([0.0; WIDE], [0.0; WIDE]);
        for q in 0..R {
            // SAFETY: lanes 8q..8q+8 of WIDE arrays, q < R.
            _mm512_storeu_pd(rms[8 * q..8 * q + 8].as_mut_ptr(), sq[q]);
            _mm512_storeu_pd(tvs[8 * q..8 * q + 8].as_mut_ptr(), tv[q]);
        }
        for v in rms.iter_mut() {
            *v = rmsae(*v, refs.len());
        }
        (rms, tvs)
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::super::testkit::has_avx512;
    use super::super::testkit::{
        assert_plain_is_portable, assert_regs_are, assert_step512_is_portable, assert_tanh512,
        genomes, paper_snn, EDGES,
    };
    use super::*;
    use crate::genome::Genes;

    /// Register-steps that took the careful (scaled) branch.
    pub(super) static CAREFUL: std::sync::atomic::AtomicUsize =
        std::sync::atomic::AtomicUsize::new(0);

    fn group(seed: u64) -> SnnLanes<f64, WIDE> {
        lanes_of(genomes(WIDE, seed))
    }

    fn lanes_of(g: Vec<f64>) -> SnnLanes<f64, WIDE> {
        let layout = paper_snn();
        let Genes::Snn { edges, h, genes } = &layout.genes else {
            panic!("an SNN layout")
        };
        SnnLanes::new(edges, *h, genes, layout.size, &g, layout.u_max, 0).unwrap()
    }

    /// A group whose traces decay into the subnormals within a few hundred steps, and whose
    /// readout terms get there too: fast decays, tiny and subnormal spikes, tiny and huge
    /// weights, at and beside `grid512`'s bounds (`wild`: beyond them, in one lane).
    fn subnormal_group(seed: u64, wild: bool) -> SnnLanes<f64, WIDE> {
        let mut g = genomes(WIDE, seed);
        let mut s = seed ^ 0x5eed;
        let mut pick = |xs: &[f64]| {
            s = crate::noise::mix64(s);
            xs[(s % xs.len() as u64) as usize] * if s >> 63 == 1 { -1.0 } else { 1.0 }
        };
        let tiny = 2f64.powi(-50);
        for lane in g.chunks_mut(80) {
            for k in 0..5 {
                lane[50 + k] = pick(&[0.01, 0.2, 1.0]).abs(); // theta: spikes now and then
                lane[65 + k] = pick(&[0.0, tiny, 1e-9, 1e-3, 0.05, 0.2, 0.5, 1.0]).abs();
                lane[70 + k] = pick(&[
                    0.0,
                    5e-324,
                    3e-310,
                    1e-300,
                    2f64.powi(-1000),
                    1.0,
                    2f64.powi(100),
                ])
                .abs();
                lane[75 + k] = pick(&[0.0, tiny, 1e-3, 5.0, 2f64.powi(100)]);
            }
        }
        if wild {
            g[65] = 1e-300; // a decay below 2^-50
            g[70] = 2f64.powi(200); // a spike above 2^100
        }
        lanes_of(g)
    }

    /// Errors that probe the encoder and the masks: every edge exactly, its neighbours,
    /// NaN, the infinities, signed zeros, subnormals, huge values, and uniform draws.
    fn errors(s: &mut u64) -> [f64; WIDE] {
        let mut e = [0.0; WIDE];
        for v in e.iter_mut() {
            *s = crate::noise::mix64(*s);
            let b = EDGES[(*s % 9) as usize];
            *v = match (*s >> 8) % 12 {
                0 => b,
                1 => f64::from_bits(b.to_bits() + 1),
                2 => f64::from_bits(b.to_bits().wrapping_sub(1)),
                3 => f64::NAN,
                4 => f64::INFINITY,
                5 => f64::NEG_INFINITY,
                6 => -0.0,
                7 => f64::from_bits(*s >> 13), // tiny and subnormal up to ~1e-300
                8 => 1e300 * (((*s >> 20) % 3) as f64 - 1.0),
                _ => ((*s >> 11) as f64 / 9_007_199_254_740_992.0 - 0.5) * 2.0,
            };
        }
        e
    }

    #[test]
    fn the_avx512_tanh_is_crate_tanh_bit_for_bit() {
        if !has_avx512() {
            return;
        }
        assert_tanh512(x86::tanh, crate::tanh::tanh, &[crate::tanh::CLAMP]);
        // in lockstep, every register its own values (none takes another's)
        let mut rng = 7;
        for _ in 0..2000 {
            let e = errors(&mut rng).map(|v| v * 7.0);
            // SAFETY: AVX-512F checked above; lanes 8r..8r+8 of a WIDE array.
            let got = unsafe { x86::tanh_regs::<R>(std::array::from_fn(|r| x86::reg(&e, r))) };
            assert_regs_are(&got, &e, crate::tanh::tanh);
        }
    }

    /// `x86::step` equals `SnnLanes::step` bit for bit for `steps` steps of `errors`, with
    /// the unrolled encoder of the paper's edges and with the encoder's loop (`E` = 0).
    fn assert_step_is_portable(c: &SnnLanes<f64, WIDE>, seed: u64, steps: usize) {
        if c.edges.len() == x86::PAPER_E {
            assert_step_is_portable_with::<{ x86::PAPER_E }>(c, seed, steps);
        }
        assert_step_is_portable_with::<0>(c, seed, steps);
    }

    fn assert_step_is_portable_with<const E: usize>(
        c: &SnnLanes<f64, WIDE>,
        seed: u64,
        steps: usize,
    ) {
        // SAFETY (all): the callers check AVX-512F; c.h == H; E is 0 or the edge count.
        let p = unsafe { x86::Packed::<H>::new(c) };
        let mut s = unsafe { x86::state::<H>() };
        let mut rng = seed;
        assert_step512_is_portable(
            c,
            steps,
            || errors(&mut rng),
            |e| unsafe { x86::step::<H, E>(&p, &mut s, e) },
        );
    }

    /// A group of 5 neurons behind 3 edges (not the paper's 9: the encoder's loop).
    fn three_edge_group(seed: u64) -> SnnLanes<f64, WIDE> {
        let f = crate::genome::snn_fields(4, 5);
        let edges = [-0.1, 0.0, 0.2];
        let layout =
            crate::genome::GenomeLayout::new("snn", 50, &f, &edges, &[5], 3.3, 0.2).unwrap();
        let Genes::Snn { edges, h, genes } = &layout.genes else {
            panic!("an SNN layout")
        };
        // the paper domains' draws: 20 of the 50 input weights, the other 30 genes
        let g: Vec<f64> = genomes(WIDE, seed)
            .chunks(80)
            .flat_map(|lane| lane[..20].iter().chain(&lane[50..]).copied())
            .collect();
        SnnLanes::new(edges, *h, genes, layout.size, &g, layout.u_max, 0).unwrap()
    }

    #[test]
    fn other_encoder_sizes_are_the_portable_ones_bit_for_bit() {
        if !has_avx512() {
            return;
        }
        for seed in 0..3 {
            assert_step_is_portable(&three_edge_group(seed), seed, 400);
        }
        let groups: Vec<_> = (0..3).map(|seed| three_edge_group(seed + 30)).collect();
        assert_plain_is_portable(&groups, plain);
    }

    #[test]
    fn the_avx512_step_is_the_portable_step_bit_for_bit() {
        if !has_avx512() {
            return;
        }
        for seed in 0..4 {
            assert_step_is_portable(&group(seed), seed, 400);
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
    fn traces_through_the_subnormals_are_the_portable_ones_bit_for_bit() {
        if !has_avx512() {
            return;
        }
        use std::sync::atomic::Ordering::Relaxed;
        let groups: Vec<_> = (0..6).map(|seed| subnormal_group(seed, false)).collect();
        let before = CAREFUL.load(Relaxed);
        assert_plain_is_portable(&groups, plain);
        assert!(
            CAREFUL.load(Relaxed) > before,
            "the careful branch must have run"
        );
        // Beyond grid512's bounds the group keeps the plain step (and the same bits).
        // SAFETY: AVX-512F checked above; c.h == H.
        let wild = subnormal_group(99, true);
        assert!(!unsafe { x86::Packed::<H>::new(&wild) }.careful);
        assert_plain_is_portable(&[wild], plain);
    }

    #[test]
    fn the_careful_step_is_the_portable_step_bit_for_bit() {
        if !has_avx512() {
            return;
        }
        use std::sync::atomic::Ordering::Relaxed;
        let before = CAREFUL.load(Relaxed);
        for seed in 0..4 {
            let c = subnormal_group(seed + 20, false);
            // SAFETY: AVX-512F checked above; c.h == H.
            assert!(unsafe { x86::Packed::<H>::new(&c) }.careful);
            assert_step_is_portable(&c, seed, 600);
        }
        assert!(
            CAREFUL.load(Relaxed) > before,
            "the careful branch must have run"
        );
    }
}
