//! Closed-loop throughput of the population evaluator (paper SNN, N genomes x 750 steps):
//! `cargo run --release --example throughput [threads] [genomes]` prints today's lane path
//! (`episode::evaluate_population`) beside the kept baseline (`episode::baseline`), and the
//! paper's ANN 1-3-2-1 on the same episode (issue 19: its lanes at least as fast per step as
//! the SNN's), interleaved in one process; bench/kernel.py is the full benchmark.

use neuroblimp_kernel::episode::lanes::{dispatch, Work};
use neuroblimp_kernel::episode::{baseline, evaluate_population, Plant};
use neuroblimp_kernel::genome::{paper_ann, paper_snn, paper_snn_genomes};
use neuroblimp_kernel::noise::mix64;
use std::time::Instant;

mod schedule;

/// The machine's ceiling for the step's arithmetic: `reps` rounds of `a = a * m + c` (a
/// multiply and an add, unfused, as the SNN's) on 64 independent float64 lanes (8 AVX-512
/// registers: enough chains to hide the latency), in the build the evaluator runs in.
struct Ceiling {
    reps: usize,
}

impl Work for Ceiling {
    type Out = f64;
    #[inline(always)]
    fn run(self) -> f64 {
        let mut a = [0.0f64; 64];
        for (k, v) in a.iter_mut().enumerate() {
            *v = 1.0 + k as f64 * 1e-9;
        }
        let (m, c) = (
            std::hint::black_box(0.999_999_9),
            std::hint::black_box(1e-7),
        );
        for _ in 0..self.reps {
            for v in a.iter_mut() {
                *v = *v * m + c;
            }
        }
        a.iter().sum()
    }
}

/// Lane float operations (multiplies and adds) per second on one thread.
fn ceiling() -> f64 {
    let reps = 2_000_000;
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t = Instant::now();
        std::hint::black_box(dispatch(Ceiling { reps }));
        best = best.min(t.elapsed().as_secs_f64());
    }
    (2 * 64 * reps) as f64 / best
}

fn main() {
    let parallel = std::env::args().nth(1).map(|a| a != "1").unwrap_or(true);
    let n: usize = std::env::args()
        .nth(2)
        .and_then(|a| a.parse().ok())
        .unwrap_or(500);
    let g = paper_snn_genomes(n, 1);
    // the ANN's draws continue that stream (one `mix64` per gene)
    let mut s = (0..n * 80).fold(1u64, |s, _| mix64(s));
    let refs = schedule::refs(750);
    let ep = schedule::episodes(&refs);
    let plant = Plant::PAPER;
    let pop = paper_snn();
    // The paper's ANN, genes uniform on [-5, 5).
    let ann = paper_ann();
    let ga: Vec<f64> = (0..n * 17)
        .map(|_| {
            s = mix64(s);
            (s >> 11) as f64 / 9_007_199_254_740_992.0 * 10.0 - 5.0
        })
        .collect();
    let a = evaluate_population(&pop, &g, plant, &ep, parallel).unwrap();
    let b = baseline::evaluate_population(&pop, &g, plant, &ep, parallel).unwrap();
    assert_eq!(a, b, "the lane path differs from the baseline");
    let reps = (40_000 / n).max(3);
    // SNN lanes, SNN baseline, ANN lanes
    let mut best = [f64::INFINITY; 3];
    for _ in 0..5 {
        for (k, b) in best.iter_mut().enumerate() {
            let t = Instant::now();
            for _ in 0..reps {
                std::hint::black_box(match k {
                    0 => evaluate_population(&pop, &g, plant, &ep, parallel).unwrap(),
                    1 => baseline::evaluate_population(&pop, &g, plant, &ep, parallel).unwrap(),
                    _ => evaluate_population(&ann, &ga, plant, &ep, parallel).unwrap(),
                });
            }
            *b = b.min(t.elapsed().as_secs_f64());
        }
    }
    let rate = |dt: f64| (reps * n * 750) as f64 / dt / 1e6;
    let flops = ceiling();
    println!(
        "ceiling: {:.2} G lane multiplies and adds per second on one thread ({} build): \
         {:.0} of them per network step at the lanes' rate",
        flops / 1e9,
        neuroblimp_kernel::episode::lanes::isa(),
        flops / (rate(best[0]) * 1e6) * if parallel { 2.0 } else { 1.0 }
    );
    println!(
        "lanes {:.1} M network steps/s, baseline {:.1} M (x{:.2}; parallel={parallel}, {n} genomes)",
        rate(best[0]),
        rate(best[1]),
        best[1] / best[0]
    );
    println!(
        "ann lanes {:.1} M network steps/s (x{:.2} the SNN lanes' per step)",
        rate(best[2]),
        best[0] / best[2]
    );
}
