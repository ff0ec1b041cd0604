//! SPEC's episode (section 5) with the training extras of `snnir.episode.Scenario`: the radar
//! delay in steps, the dropout mask (the last reading held), and the total variation of u
//! (the effort term), on the lane controllers of [`super::control`].
//!
//! The plain episode (no delay, no dropout, no effort) stays on [`super::baseline`], bit for
//! bit today's evaluator (the paper preset's stored digests).

use super::control::{Controller, Groups};
use super::flight::Scores;
use super::lanes::LANES;
use super::{check_episodes, check_genomes, rmsae, run_groups, Episodes, LaneEpisodes, Plant};
use crate::error::{invalid, Result};
use crate::genome::GenomeLayout;
use crate::noise::episode_noise;

/// The extras: `delay` steps, `dropout` (R, T) row-major or empty (none).
#[derive(Debug, Clone, Copy)]
pub struct Extras<'a> {
    pub delay: usize,
    pub dropout: &'a [bool],
}

/// RMSAE and total variation of u of each genome on each episode, (N, R) row-major.
pub fn evaluate(
    layout: &GenomeLayout,
    genomes: &[f64],
    plant: Plant,
    ep: &Episodes,
    extras: Extras,
    parallel: bool,
) -> Result<Scores> {
    let n = check_genomes(genomes, layout.size)?;
    check_episodes(ep, plant)?;
    let (r, t) = (ep.n_episodes, ep.n_steps);
    if !(extras.dropout.is_empty() || extras.dropout.len() == r * t) {
        return invalid(format!(
            "the dropout mask must be (episodes, steps) = ({r}, {t}), got {} values",
            extras.dropout.len()
        ));
    }
    let mut noise = vec![0.0; r * t];
    for (e, row) in noise.chunks_mut(t).enumerate() {
        episode_noise(ep.seed, e as u64, ep.noise_std, row);
    }
    let ctx = Ctx {
        refs: ep.refs,
        noise: &noise,
        t,
        r,
        plant,
        extras,
    };
    let groups = Groups::<f64, LANES>::new(&layout.genes, layout.size, genomes, layout.u_max)?;
    Ok(run_groups(&groups, n, &ctx, parallel))
}

/// Per-group blocks (LANES x R RMSAE, then LANES x R TV) to (N, R) scores.
pub(crate) fn unpack(out: &[f64], n: usize, r: usize) -> Scores {
    let chunk = LANES * r * 2;
    let mut rms = vec![0.0; n * r];
    let mut tv = vec![0.0; n * r];
    for (gi, o) in out.chunks(chunk).enumerate() {
        for l in 0..LANES.min(n.saturating_sub(gi * LANES)) {
            let i = gi * LANES + l;
            rms[i * r..(i + 1) * r].copy_from_slice(&o[l * r..(l + 1) * r]);
            tv[i * r..(i + 1) * r].copy_from_slice(&o[(LANES + l) * r..(LANES + l + 1) * r]);
        }
    }
    Scores { rmsae: rms, tv }
}

struct Ctx<'a> {
    refs: &'a [f64],
    noise: &'a [f64],
    t: usize,
    r: usize,
    plant: Plant,
    extras: Extras<'a>,
}

impl LaneEpisodes for Ctx<'_> {
    fn n_episodes(&self) -> usize {
        self.r
    }

    #[inline(always)]
    fn episode<C: Controller<LANES>>(&self, c: &C, e: usize) -> ([f64; LANES], [f64; LANES]) {
        let mut hist = vec![[0.0; LANES]; self.t + 1];
        episode(c, self, e, &mut hist)
    }
}

/// Episode `e` of a lane group (`snnir.episode._episode`): (RMSAE, TV) per lane.
#[inline(always)]
fn episode<C: Controller<LANES>>(
    c: &C,
    ctx: &Ctx,
    e: usize,
    hist: &mut [[f64; LANES]],
) -> ([f64; LANES], [f64; LANES]) {
    let t = ctx.t;
    let refs = &ctx.refs[e * t..(e + 1) * t];
    let noise = &ctx.noise[e * t..(e + 1) * t];
    let drop = if ctx.extras.dropout.is_empty() {
        &[][..]
    } else {
        &ctx.extras.dropout[e * t..(e + 1) * t]
    };
    let delay = ctx.extras.delay;
    let pl = ctx.plant;
    let mut st = c.state();
    hist[0] = [0.0; LANES];
    let mut h_prev = [0.0; LANES];
    let mut u_prev = [0.0; LANES];
    let mut sq = [0.0; LANES];
    let mut tv = [0.0; LANES];
    let mut measured = [0.0; LANES];
    let mut diverged = [false; LANES];
    for k in 0..t {
        let h = hist[k];
        let (r, nk) = (refs[k], noise[k]);
        let held = k > 0 && !drop.is_empty() && drop[k];
        let mut err = [0.0; LANES];
        for l in 0..LANES {
            diverged[l] |= !h[l].is_finite();
            if !held {
                measured[l] = (if k >= delay { hist[k - delay][l] } else { 0.0 }) + nk;
            }
            let x = r - measured[l];
            err[l] = if diverged[l] { 0.0 } else { x };
        }
        let u = c.step(&mut st, &err);
        let mut next = [0.0; LANES];
        for l in 0..LANES {
            let d = r - h[l];
            sq[l] += d * d;
            tv[l] += (u[l] - u_prev[l]).abs();
            next[l] = pl.step(h[l], h_prev[l], u[l], u_prev[l]);
            h_prev[l] = h[l];
            u_prev[l] = u[l];
        }
        hist[k + 1] = next;
    }
    let mut rms = [0.0; LANES];
    for l in 0..LANES {
        rms[l] = rmsae(sq[l], t);
    }
    (rms, tv)
}
