//! Where the AVX-512 SNN episode's time goes (issue 19): callgrind has no AVX-512, and this
//! machine (a VM) has no hardware counters, so the step is timed whole and its parts are
//! timed alone, in this build and on this thread:
//!
//! - the whole episode (`episode::evaluate_population`, paper SNN, N random domain genomes x
//!   750 steps, one thread) with the careful step (`episode::grid512`: no subnormal
//!   operations), with the plain step everywhere (`episode::CAREFUL_STEP` off: the path
//!   before it, the same scores, asserted), and with the plain step and the CPU's
//!   flush-to-zero and denormals-are-zero bits set on this thread (not the reference's
//!   arithmetic), which removes every subnormal cost: interleaved, medians of 21 rounds;
//! - the encoder alone (9 compares and 45 masked moves per register, as `episode::snn512`);
//! - one multiply and add per register on normal values and on subnormal ones.
//!
//! `cargo run --release --example parts512 [genomes]`; the parts' figures are the best of 7.
//! On a CPU without AVX-512F it says so and stops.

#[cfg(target_arch = "x86_64")]
mod schedule;

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::schedule;
    use neuroblimp_kernel::episode::{evaluate_population, Plant, CAREFUL_STEP};
    use neuroblimp_kernel::genome::{paper_snn, paper_snn_genomes};
    use std::arch::x86_64::*;
    use std::hint::black_box;
    use std::sync::atomic::Ordering;
    use std::time::Instant;

    const R: usize = 4; // registers per 32-lane group
    const H: usize = 5; // hidden neurons
    const EDGES: usize = 9;

    fn best_of(mut f: impl FnMut()) -> f64 {
        let mut best = f64::INFINITY;
        for _ in 0..7 {
            let t = Instant::now();
            f();
            best = best.min(t.elapsed().as_secs_f64());
        }
        best
    }

    /// `steps` encoder steps of one group: per register the 9 masks `b <= e`, each applied
    /// to the 5 neurons' columns by masked moves from memory; the inputs feed `e` back so
    /// that no step can be skipped.
    #[target_feature(enable = "avx512f")]
    unsafe fn encoder(cols: &[[[__m512d; R]; H]], edges: &[f64; EDGES], steps: usize) -> f64 {
        let mut e = [-0.3, -0.1, 0.2, 0.5].map(|v| _mm512_set1_pd(v));
        for _ in 0..steps {
            for r in 0..R {
                let mut inp = [_mm512_setzero_pd(); H];
                for i in 0..H {
                    inp[i] = cols[0][i][r];
                }
                for (&b, col) in edges.iter().zip(&cols[1..]) {
                    let k = _mm512_cmp_pd_mask::<_CMP_LE_OQ>(_mm512_set1_pd(b), e[r]);
                    for i in 0..H {
                        inp[i] = _mm512_mask_mov_pd(inp[i], k, col[i][r]);
                    }
                }
                let mut s = inp[0];
                for v in &inp[1..] {
                    s = _mm512_add_pd(s, *v);
                }
                e[r] = _mm512_mul_pd(s, _mm512_set1_pd(-0.999));
            }
        }
        sum(&e)
    }

    /// `steps` rounds of `x = a x; s = s + w x` on 20 registers starting at `x0` (a trace's
    /// decay and its readout term): with `x0` subnormal every operation has a subnormal
    /// operand or result.
    #[target_feature(enable = "avx512f")]
    unsafe fn decay(x0: f64, steps: usize) -> f64 {
        let mut x = [_mm512_set1_pd(x0); 20];
        let (a, w) = (_mm512_set1_pd(0.999_999_9), _mm512_set1_pd(0.5));
        let mut s = [_mm512_setzero_pd(); 20];
        for _ in 0..steps {
            for (v, sv) in x.iter_mut().zip(s.iter_mut()) {
                *v = _mm512_mul_pd(a, *v);
                *sv = _mm512_add_pd(*sv, _mm512_mul_pd(w, *v));
            }
        }
        sum(&s)
    }

    #[target_feature(enable = "avx512f")]
    unsafe fn sum(v: &[__m512d]) -> f64 {
        v.iter().map(|r| _mm512_reduce_add_pd(*r)).sum()
    }

    /// Sets (or restores) MXCSR's flush-to-zero and denormals-are-zero bits on this thread.
    #[allow(deprecated)] // _mm_getcsr/_mm_setcsr: the only way to reach MXCSR from Rust
    fn ftz(on: bool) {
        // SAFETY: SSE is baseline on x86_64; only this thread's rounding controls change, and
        // they are restored before anything else runs on it.
        unsafe {
            let m = _mm_getcsr();
            _mm_setcsr(if on { m | 0x8040 } else { m & !0x8040 });
        }
    }

    pub fn main() {
        if !std::arch::is_x86_feature_detected!("avx512f") {
            println!("this CPU has no AVX-512F: nothing to time");
            return;
        }
        let n: usize = std::env::args()
            .nth(1)
            .and_then(|a| a.parse().ok())
            .unwrap_or(500);
        // The population of `examples/throughput`.
        let g = paper_snn_genomes(n, 1);
        let refs = schedule::refs(750);
        let ep = schedule::episodes(&refs);
        let plant = Plant::PAPER;
        let pop = paper_snn();
        let run = || evaluate_population(&pop, &g, plant, &ep, false).unwrap();
        let ieee = run();
        let groups = n.div_ceil(32) as f64;
        let group_steps = groups * 750.0;
        // Interleaved, so that the load of a shared machine hits the variants alike: the
        // careful step (the default), the plain step everywhere (the path before it), and
        // the plain step with flush-to-zero (no subnormal costs at all). Each round times
        // the three back to back; the figures are the medians over the rounds (of the
        // times, and of each round's ratios).
        let rounds = 21;
        let mut times = vec![[0.0f64; 3]; rounds];
        let mut same = true;
        for round in times.iter_mut() {
            for (k, t) in round.iter_mut().enumerate() {
                CAREFUL_STEP.store(k == 0, Ordering::Relaxed);
                ftz(k == 2);
                let start = Instant::now();
                let got = black_box(run());
                *t = start.elapsed().as_secs_f64();
                ftz(false);
                same &= k == 2 || got == ieee;
            }
        }
        CAREFUL_STEP.store(true, Ordering::Relaxed);
        assert!(
            same,
            "the plain step's scores differ from the careful step's"
        );
        let median = |f: &dyn Fn(&[f64; 3]) -> f64| {
            let mut v: Vec<f64> = times.iter().map(f).collect();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let per = |t: f64, k: f64| t / k * 1e9;
        let careful = median(&|t| t[0]);
        let whole = per(careful, group_steps);
        println!(
            "episode, one thread: {:.0} ns per group step (32 lanes; {:.1} M network steps/s)",
            whole,
            (n * 750) as f64 / careful / 1e6
        );
        println!(
            "  the plain step everywhere: {:.0} ns (the careful step x{:.2} faster, the same scores)",
            per(median(&|t| t[1]), group_steps),
            median(&|t| t[1] / t[0])
        );
        println!(
            "  the plain step with flush-to-zero: {:.0} ns (x{:.2} the careful step)",
            per(median(&|t| t[2]), group_steps),
            median(&|t| t[0] / t[2])
        );
        let steps = 200_000;
        let z = unsafe { _mm512_set1_pd(0.01) };
        let cols = vec![[[z; R]; H]; EDGES + 1];
        let edges: [f64; EDGES] = std::array::from_fn(|k| -0.4 + 0.1 * k as f64);
        let t_enc = best_of(|| {
            // SAFETY: AVX-512F checked above.
            black_box(unsafe { encoder(&cols, &edges, steps) });
        });
        let enc = per(t_enc, steps as f64);
        println!(
            "  the encoder alone: {enc:.0} ns ({:.0} % of the step)",
            enc / whole * 100.0
        );
        let ops = (steps * 20 * 3) as f64;
        let t_norm = best_of(|| {
            // SAFETY: AVX-512F checked above.
            black_box(unsafe { decay(black_box(1.0), black_box(steps / 10)) });
        });
        let t_sub = best_of(|| {
            // SAFETY: AVX-512F checked above.
            black_box(unsafe { decay(black_box(1e-310), black_box(steps / 10)) });
        });
        println!(
            "  a register operation on normal values {:.2} ns, with subnormal lanes {:.1} ns ({:.0}x)",
            per(t_norm, ops / 10.0),
            per(t_sub, ops / 10.0),
            t_sub / t_norm
        );
    }
}

fn main() {
    #[cfg(target_arch = "x86_64")]
    x86::main();
    #[cfg(not(target_arch = "x86_64"))]
    println!("not an x86_64 CPU: nothing to time");
}
