//! Closed-loop throughput of the population evaluator (paper SNN, 100 genomes x 750 steps).
//! `cargo run --release --example throughput [threads]`; bench/kernel.py is the full benchmark.

use neuroblimp_kernel::episode::{evaluate_population, Episodes, Plant};
use neuroblimp_kernel::genome::{contiguous, GenomeLayout};
use neuroblimp_kernel::noise::mix64;
use std::time::Instant;

fn main() {
    let edges = [-0.4, -0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3, 0.4];
    let mut s = 1u64;
    let mut g = Vec::new();
    for _ in 0..100 {
        for k in 0..80 {
            s = mix64(s);
            let u = (s >> 11) as f64 / 9_007_199_254_740_992.0;
            g.push(match k {
                50..=54 => 0.001 + u,
                55..=59 | 65..=69 => u,
                60..=64 | 70..=74 => 2.0 * u,
                _ => 10.0 * u - 5.0,
            });
        }
    }
    let refs: Vec<f64> = (0..750).map(|k| ((k / 75) % 3) as f64).collect();
    let ep = Episodes {
        refs: &refs,
        n_episodes: 1,
        n_steps: 750,
        noise_std: 0.05,
        seed: 1,
    };
    let plant = Plant {
        d1: -2.0,
        d2: 1.0,
        n1: 0.01,
        n2: 0.01,
    };
    let fields = contiguous(&[
        ("w_in", 50),
        ("theta", 5),
        ("tau_v", 5),
        ("alpha_v", 5),
        ("tau_t", 5),
        ("alpha_t", 5),
        ("w_out", 5),
    ]);
    let pop = GenomeLayout::new("snn", 80, &fields, &edges, &[5], 3.3, 0.2).unwrap();
    let parallel = std::env::args().nth(1).map(|a| a != "1").unwrap_or(true);
    let reps = 200;
    let t = Instant::now();
    for _ in 0..reps {
        std::hint::black_box(evaluate_population(&pop, &g, plant, &ep, parallel).unwrap());
    }
    let dt = t.elapsed().as_secs_f64();
    println!(
        "{:.1} M network steps/s (parallel={parallel})",
        (reps * 100 * 750) as f64 / dt / 1e6
    );
}
