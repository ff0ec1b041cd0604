//! SPEC.md's op counters (section 7; fixed point: "Op counters in fixed point").
//!
//! Every count of a step is linear in the number of hidden spikes `S` of that step:
//! `count = base + S * per_spike`. A kernel therefore only counts steps and spikes, and the
//! totals are `steps * base + spikes * per_spike`, exactly the sum of the per-step counts.

/// Names, in the order of `snnir.reference.COUNTERS`.
pub const NAMES: [&str; 13] = [
    "steps",
    "input_spikes",
    "synaptic_events",
    "neuron_updates",
    "spikes",
    "float_add",
    "float_mul",
    "int_add",
    "int_mul",
    "int_shift",
    "compare",
    "transcendental",
    "mem_reads",
];

/// One value per counter, indexed like `NAMES`.
pub type Counts = [u64; 13];

const STEPS: usize = 0;
const INPUT_SPIKES: usize = 1;
const SYN: usize = 2;
const NEURONS: usize = 3;
const SPIKES: usize = 4;
const FADD: usize = 5;
const FMUL: usize = 6;
const IADD: usize = 7;
const IMUL: usize = 8;
const ISHIFT: usize = 9;
const CMP: usize = 10;
const TRANS: usize = 11;
const MEM: usize = 12;

/// Per-step counts as `base + S * per_spike`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CountModel {
    pub base: Counts,
    pub per_spike: Counts,
}

impl CountModel {
    /// Counts of one step with `spikes` hidden spikes.
    pub fn step(&self, spikes: u64) -> Counts {
        let mut out = self.base;
        for (o, p) in out.iter_mut().zip(self.per_spike.iter()) {
            *o += spikes * p;
        }
        out
    }

    /// Sum of the counts of `steps` steps with `spikes` hidden spikes in all.
    pub fn total(&self, steps: u64, spikes: u64) -> Counts {
        let mut out = [0; 13];
        for (k, o) in out.iter_mut().enumerate() {
            *o = steps * self.base[k] + spikes * self.per_spike[k];
        }
        out
    }

    /// The float SNN (SPEC section 7) with `e` encoder edges and `h` hidden neurons.
    pub fn snn_float(e: u64, h: u64) -> Self {
        let mut base = [0; 13];
        let mut per_spike = [0; 13];
        base[STEPS] = 1;
        base[INPUT_SPIKES] = 1;
        base[SYN] = h;
        per_spike[SYN] = 1;
        base[NEURONS] = 2 * h;
        per_spike[SPIKES] = 1;
        base[FADD] = h + (h - 1);
        per_spike[FADD] = 1;
        base[FMUL] = 3 * h + 1;
        base[CMP] = e + h;
        base[TRANS] = 1;
        base[MEM] = e + h + 3 * h + 2 * h + h + 1;
        per_spike[MEM] = 1;
        CountModel { base, per_spike }
    }

    /// The fixed-point SNN (SPEC "Op counters in fixed point").
    pub fn snn_fixed(e: u64, h: u64) -> Self {
        let mut base = [0; 13];
        let mut per_spike = [0; 13];
        base[STEPS] = 1;
        base[INPUT_SPIKES] = 1;
        base[SYN] = h;
        per_spike[SYN] = 1;
        base[NEURONS] = 2 * h;
        per_spike[SPIKES] = 1;
        // 2H compartments x (u decay, v decay) + H readout products.
        base[IMUL] = 2 * 2 * h + h;
        // 2H compartments x (u + input, v + u, v + bias) + (H - 1) readout sum + 1 rounding.
        base[IADD] = 3 * 2 * h + (h - 1) + 1;
        // 2H compartments x 2 decay shifts; 2 per synaptic event (weight_exp, << 6); readout >> k.
        base[ISHIFT] = 2 * 2 * h + 2 * h + 1;
        per_spike[ISHIFT] = 2;
        // encoder bank; 2H compartments x (2 wrap, 2 clip, 1 threshold); 2 for the index clamp.
        base[CMP] = e + 5 * 2 * h + 2;
        base[FMUL] = 1;
        // encoder edges; one weight per synaptic event; 2H x (u, v, du, dv, vth); w_out;
        // one LUT entry and u_scale.
        base[MEM] = e + h + 5 * 2 * h + h + 2;
        per_spike[MEM] = 1;
        CountModel { base, per_spike }
    }

    /// An ANN with layers `(m_l, n_l)`; all but the last use tanh (SPEC section 7).
    pub fn ann(layers: &[(usize, usize)]) -> Self {
        let macs: u64 = layers.iter().map(|&(m, n)| (m * n) as u64).sum();
        let units: u64 = layers.iter().map(|&(m, _)| m as u64).sum();
        let tanh_units: u64 = layers[..layers.len() - 1]
            .iter()
            .map(|&(m, _)| m as u64)
            .sum();
        let mut base = [0; 13];
        base[STEPS] = 1;
        base[SYN] = macs;
        base[NEURONS] = units;
        base[FADD] = macs;
        base[FMUL] = macs;
        base[CMP] = 2;
        base[TRANS] = tanh_units;
        base[MEM] = macs + units;
        CountModel {
            base,
            per_spike: [0; 13],
        }
    }

    /// The PID (SPEC section 7).
    pub fn pid() -> Self {
        let mut base = [0; 13];
        base[STEPS] = 1;
        base[FADD] = 5;
        base[FMUL] = 3;
        base[CMP] = 2;
        base[MEM] = 6;
        CountModel {
            base,
            per_spike: [0; 13],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_snn_counts_match_spec_text() {
        // SPEC: 9 + S additions, 16 multiplications, 14 comparisons, 1 tanh, 45 + S reads.
        let m = CountModel::snn_float(9, 5);
        for s in 0..=5 {
            let c = m.step(s);
            assert_eq!(c[FADD], 9 + s);
            assert_eq!(c[FMUL], 16);
            assert_eq!(c[CMP], 14);
            assert_eq!(c[TRANS], 1);
            assert_eq!(c[MEM], 45 + s);
        }
    }

    #[test]
    fn paper_ann_counts_match_spec_text() {
        let c = CountModel::ann(&[(3, 1), (2, 3), (1, 2)]).step(0);
        assert_eq!(
            (c[FADD], c[FMUL], c[CMP], c[TRANS], c[MEM]),
            (11, 11, 2, 5, 17)
        );
    }

    #[test]
    fn totals_are_sums_of_steps() {
        let m = CountModel::snn_fixed(9, 5);
        let mut sum = [0u64; 13];
        for s in [0u64, 3, 5, 1] {
            for (a, b) in sum.iter_mut().zip(m.step(s)) {
                *a += b;
            }
        }
        assert_eq!(sum, m.total(4, 9));
    }
}
