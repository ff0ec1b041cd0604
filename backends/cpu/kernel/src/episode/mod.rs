//! SPEC's closed-loop episode (section 5) for a whole population: the evaluator of evolution.
//!
//! ```text
//! h_0 = h_{-1} = 0, u_{-1} = 0, controller reset;  for k in 0..T:
//!     e_k = h_ref[k] - (h_k + n_k);  u_k = controller(e_k)
//!     h_{k+1} = ((-d1) * h_k - d2 * h_{k-1}) + n1 * u_k + n2 * u_{k-1}
//! RMSAE = sqrt(sum_k (h_ref[k] - h_k)^2 / T),  +inf when that sum is not finite
//! ```
//!
//! The divergence rule (SPEC section 5): a non-finite altitude makes every later squared
//! error non-finite, so an episode whose sum is not finite has diverged and scores +inf, as
//! in numpy and torch. Lanes never fail on it (an encoder compare with NaN is false), so a
//! diverging individual does not stop its neighbours.
//!
//! The noise of an episode is computed once and shared by every individual (common random
//! numbers). Individuals run in lane groups (`lanes::WIDE` = 32 for SPEC's episode, `LANES` =
//! 8 for the flight model): structure-of-arrays state `[f64; L]` per neuron, so the compiler
//! vectorizes the encoder, neuron, trace, readout, tanh and plant updates across individuals;
//! every lane does exactly the reference's float64 operations in the reference's order, so a
//! lane's result does not depend on its neighbours, on the grouping or on the thread count. Groups are spread over cores with rayon (unless the
//! process is a fork of the one that started the pool: then it runs on the calling thread).

mod ann512;
pub mod baseline;
pub mod control;
pub mod flight;
mod grid512;
pub mod lanes;
mod snn512;
pub mod spec;

use crate::error::{invalid, Result};
use crate::genome::GenomeLayout;
use rayon::prelude::*;
use std::sync::atomic::{AtomicU32, Ordering};

pub use lanes::LANES;
pub use snn512::CAREFUL_STEP;

/// `h_{k+1} = -d1 h_k - d2 h_{k-1} + n1 u_k + n2 u_{k-1}` (`snnir.episode.LinearPlant`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plant {
    pub d1: f64,
    pub d2: f64,
    pub n1: f64,
    pub n2: f64,
}

impl Plant {
    /// The paper's identified blimp at 5 Hz, rounded as `bench/kernel.py` gives it (the
    /// examples' and the tests' plant; `blimp/model.py`, `blimp/README.md`).
    pub const PAPER: Plant = Plant {
        d1: -1.942617,
        d2: 0.943260,
        n1: -0.014989,
        n2: 0.020243,
    };

    #[inline(always)]
    pub(crate) fn step(&self, h: f64, h_prev: f64, u: f64, u_prev: f64) -> f64 {
        -self.d1 * h - self.d2 * h_prev + self.n1 * u + self.n2 * u_prev
    }
}

/// The episodes: `refs` is (R, T) row-major; noise `std * gaussian(seed, r, k)`.
#[derive(Debug, Clone)]
pub struct Episodes<'a> {
    pub refs: &'a [f64],
    pub n_episodes: usize,
    pub n_steps: usize,
    pub noise_std: f64,
    pub seed: u64,
}

/// The float a lane controller computes in: `F64` (the reference's arithmetic; equal to
/// numpy to 1e-9) or `F32` (SPEC's episodes for search: neurons, traces, readout and tanh in
/// float32 on twice the lanes per register; the encoder compares and the plant stay float64).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Precision {
    F64,
    F32,
}

impl Precision {
    /// "f64" or "f32".
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "f64" => Ok(Precision::F64),
            "f32" => Ok(Precision::F32),
            _ => invalid(format!("precision must be 'f64' or 'f32', got {s:?}")),
        }
    }
}

static POOL_OWNER: AtomicU32 = AtomicU32::new(0);

/// Whether this process may use the rayon pool: false in a fork of the process that started
/// it (the pool's threads do not survive `fork`, and waiting for them would deadlock).
pub fn parallel_allowed() -> bool {
    let me = std::process::id();
    match POOL_OWNER.compare_exchange(0, me, Ordering::SeqCst, Ordering::SeqCst) {
        Ok(_) => true,
        Err(owner) => owner == me,
    }
}

/// `f(item, out_chunk)` for each item and its chunk of `out`, on the rayon pool or here.
pub(crate) fn for_each_chunk<T: Sync>(
    items: &[T],
    out: &mut [f64],
    chunk: usize,
    parallel: bool,
    f: impl Fn(&T, &mut [f64]) + Sync,
) {
    if parallel {
        items
            .par_iter()
            .zip(out.par_chunks_mut(chunk))
            .for_each(|(item, o)| f(item, o));
    } else {
        items
            .iter()
            .zip(out.chunks_mut(chunk))
            .for_each(|(item, o)| f(item, o));
    }
}

pub(crate) fn check_episodes(ep: &Episodes, plant: Plant) -> Result<()> {
    let (r, t) = (ep.n_episodes, ep.n_steps);
    if r == 0 || t == 0 || ep.refs.len() != r * t {
        return invalid(format!(
            "references must be (episodes, steps), got {} values for {r}x{t}",
            ep.refs.len()
        ));
    }
    if let Some(k) = ep.refs.iter().position(|v| !v.is_finite()) {
        return invalid(format!("references must be finite (index {k})"));
    }
    if !(ep.noise_std.is_finite() && ep.noise_std >= 0.0) {
        return invalid(format!(
            "noise_std must be finite and >= 0, got {}",
            ep.noise_std
        ));
    }
    for (name, v) in [
        ("d1", plant.d1),
        ("d2", plant.d2),
        ("n1", plant.n1),
        ("n2", plant.n2),
    ] {
        if !v.is_finite() {
            return invalid(format!("plant coefficient {name} must be finite, got {v}"));
        }
    }
    Ok(())
}

/// SPEC's score of one episode: the root mean square, or +inf when the sum diverged.
#[inline(always)]
pub(crate) fn rmsae(sq: f64, t: usize) -> f64 {
    if sq.is_finite() {
        (sq / t as f64).sqrt()
    } else {
        f64::INFINITY
    }
}

pub(crate) use control::at_genome;

/// Episodes a lane group of `L` runs: (RMSAE, total variation of u) per lane of episode `e`.
pub(crate) trait LaneEpisodes<const L: usize>: Sync {
    fn n_episodes(&self) -> usize;
    fn episode<C: control::Controller<L>>(&self, c: &C, e: usize) -> ([f64; L], [f64; L]);
}

/// Every group's episodes, on the rayon pool (or here), each group in the widest build
/// (`lanes::dispatch`); (N, R) scores.
pub(crate) fn run_groups<F: lanes::Lane, const L: usize, E: LaneEpisodes<L>>(
    groups: &control::Groups<F, L>,
    n: usize,
    eps: &E,
    parallel: bool,
) -> flight::Scores {
    struct Run<'a, C, E, const L: usize> {
        c: &'a C,
        eps: &'a E,
        out: &'a mut [f64],
    }
    impl<const L: usize, C: control::Controller<L>, E: LaneEpisodes<L>> lanes::Work
        for Run<'_, C, E, L>
    {
        type Out = ();
        #[inline(always)]
        fn run(self) {
            let r = self.eps.n_episodes();
            let (rms, tv) = self.out.split_at_mut(L * r);
            for e in 0..r {
                let (a, b) = self.eps.episode(self.c, e);
                for l in 0..L {
                    rms[l * r + e] = a[l];
                    tv[l * r + e] = b[l];
                }
            }
        }
    }
    fn one<const L: usize, C: control::Controller<L>, E: LaneEpisodes<L>>(
        c: &C,
        eps: &E,
        out: &mut [f64],
    ) {
        lanes::dispatch(Run::<C, E, L> { c, eps, out });
    }
    let r = eps.n_episodes();
    let chunk = L * r * 2;
    let mut out = vec![0.0; groups.len() * chunk];
    let parallel = parallel && parallel_allowed();
    use control::Groups as G;
    match groups {
        G::Snn(g) => for_each_chunk(g, &mut out, chunk, parallel, |c, o| one(c, eps, o)),
        G::Ann(g) => for_each_chunk(g, &mut out, chunk, parallel, |c, o| one(c, eps, o)),
        G::Pid(g) => for_each_chunk(g, &mut out, chunk, parallel, |c, o| one(c, eps, o)),
    }
    unpack::<L>(&out, n, r)
}

/// Per-group blocks (L x R RMSAE, then L x R TV) to (N, R) scores.
fn unpack<const L: usize>(out: &[f64], n: usize, r: usize) -> flight::Scores {
    let chunk = L * r * 2;
    let mut rms = vec![0.0; n * r];
    let mut tv = vec![0.0; n * r];
    for (gi, o) in out.chunks(chunk).enumerate() {
        for l in 0..L.min(n.saturating_sub(gi * L)) {
            let i = gi * L + l;
            rms[i * r..(i + 1) * r].copy_from_slice(&o[l * r..(l + 1) * r]);
            tv[i * r..(i + 1) * r].copy_from_slice(&o[(L + l) * r..(L + l + 1) * r]);
        }
    }
    flight::Scores { rmsae: rms, tv }
}

/// `genomes` must be (N, p) row-major with N >= 1.
pub(crate) fn check_genomes(genomes: &[f64], p: usize) -> Result<usize> {
    if genomes.is_empty() || !genomes.len().is_multiple_of(p) {
        return invalid(format!(
            "genomes: expected (N, {p}) for this layout, got {} numbers",
            genomes.len()
        ));
    }
    Ok(genomes.len() / p)
}

/// RMSAE of each genome on each episode: (N, R) row-major, +inf where an episode diverged
/// (SPEC's plain episode on the lane groups of [`spec`]; bit for bit `baseline`'s result).
pub fn evaluate_population(
    layout: &GenomeLayout,
    genomes: &[f64],
    plant: Plant,
    ep: &Episodes,
    parallel: bool,
) -> Result<Vec<f64>> {
    let none = spec::Extras {
        delay: 0,
        dropout: &[],
    };
    Ok(spec::evaluate(layout, genomes, plant, ep, none, Precision::F64, parallel)?.rmsae)
}

#[cfg(test)]
pub(crate) mod testkit {
    use super::control::Controller;
    use super::lanes::WIDE;
    use super::Plant;

    /// Registers `got` (AVX-512F), lane l of register r for `x[8 r + l]`, equal `want` of
    /// those values bit for bit: a lockstep function's registers each kept its own lanes.
    #[cfg(target_arch = "x86_64")]
    pub fn assert_regs_are(got: &[std::arch::x86_64::__m512d], x: &[f64], want: fn(f64) -> f64) {
        for (r, g) in got.iter().enumerate() {
            let mut out = [0.0f64; 8];
            // SAFETY: the callers checked AVX-512F (they computed `got` with it).
            unsafe { std::arch::x86_64::_mm512_storeu_pd(out.as_mut_ptr(), *g) };
            for (l, o) in out.iter().enumerate() {
                let w = want(x[8 * r + l]);
                assert!(
                    o.to_bits() == w.to_bits(),
                    "f({}) = {o}, not {w}",
                    x[8 * r + l]
                );
            }
        }
    }

    /// `f` (8 lanes, AVX-512F) equals `want` bit for bit over the whole range, the special
    /// values, 4 steps either side of each of `near`, and densely on [-23, 23].
    #[cfg(target_arch = "x86_64")]
    pub fn assert_tanh512(
        f: unsafe fn(std::arch::x86_64::__m512d) -> std::arch::x86_64::__m512d,
        want: fn(f64) -> f64,
        near: &[f64],
    ) {
        use std::arch::x86_64::*;
        let special = [
            f64::NAN,
            -f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            0.0,
            -0.0,
        ];
        let close = near.iter().flat_map(|&c| {
            (-4i64..=4).flat_map(move |d| {
                let x = f64::from_bits((c.to_bits() as i64 + d) as u64);
                [x, -x]
            })
        });
        let xs: Vec<f64> = crate::tanh::tests::whole_range()
            .chain(special)
            .chain(close)
            .chain((0..20_000).map(|k| (k as f64 - 10_000.0) * 0.002_3))
            .collect();
        for chunk in xs.chunks(8) {
            let mut a = [0.0; 8];
            a[..chunk.len()].copy_from_slice(chunk);
            let mut got = [0.0; 8];
            // SAFETY: the callers check AVX-512F; 8-lane arrays.
            unsafe { _mm512_storeu_pd(got.as_mut_ptr(), f(_mm512_loadu_pd(a.as_ptr()))) };
            for (x, g) in a.iter().zip(got) {
                assert_eq!(g.to_bits(), want(*x).to_bits(), "tanh({x:e})");
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    use super::snn512::R;

    /// Whether this CPU has AVX-512F; when not, says so (the AVX-512 tests then have nothing
    /// to compare, and pass).
    pub fn has_avx512() -> bool {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx512f") {
            return true;
        }
        eprintln!("no AVX-512F here: nothing to compare");
        false
    }

    /// `step512` (a group's step on 8-lane registers, AVX-512F) equals `c.step` bit for bit
    /// for `steps` steps of the errors `errors` draws: the commands and, through them, the
    /// state. The callers check AVX-512F.
    #[cfg(target_arch = "x86_64")]
    pub fn assert_step512_is_portable<C: Controller<WIDE>>(
        c: &C,
        steps: usize,
        mut errors: impl FnMut() -> [f64; WIDE],
        mut step512: impl FnMut(&[std::arch::x86_64::__m512d; R]) -> [std::arch::x86_64::__m512d; R],
    ) {
        use std::arch::x86_64::*;
        let mut st = c.state();
        for k in 0..steps {
            let e = errors();
            let want = c.step(&mut st, &e);
            // SAFETY: AVX-512F checked by the callers; lanes 8r..8r+8 of WIDE arrays.
            let er: [__m512d; R] =
                std::array::from_fn(|r| unsafe { _mm512_loadu_pd(e[8 * r..].as_ptr()) });
            let u = step512(&er);
            let mut got = [0.0; WIDE];
            for (r, ur) in u.iter().enumerate() {
                // SAFETY: as above.
                unsafe { _mm512_storeu_pd(got[8 * r..].as_mut_ptr(), *ur) };
            }
            for l in 0..WIDE {
                assert_eq!(
                    got[l].to_bits(),
                    want[l].to_bits(),
                    "step {k} lane {l}: e = {:e}",
                    e[l]
                );
            }
        }
    }

    /// A specialised plain episode (`Controller::plain_episode`'s builds).
    pub type Plain<C> = fn(&C, &[f64], &[f64], Plant) -> Option<([f64; WIDE], [f64; WIDE])>;

    /// `plain` equals `spec::plain_portable` bit for bit for every group, on the paper's
    /// plant and on an unstable one (whose altitudes must diverge to inf and NaN somewhere).
    pub fn assert_plain_is_portable<C: Controller<WIDE>>(groups: &[C], plain: Plain<C>) {
        let refs: Vec<f64> = (0..600).map(|k| ((k / 60) % 4) as f64 * 0.7).collect();
        let mut noise = vec![0.0; 600];
        crate::noise::episode_noise(3, 0, 0.1, &mut noise);
        let plants = [
            Plant::PAPER,
            Plant {
                d1: -2.5,
                d2: 0.9,
                n1: 0.3,
                n2: 0.2,
            },
        ];
        let mut diverged = 0;
        for c in groups {
            for pl in plants {
                let got = plain(c, &refs, &noise, pl).expect("the specialised build");
                let want = super::spec::plain_portable(c, &refs, &noise, pl);
                for l in 0..WIDE {
                    assert_eq!(got.0[l].to_bits(), want.0[l].to_bits(), "rmsae lane {l}");
                    assert_eq!(got.1[l].to_bits(), want.1[l].to_bits(), "tv lane {l}");
                    diverged += got.0[l].is_infinite() as usize;
                }
            }
        }
        assert!(
            diverged > 0,
            "the unstable plant must exercise the divergence rule"
        );
    }

    pub use crate::genome::{paper_ann, paper_snn, PAPER_EDGES as EDGES};

    pub use crate::genome::paper_snn_genomes as genomes;
}
