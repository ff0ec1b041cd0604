//! A fixed amount of work for `valgrind --tool=callgrind` (instruction counts per step):
//! `steps kernel N` runs N single-kernel steps of a paper-sized SNN; `steps eval N` evaluates
//! 32 genomes (one lane group of SPEC's episode) for N closed-loop steps, `steps baseline N`
//! the same on the kept baseline (`episode::baseline`), `steps ann N` and `steps ann-baseline
//! N` 32 ANN genomes (the 1-3-2-1 layout); `steps eval-f32 N` 64 genomes (one float32 group); `steps flight N` 8 genomes (one lane
//! group) on the flight model (SPEC section 5b, N ticks). bench/kernel.py takes the
//! difference of two N to remove the fixed cost.

use neuroblimp_kernel::episode::flight::{self, Flight, FlightModel};
use neuroblimp_kernel::episode::{baseline, evaluate_population, spec, Plant, Precision};
use neuroblimp_kernel::genome::{paper_ann, paper_snn, PAPER_EDGES};
use neuroblimp_kernel::{Kernel, SnnParams};

mod schedule;

fn genome(seed: u64) -> Vec<f64> {
    let mut s = seed;
    (0..80)
        .map(|k| {
            s = neuroblimp_kernel::noise::mix64(s);
            let u = (s >> 11) as f64 / 9_007_199_254_740_992.0;
            match k {
                50..=54 => 0.001 + u,
                55..=59 | 65..=69 => u,
                60..=64 | 70..=74 => 2.0 * u,
                _ => 10.0 * u - 5.0,
            }
        })
        .collect()
}

fn main() {
    let what = std::env::args().nth(1).unwrap_or_else(|| "kernel".into());
    let n: usize = std::env::args()
        .nth(2)
        .and_then(|a| a.parse().ok())
        .unwrap_or(10_000);
    if what == "kernel" {
        let g = genome(1);
        let p = SnnParams {
            edges: &PAPER_EDGES,
            w_in: &g[..50],
            theta: &g[50..55],
            tau_v: &g[55..60],
            alpha_v: &g[60..65],
            tau_t: &g[65..70],
            alpha_t: &g[70..75],
            w_out: &g[75..80],
            u_max: 3.3,
        };
        let mut k = Kernel::snn_f64(&p).unwrap();
        let errors: Vec<f64> = (0..n).map(|t| ((t as f64) * 0.37).sin() * 0.5).collect();
        let mut out = vec![0.0; n];
        k.run(&errors, &mut out).unwrap();
        println!("{}", out.iter().sum::<f64>());
    } else {
        let count = if what == "flight" { 8 } else { 32 };
        let g: Vec<f64> = (0..count).flat_map(genome).collect();
        let refs = schedule::refs(n);
        let ep = schedule::episodes(&refs);
        let plant = Plant {
            d1: -2.0,
            d2: 1.0,
            n1: 0.01,
            n2: 0.01,
        };
        let pop = paper_snn();
        if what == "flight" {
            let m = FlightModel::flat_radar(n, 1);
            let fl = Flight {
                model: &m,
                refs: &refs,
                n_episodes: 1,
                n_ticks: n,
                seed: 1,
            };
            let r = flight::evaluate(&pop, &g, &fl, false).unwrap();
            println!("{}", r.rmsae.iter().sum::<f64>());
        } else if what == "ann" || what == "ann-baseline" {
            let ann = paper_ann();
            let g: Vec<f64> = g.chunks(80).flat_map(|c| c[..17].to_vec()).collect();
            let g: Vec<f64> = g.iter().map(|v| v * 0.3).collect();
            let r = if what == "ann" {
                evaluate_population(&ann, &g, plant, &ep, false).unwrap()
            } else {
                baseline::evaluate_population(&ann, &g, plant, &ep, false).unwrap()
            };
            println!("{}", r.iter().sum::<f64>());
        } else if what == "eval-f32" {
            let none = spec::Extras {
                delay: 0,
                dropout: &[],
            };
            let g: Vec<f64> = g.iter().chain(g.iter()).copied().collect();
            let r = spec::evaluate(&pop, &g, plant, &ep, none, Precision::F32, false).unwrap();
            println!("{}", r.rmsae.iter().sum::<f64>());
        } else if what == "baseline" {
            let r = baseline::evaluate_population(&pop, &g, plant, &ep, false).unwrap();
            println!("{}", r.iter().sum::<f64>());
        } else {
            let r = evaluate_population(&pop, &g, plant, &ep, false).unwrap();
            println!("{}", r.iter().sum::<f64>());
        }
    }
}
