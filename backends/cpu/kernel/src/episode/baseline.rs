//! The evaluator of SPEC's episode before issue 19, kept unchanged as the benchmark's baseline
//! (`bench/kernel.py` runs it side by side with `super::evaluate_population`, which gives the
//! same bits). Not used by evolution. SNN individuals in lane groups of 8 with per-lane bit masks, ANN and PID one
//! individual at a time through the single-network kernels, the tanh of `crate::tanh`.

use super::{at_genome, check_episodes, for_each_chunk, parallel_allowed, rmsae, Episodes, Plant};
use crate::error::{invalid, Result};
use crate::genome::{Genes, GenomeLayout, SnnGenes, Span};
use crate::kernel::pid::{Pid, PidState};
use crate::kernel::{Ann, Snn, SnnParams};
use crate::noise::episode_noise;
use crate::tanh;

const LANES: usize = 8;

/// RMSAE of each genome on each episode: (N, R) row-major, +inf where an episode diverged.
/// `genomes` is (N, P) row-major with P = `layout.size`.
pub fn evaluate_population(
    layout: &GenomeLayout,
    genomes: &[f64],
    plant: Plant,
    ep: &Episodes,
    parallel: bool,
) -> Result<Vec<f64>> {
    let p = layout.size;
    if genomes.is_empty() || !genomes.len().is_multiple_of(p) {
        return invalid(format!(
            "genomes: expected (N, {p}) for this layout, got {} numbers",
            genomes.len()
        ));
    }
    check_episodes(ep, plant)?;
    let (r, t) = (ep.n_episodes, ep.n_steps);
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
    };
    let mut out = vec![0.0; (genomes.len() / p) * r];
    let parallel = parallel && parallel_allowed();
    let u_max = layout.u_max;
    match &layout.genes {
        Genes::Snn { edges, h, genes } => {
            let lanes: Vec<LaneSnn> = genomes
                .chunks(p * LANES)
                .enumerate()
                .map(|(g, chunk)| LaneSnn::new(edges, *h, genes, p, chunk, u_max, g * LANES))
                .collect::<Result<_>>()?;
            for_each_chunk(&lanes, &mut out, r * LANES, parallel, |lane, o| {
                lane.run(&ctx, o)
            });
        }
        Genes::Ann { widths, layers } => {
            let nets: Vec<Ann<f64>> = genomes
                .chunks(p)
                .enumerate()
                .map(|(i, g)| {
                    ann_from_genome(widths, layers, g, u_max).map_err(|e| at_genome(i, e))
                })
                .collect::<Result<_>>()?;
            for_each_chunk(&nets, &mut out, r, parallel, |net, o| {
                let mut net = net.clone();
                scalar_episodes(&ctx, o, |e| net.step(e), || {});
            });
        }
        Genes::Pid { dt, kp, ki, kd } => {
            let pids: Vec<Pid<f64>> = genomes
                .chunks(p)
                .enumerate()
                .map(|(i, g)| {
                    Pid::new(g[*kp], g[*ki], g[*kd], *dt, u_max).map_err(|e| at_genome(i, e))
                })
                .collect::<Result<_>>()?;
            for_each_chunk(&pids, &mut out, r, parallel, |pid, o| {
                let st = std::cell::Cell::new(PidState::default());
                let step = |e| {
                    let mut s = st.get();
                    let u = pid.step(&mut s, e);
                    st.set(s);
                    u
                };
                scalar_episodes(&ctx, o, step, || st.set(PidState::default()));
            });
        }
    }
    Ok(out)
}

struct Ctx<'a> {
    refs: &'a [f64],
    noise: &'a [f64],
    t: usize,
    r: usize,
    plant: Plant,
}

fn scalar_episodes(ctx: &Ctx, out: &mut [f64], mut step: impl FnMut(f64) -> f64, reset: impl Fn()) {
    for e in 0..ctx.r {
        reset();
        let refs = &ctx.refs[e * ctx.t..(e + 1) * ctx.t];
        let noise = &ctx.noise[e * ctx.t..(e + 1) * ctx.t];
        let (mut h, mut h_prev, mut u_prev, mut sq) = (0.0, 0.0, 0.0, 0.0);
        for k in 0..ctx.t {
            let err = refs[k] - (h + noise[k]);
            let u = step(err);
            let d = refs[k] - h;
            sq += d * d;
            let hn = ctx.plant.step(h, h_prev, u, u_prev);
            h_prev = h;
            h = hn;
            u_prev = u;
        }
        out[e] = rmsae(sq, ctx.t);
    }
}

fn ann_from_genome(
    widths: &[usize],
    layers: &[(Span, Span)],
    g: &[f64],
    u_max: f64,
) -> Result<Ann<f64>> {
    let layers: Vec<_> = widths
        .windows(2)
        .zip(layers)
        .map(|(w, (wm, b))| (wm.of(g), w[1], w[0], b.of(g)))
        .collect();
    Ann::new(&layers, u_max)
}

/// One lane group of SNN individuals, parameters in structure-of-arrays form.
struct LaneSnn {
    edges: Vec<f64>,
    h: usize,
    /// Folded weights `alpha_v * W`, index `j * h + i`, one value per lane.
    aw: Vec<[f64; LANES]>,
    theta: Vec<[f64; LANES]>,
    tau_v: Vec<[f64; LANES]>,
    tau_t: Vec<[f64; LANES]>,
    alpha_t: Vec<[f64; LANES]>,
    w_out: Vec<[f64; LANES]>,
    used: usize,
    u_max: f64,
}

impl LaneSnn {
    /// `chunk`: up to LANES genomes of `p` genes; missing lanes repeat the last genome
    /// (results dropped).
    fn new(
        edges: &[f64],
        h: usize,
        genes: &SnnGenes,
        p: usize,
        chunk: &[f64],
        u_max: f64,
        first: usize,
    ) -> Result<Self> {
        let n = edges.len() + 1;
        let used = chunk.len() / p;
        let z = [0.0; LANES];
        let mut s = LaneSnn {
            edges: edges.to_vec(),
            h,
            aw: vec![z; n * h],
            theta: vec![z; h],
            tau_v: vec![z; h],
            tau_t: vec![z; h],
            alpha_t: vec![z; h],
            w_out: vec![z; h],
            used,
            u_max,
        };
        for l in 0..LANES {
            let g = &chunk[l.min(used - 1) * p..(l.min(used - 1) + 1) * p];
            let w = genes.w_in.of(g);
            let params = SnnParams {
                edges,
                w_in: w,
                theta: genes.theta.of(g),
                tau_v: genes.tau_v.of(g),
                alpha_v: genes.alpha_v.of(g),
                tau_t: genes.tau_t.of(g),
                alpha_t: genes.alpha_t.of(g),
                w_out: genes.w_out.of(g),
                u_max,
            };
            // Validate exactly as a single kernel would, with the genome's index.
            Snn::<f64>::new(&params).map_err(|e| at_genome(first + l.min(used - 1), e))?;
            for i in 0..h {
                for j in 0..n {
                    s.aw[j * h + i][l] = params.alpha_v[i] * w[i * n + j];
                }
                s.theta[i][l] = params.theta[i];
                s.tau_v[i][l] = params.tau_v[i];
                s.tau_t[i][l] = params.tau_t[i];
                s.alpha_t[i][l] = params.alpha_t[i];
                s.w_out[i][l] = params.w_out[i];
            }
        }
        Ok(s)
    }

    fn run(&self, ctx: &Ctx, out: &mut [f64]) {
        let mut v = vec![[0.0; LANES]; self.h];
        let mut x = vec![[0.0; LANES]; self.h];
        let mut rms = [0.0; LANES];
        for e in 0..ctx.r {
            let refs = &ctx.refs[e * ctx.t..(e + 1) * ctx.t];
            let noise = &ctx.noise[e * ctx.t..(e + 1) * ctx.t];
            let sq = run_lanes(self, ctx.plant, refs, noise, &mut v, &mut x);
            for l in 0..LANES {
                rms[l] = rmsae(sq[l], ctx.t);
            }
            for l in 0..self.used {
                out[l * ctx.r + e] = rms[l];
            }
        }
    }
}

/// One episode of a lane group; returns the sums of squared errors. Dispatches to a build
/// with AVX-512 or AVX2 where the CPU has it (the same operations, wider registers).
fn run_lanes(
    s: &LaneSnn,
    plant: Plant,
    refs: &[f64],
    noise: &[f64],
    v: &mut [[f64; LANES]],
    x: &mut [[f64; LANES]],
) -> [f64; LANES] {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked above), the only requirement of this build.
            return unsafe { lanes_avx512(s, plant, refs, noise, v, x) };
        }
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked above).
            return unsafe { lanes_avx2(s, plant, refs, noise, v, x) };
        }
    }
    lanes_generic(s, plant, refs, noise, v, x)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn lanes_avx512(
    s: &LaneSnn,
    plant: Plant,
    refs: &[f64],
    noise: &[f64],
    v: &mut [[f64; LANES]],
    x: &mut [[f64; LANES]],
) -> [f64; LANES] {
    lanes_generic(s, plant, refs, noise, v, x)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn lanes_avx2(
    s: &LaneSnn,
    plant: Plant,
    refs: &[f64],
    noise: &[f64],
    v: &mut [[f64; LANES]],
    x: &mut [[f64; LANES]],
) -> [f64; LANES] {
    lanes_generic(s, plant, refs, noise, v, x)
}

/// All ones where `c`, else zero: a lane mask the compiler keeps in vector registers.
#[inline(always)]
fn mask(c: bool) -> u64 {
    (c as u64).wrapping_neg()
}

/// `a` where the mask is set, else `b`, as bit operations (vectorizes, unlike a branch).
#[inline(always)]
fn select(m: u64, a: f64, b: f64) -> f64 {
    f64::from_bits((a.to_bits() & m) | (b.to_bits() & !m))
}

#[inline(always)]
fn lanes_generic(
    s: &LaneSnn,
    plant: Plant,
    refs: &[f64],
    noise: &[f64],
    v: &mut [[f64; LANES]],
    x: &mut [[f64; LANES]],
) -> [f64; LANES] {
    let h = s.h;
    v.fill([0.0; LANES]);
    x.fill([0.0; LANES]);
    let mut hh = [0.0; LANES];
    let mut hp = [0.0; LANES];
    let mut up = [0.0; LANES];
    let mut sq = [0.0; LANES];
    let mut inp = vec![[0.0; LANES]; h];
    let nd1 = -plant.d1;
    let (col0, cols) = s.aw.split_at(h);
    for (&r, &nk) in refs.iter().zip(noise) {
        let mut e = [0.0; LANES];
        for l in 0..LANES {
            e[l] = r - (hh[l] + nk);
        }
        // Encoder and column gather in one pass: edges ascend, so the last edge b_m <= e
        // selects column m + 1, which is column #{m : b_m <= e} (SPEC section 1).
        inp.copy_from_slice(col0);
        for (&b, col) in s.edges.iter().zip(cols.chunks_exact(h)) {
            let mut m = [0u64; LANES];
            for l in 0..LANES {
                m[l] = mask(b <= e[l]);
            }
            for (dst, c) in inp.iter_mut().zip(col) {
                for l in 0..LANES {
                    dst[l] = select(m[l], c[l], dst[l]);
                }
            }
        }
        let mut acc = [0.0; LANES];
        let params = s
            .tau_v
            .iter()
            .zip(&s.theta)
            .zip(&s.tau_t)
            .zip(&s.alpha_t)
            .zip(&s.w_out);
        for (i, (((((tv, th), tt), at), wo), (vi, (xi, ii)))) in params
            .zip(v.iter_mut().zip(x.iter_mut().zip(&inp)))
            .enumerate()
        {
            for l in 0..LANES {
                let vv = tv[l] * vi[l] + ii[l];
                let z = mask(vv >= th[l]);
                vi[l] = select(z, 0.0, vv);
                // tau_t * X + alpha_t * z, with alpha_t * 0 = +0.0 as in the reference.
                xi[l] = tt[l] * xi[l] + select(z, at[l], 0.0);
                let p = wo[l] * xi[l];
                acc[l] = if i == 0 { p } else { acc[l] + p };
            }
        }
        let mut u = [0.0; LANES];
        for l in 0..LANES {
            u[l] = s.u_max * tanh::tanh(acc[l]);
        }
        for l in 0..LANES {
            let d = r - hh[l];
            sq[l] += d * d;
            let hn = nd1 * hh[l] - plant.d2 * hp[l] + plant.n1 * u[l] + plant.n2 * up[l];
            hp[l] = hh[l];
            hh[l] = hn;
            up[l] = u[l];
        }
    }
    sq
}

#[cfg(test)]
mod tests {
    use super::super::testkit::{paper_snn, EDGES};
    use super::*;
    use crate::kernel::Kernel;

    fn genomes(n: usize) -> Vec<f64> {
        super::super::testkit::genomes(n, 12345)
    }

    #[test]
    fn lanes_equal_single_kernels() {
        let g = genomes(11);
        let refs: Vec<f64> = (0..300).map(|k| 1.0 + ((k / 50) as f64) * 0.3).collect();
        let plant = Plant {
            d1: -2.0,
            d2: 1.0,
            n1: 0.01,
            n2: 0.01,
        };
        let ep = Episodes {
            refs: &refs,
            n_episodes: 2,
            n_steps: 150,
            noise_std: 0.02,
            seed: 3,
        };
        let pop = paper_snn();
        let got = evaluate_population(&pop, &g, plant, &ep, false).unwrap();
        let par = evaluate_population(&pop, &g, plant, &ep, true).unwrap();
        assert_eq!(got, par);
        for (i, gi) in g.chunks(80).enumerate() {
            let p = SnnParams {
                edges: &EDGES,
                w_in: &gi[..50],
                theta: &gi[50..55],
                tau_v: &gi[55..60],
                alpha_v: &gi[60..65],
                tau_t: &gi[65..70],
                alpha_t: &gi[70..75],
                w_out: &gi[75..80],
                u_max: 3.3,
            };
            let mut k = Kernel::snn_f64(&p).unwrap();
            let ctx_noise: Vec<f64> = (0..2)
                .flat_map(|e| {
                    let mut o = vec![0.0; 150];
                    episode_noise(3, e, 0.02, &mut o);
                    o
                })
                .collect();
            let ctx = Ctx {
                refs: &refs,
                noise: &ctx_noise,
                t: 150,
                r: 2,
                plant,
            };
            let mut out = [0.0; 2];
            let kc = std::cell::RefCell::new(&mut k);
            scalar_episodes(
                &ctx,
                &mut out,
                |e| kc.borrow_mut().step_unchecked(e),
                || kc.borrow_mut().reset(),
            );
            for e in 0..2 {
                assert!(
                    (out[e] - got[i * 2 + e]).abs() < 1e-12,
                    "{i} {e}: {} {}",
                    out[e],
                    got[i * 2 + e]
                );
            }
        }
    }

    #[test]
    fn bad_genome_names_its_index() {
        let mut g = genomes(3);
        g[80 + 50] = -1.0; // theta of genome 1
        let refs = [1.0; 10];
        let ep = Episodes {
            refs: &refs,
            n_episodes: 1,
            n_steps: 10,
            noise_std: 0.0,
            seed: 0,
        };
        let plant = Plant {
            d1: -2.0,
            d2: 1.0,
            n1: 0.01,
            n2: 0.01,
        };
        let err = evaluate_population(&paper_snn(), &g, plant, &ep, false).unwrap_err();
        assert!(err.to_string().starts_with("genome 1: theta[0]"), "{err}");
        let err = evaluate_population(&paper_snn(), &g[..79], plant, &ep, false).unwrap_err();
        assert!(err.to_string().contains("expected (N, 80)"), "{err}");
    }

    #[test]
    fn a_diverging_episode_scores_infinity_beside_finite_ones() {
        // An unstable plant (pole at 1.5): every individual's altitude grows without bound.
        let g = genomes(3);
        let refs = [1.0; 3000];
        let ep = Episodes {
            refs: &refs,
            n_episodes: 1,
            n_steps: 3000,
            noise_std: 0.0,
            seed: 0,
        };
        let unstable = Plant {
            d1: -1.5,
            d2: 0.0,
            n1: 1.0,
            n2: 0.0,
        };
        let got = evaluate_population(&paper_snn(), &g, unstable, &ep, true).unwrap();
        assert!(got.iter().all(|v| *v == f64::INFINITY), "{got:?}");
        let stable = Plant {
            d1: -0.5,
            d2: 0.0,
            n1: 0.1,
            n2: 0.0,
        };
        let got = evaluate_population(&paper_snn(), &g, stable, &ep, true).unwrap();
        assert!(got.iter().all(|v| v.is_finite()), "{got:?}");
    }
}
