//! SPEC's episode (section 5), plain or with the training extras of `snnir.episode.Scenario`
//! (the radar delay in steps, the dropout mask: the last reading held), and the total
//! variation of u (the effort term), on the lane controllers of [`super::control`] in groups
//! of [`WIDE`] float64 lanes (or [`WIDE_F32`] float32 ones, `Precision::F32`).
//!
//! The plain episode (no delay, no dropout) keeps only the last two altitudes ([`plain`]); its
//! RMSAE is bit for bit that of the evaluator before issue 19 ([`super::baseline`], kept for
//! the benchmark; the paper preset's stored digests).

use super::control::{Controller, Groups};
use super::flight::Scores;
use super::lanes::{sel, WIDE, WIDE_F32};
use super::{check_episodes, check_genomes, rmsae, run_groups};
use super::{Episodes, LaneEpisodes, Plant, Precision};
use crate::error::{invalid, Result};
use crate::genome::GenomeLayout;
use crate::noise::episode_noise;

/// The extras: `delay` steps, `dropout` (R, T) row-major or empty (none).
#[derive(Debug, Clone, Copy)]
pub struct Extras<'a> {
    pub delay: usize,
    pub dropout: &'a [bool],
}

/// RMSAE and total variation of u of each genome on each episode, (N, R) row-major; the
/// controllers in `precision` (the plant, the errors and the scores in float64 either way).
pub fn evaluate(
    layout: &GenomeLayout,
    genomes: &[f64],
    plant: Plant,
    ep: &Episodes,
    extras: Extras,
    precision: Precision,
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
    let (genes, p, u_max) = (&layout.genes, layout.size, layout.u_max);
    Ok(match precision {
        Precision::F64 => run_groups(
            &Groups::<f64, WIDE>::new(genes, p, genomes, u_max)?,
            n,
            &ctx,
            parallel,
        ),
        Precision::F32 => run_groups(
            &Groups::<f32, WIDE_F32>::new(genes, p, genomes, u_max)?,
            n,
            &ctx,
            parallel,
        ),
    })
}

struct Ctx<'a> {
    refs: &'a [f64],
    noise: &'a [f64],
    t: usize,
    r: usize,
    plant: Plant,
    extras: Extras<'a>,
}

impl<const L: usize> LaneEpisodes<L> for Ctx<'_> {
    fn n_episodes(&self) -> usize {
        self.r
    }

    #[inline(always)]
    fn episode<C: Controller<L>>(&self, c: &C, e: usize) -> ([f64; L], [f64; L]) {
        if self.extras.delay == 0 && self.extras.dropout.is_empty() {
            let t = self.t;
            let (refs, noise) = (
                &self.refs[e * t..(e + 1) * t],
                &self.noise[e * t..(e + 1) * t],
            );
            return plain(c, refs, noise, self.plant);
        }
        let mut hist = vec![[0.0; L]; self.t + 1];
        episode(c, self, e, &mut hist)
    }
}

/// A SPEC episode without delay or dropout (`extras` empty): the measured altitude is this
/// step's, so the loop keeps only the last two altitudes and commands (the hot path of
/// evolution). Per lane the same operations as [`episode`] and as `super::baseline`; the
/// controller's specialised build of it where it has one (`super::snn512`), else
/// [`plain_portable`].
#[inline(always)]
fn plain<C: Controller<L>, const L: usize>(
    c: &C,
    refs: &[f64],
    noise: &[f64],
    pl: Plant,
) -> ([f64; L], [f64; L]) {
    match c.plain_episode(refs, noise, pl) {
        Some(out) => out,
        None => plain_portable(c, refs, noise, pl),
    }
}

/// [`plain`] in portable lane loops (the reference of the specialised builds' tests).
#[inline(always)]
pub(super) fn plain_portable<C: Controller<L>, const L: usize>(
    c: &C,
    refs: &[f64],
    noise: &[f64],
    pl: Plant,
) -> ([f64; L], [f64; L]) {
    let mut st = c.state();
    let mut h = [0.0f64; L];
    let mut h_prev = [0.0; L];
    let mut u_prev = [0.0; L];
    let mut sq = [0.0; L];
    let mut tv = [0.0; L];
    let mut diverged = [false; L];
    for (&r, &nk) in refs.iter().zip(noise) {
        let mut err = [0.0; L];
        for l in 0..L {
            diverged[l] |= !h[l].is_finite();
            err[l] = sel(diverged[l], 0.0, r - (h[l] + nk));
        }
        let u = c.step(&mut st, &err);
        for l in 0..L {
            let d = r - h[l];
            sq[l] += d * d;
            tv[l] += (u[l] - u_prev[l]).abs();
            let next = pl.step(h[l], h_prev[l], u[l], u_prev[l]);
            h_prev[l] = h[l];
            h[l] = next;
            u_prev[l] = u[l];
        }
    }
    let mut rms = [0.0; L];
    for l in 0..L {
        rms[l] = rmsae(sq[l], refs.len());
    }
    (rms, tv)
}

/// Episode `e` of a lane group (`snnir.episode._episode`): (RMSAE, TV) per lane.
#[inline(always)]
fn episode<C: Controller<L>, const L: usize>(
    c: &C,
    ctx: &Ctx,
    e: usize,
    hist: &mut [[f64; L]],
) -> ([f64; L], [f64; L]) {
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
    hist[0] = [0.0; L];
    let mut h_prev = [0.0; L];
    let mut u_prev = [0.0; L];
    let mut sq = [0.0; L];
    let mut tv = [0.0; L];
    let mut measured = [0.0; L];
    let mut diverged = [false; L];
    for k in 0..t {
        let h = hist[k];
        let (r, nk) = (refs[k], noise[k]);
        let held = k > 0 && !drop.is_empty() && drop[k];
        let mut err = [0.0; L];
        for l in 0..L {
            diverged[l] |= !h[l].is_finite();
            if !held {
                measured[l] = (if k >= delay { hist[k - delay][l] } else { 0.0 }) + nk;
            }
            let x = r - measured[l];
            err[l] = if diverged[l] { 0.0 } else { x };
        }
        let u = c.step(&mut st, &err);
        let mut next = [0.0; L];
        for l in 0..L {
            let d = r - h[l];
            sq[l] += d * d;
            tv[l] += (u[l] - u_prev[l]).abs();
            next[l] = pl.step(h[l], h_prev[l], u[l], u_prev[l]);
            h_prev[l] = h[l];
            u_prev[l] = u[l];
        }
        hist[k + 1] = next;
    }
    let mut rms = [0.0; L];
    for l in 0..L {
        rms[l] = rmsae(sq[l], t);
    }
    (rms, tv)
}

#[cfg(test)]
mod tests {
    use super::super::testkit::{genomes, paper_snn};
    use super::super::{baseline, evaluate_population};
    use super::*;

    fn case() -> (Vec<f64>, Plant) {
        let refs: Vec<f64> = (0..400)
            .map(|k| 0.5 + ((k / 40) % 4) as f64 * 0.6)
            .collect();
        let plant = Plant::PAPER;
        (refs, plant)
    }

    #[test]
    fn lanes_equal_the_baseline_bit_for_bit_whatever_the_group_fill() {
        let (refs, plant) = case();
        let ep = Episodes {
            refs: &refs,
            n_episodes: 2,
            n_steps: 200,
            noise_std: 0.1,
            seed: 5,
        };
        // 1 genome, a group but one, a full group, a group and one
        for n in [1, WIDE - 1, WIDE, WIDE + 1] {
            let g = genomes(n, 77);
            let got = evaluate_population(&paper_snn(), &g, plant, &ep, true).unwrap();
            let one = evaluate_population(&paper_snn(), &g, plant, &ep, false).unwrap();
            let base = baseline::evaluate_population(&paper_snn(), &g, plant, &ep, false).unwrap();
            assert_eq!(got, base, "{n} genomes");
            assert_eq!(got, one, "{n} genomes");
            // a genome's score does not depend on its neighbours
            let alone =
                evaluate_population(&paper_snn(), &g[(n - 1) * 80..], plant, &ep, false).unwrap();
            assert_eq!(alone[..], got[(n - 1) * 2..]);
        }
    }

    #[test]
    fn f32_lanes_are_close_to_f64() {
        let (refs, plant) = case();
        let ep = Episodes {
            refs: &refs,
            n_episodes: 1,
            n_steps: 400,
            noise_std: 0.05,
            seed: 1,
        };
        let g = genomes(WIDE_F32 + 3, 3);
        let none = Extras {
            delay: 0,
            dropout: &[],
        };
        let a = evaluate(&paper_snn(), &g, plant, &ep, none, Precision::F64, true).unwrap();
        let b = evaluate(&paper_snn(), &g, plant, &ep, none, Precision::F32, true).unwrap();
        let c = evaluate(&paper_snn(), &g, plant, &ep, none, Precision::F32, false).unwrap();
        assert_eq!(b.rmsae, c.rmsae);
        let mut rel: Vec<f64> = a
            .rmsae
            .iter()
            .zip(&b.rmsae)
            .map(|(x, y)| (x - y).abs() / x)
            .collect();
        rel.sort_by(f64::total_cmp);
        assert!(rel[rel.len() / 2] < 1e-5, "median {:e}", rel[rel.len() / 2]);
        assert!(rel[rel.len() - 1] < 2e-2, "max {:e}", rel[rel.len() - 1]);
        assert_eq!(Precision::parse("f32").unwrap(), Precision::F32);
        assert!(Precision::parse("f16").is_err());
    }
}
