//! The episode the examples time (`throughput`, `parts512`, `steps`): set points 0, 1 and
//! 2 m held 75 steps each, one episode, radar noise 0.05 m, seed 1.

use neuroblimp_kernel::episode::Episodes;

/// The references of `n` steps.
pub fn refs(n: usize) -> Vec<f64> {
    (0..n).map(|k| ((k / 75) % 3) as f64).collect()
}

/// One episode over `refs`.
pub fn episodes(refs: &[f64]) -> Episodes<'_> {
    Episodes {
        refs,
        n_episodes: 1,
        n_steps: refs.len(),
        noise_std: 0.05,
        seed: 1,
    }
}
