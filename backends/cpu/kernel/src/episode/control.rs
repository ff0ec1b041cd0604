//! The controllers of a lane group: `L` SNNs, ANNs or PIDs stepped together (SPEC sections
//! 2-4), each lane doing exactly the reference's operations in the reference's order.
//!
//! Parameters are per lane (`[F; L]`), laid out in the order the step reads them; the state
//! lives apart from them (`Controller::State`) so one parameter set serves every episode. A
//! group built from fewer than `L` genomes repeats the last one in the missing lanes (their
//! results are dropped). Every genome is validated by the single-network kernel's constructor,
//! so an invalid genome gets the same message, with its index.
//!
//! `Controller::plain_episode` lets a controller run SPEC's plain episode in a specialised
//! build: the float64 SNN of the paper's width does on AVX-512F (`super::snn512`: 1.34x one
//! thread, 1.15x both cores, bit for bit this module's step; issue 19), and so does the
//! float64 ANN of the paper's shape 1-3-2-1 (`super::ann512`); every other group the portable
//! loop of `spec.rs` on the step below.

use super::lanes::{clip, sel, Lane};
use super::Plant;
use crate::error::{KernelError, Result};
use crate::genome::{Genes, SnnGenes, Span};
use crate::kernel::pid::Pid;
use crate::kernel::{Ann, Snn, SnnParams};

/// `L` controllers stepped together.
pub trait Controller<const L: usize>: Sync {
    type State: Clone + Send;
    /// Genomes in this group (the other lanes repeat the last one).
    fn used(&self) -> usize;
    /// The state after `reset()`.
    fn state(&self) -> Self::State;
    /// Reset the lanes of `m`.
    fn reset(&self, s: &mut Self::State, m: &[bool; L]);
    /// Put back `old` in the lanes of `m` (lanes that did not step).
    fn keep(&self, s: &mut Self::State, old: &Self::State, m: &[bool; L]);
    /// One step on the errors `e` (float64; an f32 group rounds them after the encoder).
    ///
    /// No spike counts: the episodes return scores only (SPEC section 7's counters are the
    /// single-network kernel's), and counting cost a tenth of the SNN step (issue 19).
    fn step(&self, s: &mut Self::State, e: &[f64; L]) -> [f64; L];
    /// SPEC's plain episode (no delay, no dropout) by a specialised build, where one exists
    /// for this controller on this CPU: (RMSAE, TV) per lane, bit for bit those of the
    /// portable loop (`spec::plain`); `None` runs the portable loop.
    #[inline(always)]
    fn plain_episode(
        &self,
        _refs: &[f64],
        _noise: &[f64],
        _plant: Plant,
    ) -> Option<([f64; L], [f64; L])> {
        None
    }
}

pub(crate) fn at_genome(i: usize, e: KernelError) -> KernelError {
    KernelError::Invalid(format!("genome {i}: {e}"))
}

/// Genome `l` of a chunk of up to `L` genomes of `p` genes (missing lanes: the last one).
fn lane(chunk: &[f64], p: usize, l: usize) -> &[f64] {
    let used = chunk.len() / p;
    let i = l.min(used - 1);
    &chunk[i * p..(i + 1) * p]
}

// ------------------------------------------------------------------------------------ SNN

/// Parameters of `L` SNNs (SPEC section 2): neuron i's N folded weight columns `alpha_v *
/// W[i, j]` (one product, as SPEC allows) at `cols[i * N..]`, its other parameters in
/// `neurons[i]` (fixed-size fields: no bounds checks in the step, which keep LLVM from
/// vectorizing it).
pub struct SnnLanes<F: Lane, const L: usize> {
    pub(super) edges: Vec<f64>,
    pub(super) h: usize,
    pub(super) n: usize,
    pub(super) cols: Vec<[F; L]>,
    pub(super) neurons: Vec<NeuronLanes<F, L>>,
    pub(super) u_max: F,
    used: usize,
}

#[derive(Clone, Copy)]
pub(super) struct NeuronLanes<F: Lane, const L: usize> {
    pub(super) tau_v: [F; L],
    pub(super) theta: [F; L],
    pub(super) tau_t: [F; L],
    pub(super) alpha_t: [F; L],
    pub(super) w_out: [F; L],
}

pub struct SnnState<F: Lane, const L: usize> {
    v: Vec<[F; L]>,
    x: Vec<[F; L]>,
}

impl<F: Lane, const L: usize> Clone for SnnState<F, L> {
    fn clone(&self) -> Self {
        SnnState {
            v: self.v.clone(),
            x: self.x.clone(),
        }
    }

    /// Without allocating (the flight model saves the state of masked steps every tick).
    fn clone_from(&mut self, src: &Self) {
        self.v.clone_from(&src.v);
        self.x.clone_from(&src.x);
    }
}

impl<F: Lane, const L: usize> SnnLanes<F, L> {
    /// `chunk`: up to `L` genomes of `p` genes; `first`: the index of its first genome.
    pub fn new(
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
        let z = [F::ZERO; L];
        let zero = NeuronLanes {
            tau_v: z,
            theta: z,
            tau_t: z,
            alpha_t: z,
            w_out: z,
        };
        let mut s = SnnLanes {
            edges: edges.to_vec(),
            h,
            n,
            cols: vec![z; h * n],
            neurons: vec![zero; h],
            u_max: F::of(u_max),
            used,
        };
        for l in 0..L {
            let g = lane(chunk, p, l);
            let params = SnnParams {
                edges,
                w_in: genes.w_in.of(g),
                theta: genes.theta.of(g),
                tau_v: genes.tau_v.of(g),
                alpha_v: genes.alpha_v.of(g),
                tau_t: genes.tau_t.of(g),
                alpha_t: genes.alpha_t.of(g),
                w_out: genes.w_out.of(g),
                u_max,
            };
            Snn::<f64>::new(&params).map_err(|e| at_genome(first + l.min(used - 1), e))?;
            for i in 0..h {
                for j in 0..n {
                    s.cols[i * n + j][l] = F::of(params.alpha_v[i] * params.w_in[i * n + j]);
                }
                let nr = &mut s.neurons[i];
                nr.tau_v[l] = F::of(params.tau_v[i]);
                nr.theta[l] = F::of(params.theta[i]);
                nr.tau_t[l] = F::of(params.tau_t[i]);
                nr.alpha_t[l] = F::of(params.alpha_t[i]);
                nr.w_out[l] = F::of(params.w_out[i]);
            }
        }
        Ok(s)
    }
}

impl<F: Lane, const L: usize> Controller<L> for SnnLanes<F, L> {
    type State = SnnState<F, L>;

    fn used(&self) -> usize {
        self.used
    }

    fn state(&self) -> Self::State {
        SnnState {
            v: vec![[F::ZERO; L]; self.h],
            x: vec![[F::ZERO; L]; self.h],
        }
    }

    #[inline(always)]
    fn reset(&self, s: &mut Self::State, m: &[bool; L]) {
        for (v, x) in s.v.iter_mut().zip(s.x.iter_mut()) {
            for l in 0..L {
                v[l] = sel(m[l], F::ZERO, v[l]);
                x[l] = sel(m[l], F::ZERO, x[l]);
            }
        }
    }

    #[inline(always)]
    fn keep(&self, s: &mut Self::State, old: &Self::State, m: &[bool; L]) {
        for i in 0..self.h {
            for l in 0..L {
                s.v[i][l] = sel(m[l], old.v[i][l], s.v[i][l]);
                s.x[i][l] = sel(m[l], old.x[i][l], s.x[i][l]);
            }
        }
    }

    #[inline(always)]
    fn step(&self, s: &mut Self::State, e: &[f64; L]) -> [f64; L] {
        // -0.0 + p = p for every p (+0.0 + -0.0 would not be): the readout's sum starts
        // from its first term, as in the reference.
        let mut acc = [F::of(-0.0); L];
        // f32 lanes: the column index j = #{m : b_m <= e} once per step (compared in float64,
        // counted in F: small integers, exact), then compares of j in F, as wide as the
        // picks (a float64 mask per pick would be packed to float32 every time).
        let mut j = [F::ZERO; L];
        if F::INDEX_FIRST {
            for &b in &self.edges {
                for l in 0..L {
                    j[l] = j[l] + F::pick(b <= e[l], F::ONE, F::ZERO);
                }
            }
        }
        let neurons = self.neurons.iter().zip(self.cols.chunks_exact(self.n));
        for ((nr, cols), (v, x)) in neurons.zip(s.v.iter_mut().zip(s.x.iter_mut())) {
            // Encoder and column in one pass (SPEC section 1): edges ascend, so the last edge
            // b_m <= e (compared in float64) selects column m + 1, which is column
            // #{m : b_m <= e}; a masked pick per edge, not a gather.
            let mut inp = cols[0];
            if F::INDEX_FIRST {
                let mut m = F::ZERO;
                for c in &cols[1..] {
                    m = m + F::ONE;
                    for l in 0..L {
                        inp[l] = F::pick(j[l] >= m, c[l], inp[l]);
                    }
                }
            } else {
                for (&b, c) in self.edges.iter().zip(&cols[1..]) {
                    for l in 0..L {
                        inp[l] = F::pick(b <= e[l], c[l], inp[l]);
                    }
                }
            }
            for l in 0..L {
                let vv = nr.tau_v[l] * v[l] + inp[l];
                let z = vv >= nr.theta[l];
                v[l] = F::pick(z, F::ZERO, vv.flush());
                // tau_t * X + alpha_t * z, with alpha_t * 0 = +0.0 as in the reference.
                x[l] = (nr.tau_t[l] * x[l] + F::pick(z, nr.alpha_t[l], F::ZERO)).flush();
                acc[l] = acc[l] + nr.w_out[l] * x[l];
            }
        }
        let mut u = [0.0; L];
        for l in 0..L {
            u[l] = (self.u_max * acc[l].snn_tanh()).wide();
        }
        u
    }

    #[inline(always)]
    fn plain_episode(
        &self,
        refs: &[f64],
        noise: &[f64],
        plant: Plant,
    ) -> Option<([f64; L], [f64; L])> {
        super::snn512::plain(self, refs, noise, plant)
    }
}

// ------------------------------------------------------------------------------------ PID

/// Parameters of `L` PIDs (SPEC section 4); `Ki * T` is folded (the same product each step).
pub struct PidLanes<F: Lane, const L: usize> {
    kp: [F; L],
    ki_t: [F; L],
    kd: [F; L],
    dt: F,
    u_max: F,
    used: usize,
}

#[derive(Clone)]
pub struct PidState<F: Lane, const L: usize> {
    integral: [F; L],
    e_prev: [F; L],
    started: [bool; L],
}

impl<F: Lane, const L: usize> PidLanes<F, L> {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        (kp, ki, kd): (usize, usize, usize),
        dt: f64,
        p: usize,
        chunk: &[f64],
        u_max: f64,
        first: usize,
    ) -> Result<Self> {
        let used = chunk.len() / p;
        let mut s = PidLanes {
            kp: [F::ZERO; L],
            ki_t: [F::ZERO; L],
            kd: [F::ZERO; L],
            dt: F::of(dt),
            u_max: F::of(u_max),
            used,
        };
        for l in 0..L {
            let g = lane(chunk, p, l);
            Pid::<f64>::new(g[kp], g[ki], g[kd], dt, u_max)
                .map_err(|e| at_genome(first + l.min(used - 1), e))?;
            s.kp[l] = F::of(g[kp]);
            s.ki_t[l] = F::of(g[ki]) * F::of(dt);
            s.kd[l] = F::of(g[kd]);
        }
        Ok(s)
    }
}

impl<F: Lane, const L: usize> Controller<L> for PidLanes<F, L> {
    type State = PidState<F, L>;

    fn used(&self) -> usize {
        self.used
    }

    fn state(&self) -> Self::State {
        PidState {
            integral: [F::ZERO; L],
            e_prev: [F::ZERO; L],
            started: [false; L],
        }
    }

    #[inline(always)]
    fn reset(&self, s: &mut Self::State, m: &[bool; L]) {
        for l in 0..L {
            s.integral[l] = sel(m[l], F::ZERO, s.integral[l]);
            s.started[l] &= !m[l];
        }
    }

    #[inline(always)]
    fn keep(&self, s: &mut Self::State, old: &Self::State, m: &[bool; L]) {
        for l in 0..L {
            s.integral[l] = sel(m[l], old.integral[l], s.integral[l]);
            s.e_prev[l] = sel(m[l], old.e_prev[l], s.e_prev[l]);
            s.started[l] = sel(m[l], old.started[l], s.started[l]);
        }
    }

    #[inline(always)]
    fn step(&self, s: &mut Self::State, e: &[f64; L]) -> [f64; L] {
        let mut u = [0.0; L];
        for l in 0..L {
            let e = F::of(e[l]);
            let e_prev = sel(s.started[l], s.e_prev[l], e);
            // ((Ki T) (e + e_prev)) / 2: halving is exact, so a product by 0.5.
            let i_new = s.integral[l] + self.ki_t[l] * (e + e_prev) * F::HALF;
            let u_star = self.kp[l] * e + self.kd[l] * (e - e_prev) / self.dt + i_new;
            let ul = clip(u_star, self.u_max);
            s.integral[l] = sel(ul == u_star, i_new, s.integral[l]);
            s.e_prev[l] = e;
            s.started[l] = true;
            u[l] = ul.wide();
        }
        u
    }
}

// ------------------------------------------------------------------------------------ ANN

/// `(sum_j W[i, j] x[j]) + b[i]` per lane, summed left to right (SPEC section 3).
#[inline(always)]
fn affine<F: Lane, const L: usize>(row: &[[F; L]], b: &[F; L], x: &[[F; L]]) -> [F; L] {
    let mut acc = [F::ZERO; L];
    for l in 0..L {
        acc[l] = row[0][l] * x[0][l];
    }
    for (w, x) in row[1..].iter().zip(&x[1..]) {
        for l in 0..L {
            acc[l] = acc[l] + w[l] * x[l];
        }
    }
    for l in 0..L {
        acc[l] = acc[l] + b[l];
    }
    acc
}

/// Parameters of `L` ANNs (SPEC section 3): per layer its W (row-major) then b.
pub struct AnnLanes<F: Lane, const L: usize> {
    /// (m, n, offset of W in `p`) per layer; b follows W.
    pub(super) layers: Vec<(usize, usize, usize)>,
    pub(super) p: Vec<[F; L]>,
    width: usize,
    pub(super) u_max: F,
    used: usize,
}

pub struct AnnState<F: Lane, const L: usize> {
    a: Vec<[F; L]>,
    b: Vec<[F; L]>,
}

impl<F: Lane, const L: usize> Clone for AnnState<F, L> {
    fn clone(&self) -> Self {
        AnnState {
            a: self.a.clone(),
            b: self.b.clone(),
        }
    }

    fn clone_from(&mut self, src: &Self) {
        self.a.clone_from(&src.a);
        self.b.clone_from(&src.b);
    }
}

impl<F: Lane, const L: usize> AnnLanes<F, L> {
    pub fn new(
        widths: &[usize],
        spans: &[(Span, Span)],
        p: usize,
        chunk: &[f64],
        u_max: f64,
        first: usize,
    ) -> Result<Self> {
        let used = chunk.len() / p;
        let mut layers = Vec::new();
        let mut off = 0;
        for w in widths.windows(2) {
            layers.push((w[1], w[0], off));
            off += w[1] * w[0] + w[1];
        }
        let mut s = AnnLanes {
            layers,
            p: vec![[F::ZERO; L]; off],
            width: widths.iter().copied().max().unwrap_or(1),
            u_max: F::of(u_max),
            used,
        };
        for l in 0..L {
            let g = lane(chunk, p, l);
            let net: Vec<_> = widths
                .windows(2)
                .zip(spans)
                .map(|(w, (wm, b))| (wm.of(g), w[1], w[0], b.of(g)))
                .collect();
            Ann::<f64>::new(&net, u_max).map_err(|e| at_genome(first + l.min(used - 1), e))?;
            let mut k = 0;
            for (w, _, _, b) in &net {
                for &v in w.iter().chain(b.iter()) {
                    s.p[k][l] = F::of(v);
                    k += 1;
                }
            }
        }
        Ok(s)
    }
}

impl<F: Lane, const L: usize> Controller<L> for AnnLanes<F, L> {
    type State = AnnState<F, L>;

    fn used(&self) -> usize {
        self.used
    }

    fn state(&self) -> Self::State {
        AnnState {
            a: vec![[F::ZERO; L]; self.width],
            b: vec![[F::ZERO; L]; self.width],
        }
    }

    fn reset(&self, _: &mut Self::State, _: &[bool; L]) {}

    fn keep(&self, _: &mut Self::State, _: &Self::State, _: &[bool; L]) {}

    #[inline(always)]
    fn step(&self, s: &mut Self::State, e: &[f64; L]) -> [f64; L] {
        let AnnState { a: x, b: y } = s;
        for l in 0..L {
            x[0][l] = F::of(e[l]);
        }
        // The hidden layers (DenseTanh), then the output (LinearClamp, one row): apart, so
        // that no branch sits in a lane loop (it kept the tanh from vectorizing).
        let (&(m_out, n_out, off_out), hidden) = self.layers.split_last().expect("a layer");
        for &(m, n, off) in hidden {
            let (w, b) = self.p[off..off + m * n + m].split_at(m * n);
            for ((row, b), y) in w.chunks_exact(n).zip(b).zip(y.iter_mut()) {
                let a = affine(row, b, x);
                for l in 0..L {
                    y[l] = a[l].tanh();
                }
            }
            std::mem::swap(x, y);
        }
        let (w, b) = self.p[off_out..off_out + m_out * n_out + m_out].split_at(n_out);
        let a = affine(w, &b[0], x);
        let mut u = [0.0; L];
        for l in 0..L {
            u[l] = clip(a[l], self.u_max).wide();
        }
        u
    }

    #[inline(always)]
    fn plain_episode(
        &self,
        refs: &[f64],
        noise: &[f64],
        plant: Plant,
    ) -> Option<([f64; L], [f64; L])> {
        super::ann512::plain(self, refs, noise, plant)
    }
}

/// The controllers of every group of a population, by kind.
pub enum Groups<F: Lane, const L: usize> {
    Snn(Vec<SnnLanes<F, L>>),
    Ann(Vec<AnnLanes<F, L>>),
    Pid(Vec<PidLanes<F, L>>),
}

impl<F: Lane, const L: usize> Groups<F, L> {
    /// Number of groups.
    pub fn len(&self) -> usize {
        match self {
            Groups::Snn(g) => g.len(),
            Groups::Ann(g) => g.len(),
            Groups::Pid(g) => g.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Groups of `L` genomes (`genomes` is (N, P) row-major, P = `p`).
    pub fn new(genes: &Genes, p: usize, genomes: &[f64], u_max: f64) -> Result<Self> {
        let chunks = genomes.chunks(p * L).enumerate();
        Ok(match genes {
            Genes::Snn { edges, h, genes } => Groups::Snn(
                chunks
                    .map(|(g, c)| SnnLanes::new(edges, *h, genes, p, c, u_max, g * L))
                    .collect::<Result<_>>()?,
            ),
            Genes::Ann { widths, layers } => Groups::Ann(
                chunks
                    .map(|(g, c)| AnnLanes::new(widths, layers, p, c, u_max, g * L))
                    .collect::<Result<_>>()?,
            ),
            Genes::Pid { dt, kp, ki, kd } => Groups::Pid(
                chunks
                    .map(|(g, c)| PidLanes::new((*kp, *ki, *kd), *dt, p, c, u_max, g * L))
                    .collect::<Result<_>>()?,
            ),
        })
    }
}
