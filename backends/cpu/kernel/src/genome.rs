//! Where each parameter sits in a genome, as `snnir.genome.Layout` says.
//!
//! The layout is defined once, in Python (`snnir/genome.py`, SPEC section 8); the evaluator
//! receives each field's offset and size (`Layout.native()`) and checks them against the
//! network's shape instead of deriving a layout of its own.

use crate::error::{invalid, Result};

/// A run of genes: `offset .. offset + len`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Span {
    pub offset: usize,
    pub len: usize,
}

impl Span {
    /// The genes of this span in `genome` (one genome's row).
    #[inline]
    pub fn of<'g>(&self, genome: &'g [f64]) -> &'g [f64] {
        &genome[self.offset..self.offset + self.len]
    }
}

/// The SNN's fields (SPEC section 8): `w_in` (H x N row-major), then one value per hidden
/// neuron for each of the others.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SnnGenes {
    pub w_in: Span,
    pub theta: Span,
    pub tau_v: Span,
    pub alpha_v: Span,
    pub tau_t: Span,
    pub alpha_t: Span,
    pub w_out: Span,
}

/// What the genomes of a population encode.
#[derive(Debug, Clone, PartialEq)]
pub enum Genes<'a> {
    /// Encoder `edges` (N - 1 of them), `h` hidden neurons.
    Snn {
        edges: &'a [f64],
        h: usize,
        genes: SnnGenes,
    },
    /// `widths` = 1, hidden widths..., 1; `layers[l]` = (W, b) of layer l (W is m x n).
    Ann {
        widths: Vec<usize>,
        layers: Vec<(Span, Span)>,
    },
    /// The PID's step `dt` and where Kp, Ki, Kd sit.
    Pid {
        dt: f64,
        kp: usize,
        ki: usize,
        kd: usize,
    },
}

/// A genome layout: its size, its fields, and the output scale of its networks.
#[derive(Debug, Clone, PartialEq)]
pub struct GenomeLayout<'a> {
    pub size: usize,
    pub genes: Genes<'a>,
    pub u_max: f64,
}

/// Fields laid end to end in the order given: `[("Kp", 1), ("Ki", 1)]` -> offsets 0, 1
/// (for Rust callers that build a layout by hand: examples and tests).
pub fn contiguous<'n>(fields: &[(&'n str, usize)]) -> Vec<(&'n str, Span)> {
    let mut offset = 0;
    fields
        .iter()
        .map(|&(name, len)| {
            let s = Span { offset, len };
            offset += len;
            (name, s)
        })
        .collect()
}

/// The paper's encoder edges: 10 position-coded input columns over [-0.4, 0.4].
pub const PAPER_EDGES: [f64; 9] = [-0.4, -0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3, 0.4];

/// The paper's SNN (10-5-1), as `snnir.genome.layout("snn").native()` gives it: the network
/// of the examples and the tests.
pub fn paper_snn() -> GenomeLayout<'static> {
    let f = snn_fields(PAPER_EDGES.len() + 1, 5);
    GenomeLayout::new("snn", 80, &f, &PAPER_EDGES, &[5], 3.3, 0.2).expect("the paper's SNN")
}

/// The fields of an SNN genome with `n` input columns and `h` hidden neurons, laid end to
/// end in `snnir.genome`'s order (`h n + 6 h` genes).
pub fn snn_fields(n: usize, h: usize) -> Vec<(&'static str, Span)> {
    contiguous(&[
        ("w_in", h * n),
        ("theta", h),
        ("tau_v", h),
        ("alpha_v", h),
        ("tau_t", h),
        ("alpha_t", h),
        ("w_out", h),
    ])
}

/// `n` genomes of [`paper_snn`] drawn uniformly in the SPEC domains from `seed` (the
/// examples' and the tests' populations): weights on [-5, 5), thresholds on [0.001, 1.001),
/// `tau_v` and `tau_t` on [0, 1), `alpha_v` and `alpha_t` on [0, 2).
pub fn paper_snn_genomes(n: usize, seed: u64) -> Vec<f64> {
    let mut s = seed;
    let mut out = Vec::with_capacity(n * 80);
    for _ in 0..n {
        for k in 0..80 {
            s = crate::noise::mix64(s);
            let u = (s >> 11) as f64 / 9_007_199_254_740_992.0;
            out.push(match k {
                50..=54 => 0.001 + u,
                55..=59 | 65..=69 => u,
                60..=64 | 70..=74 => 2.0 * u,
                _ => u * 10.0 - 5.0,
            });
        }
    }
    out
}

/// The paper's ANN (1-3-2-1: W1, b1, W2, b2, W3, b3), as `snnir.genome.layout("ann").native()`
/// gives it.
pub fn paper_ann() -> GenomeLayout<'static> {
    let f = contiguous(&[
        ("W1", 3),
        ("b1", 3),
        ("W2", 6),
        ("b2", 2),
        ("W3", 2),
        ("b3", 1),
    ]);
    GenomeLayout::new("ann", 17, &f, &[], &[3, 2], 3.3, 0.2).expect("the paper's ANN")
}

impl<'a> GenomeLayout<'a> {
    /// A layout from `snnir.genome.Layout.native()`'s parts; every span is checked against
    /// `size` and against the shape `edges` and `hidden` imply.
    pub fn new(
        kind: &str,
        size: usize,
        fields: &[(&str, Span)],
        edges: &'a [f64],
        hidden: &[usize],
        u_max: f64,
        dt: f64,
    ) -> Result<Self> {
        let get = |name: &str, len: usize| -> Result<Span> {
            let Some(&(_, s)) = fields.iter().find(|(n, _)| *n == name) else {
                return invalid(format!("layout: no field {name:?} in the {kind} layout"));
            };
            if s.len != len {
                return invalid(format!(
                    "layout: field {name} has {} genes, expected {len}",
                    s.len
                ));
            }
            if s.offset + s.len > size {
                return invalid(format!(
                    "layout: field {name} ends at {} beyond the genome size {size}",
                    s.offset + s.len
                ));
            }
            Ok(s)
        };
        let genes = match kind {
            "snn" => {
                let [h] = hidden else {
                    return invalid("layout: an SNN has one hidden size [H]");
                };
                let (h, n) = (*h, edges.len() + 1);
                if h == 0 {
                    return invalid("layout: an SNN needs H >= 1");
                }
                Genes::Snn {
                    edges,
                    h,
                    genes: SnnGenes {
                        w_in: get("w_in", h * n)?,
                        theta: get("theta", h)?,
                        tau_v: get("tau_v", h)?,
                        alpha_v: get("alpha_v", h)?,
                        tau_t: get("tau_t", h)?,
                        alpha_t: get("alpha_t", h)?,
                        w_out: get("w_out", h)?,
                    },
                }
            }
            "ann" => {
                if hidden.is_empty() || hidden.contains(&0) {
                    return invalid("layout: an ANN needs hidden widths >= 1");
                }
                let mut widths = vec![1];
                widths.extend_from_slice(hidden);
                widths.push(1);
                let layers = widths
                    .windows(2)
                    .enumerate()
                    .map(|(l, w)| {
                        Ok((
                            get(&format!("W{}", l + 1), w[0] * w[1])?,
                            get(&format!("b{}", l + 1), w[1])?,
                        ))
                    })
                    .collect::<Result<_>>()?;
                Genes::Ann { widths, layers }
            }
            "pid" => Genes::Pid {
                dt,
                kp: get("Kp", 1)?.offset,
                ki: get("Ki", 1)?.offset,
                kd: get("Kd", 1)?.offset,
            },
            _ => return invalid(format!("unknown kind {kind:?} (expected snn, ann or pid)")),
        };
        let used: usize = fields.iter().map(|(_, s)| s.len).sum();
        if used != size {
            return invalid(format!(
                "layout: the fields hold {used} genes, the genome {size}"
            ));
        }
        Ok(GenomeLayout { size, genes, u_max })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pid_offsets_and_checks() {
        let f = contiguous(&[("Kp", 1), ("Ki", 1), ("Kd", 1)]);
        let l = GenomeLayout::new("pid", 3, &f, &[], &[], 3.3, 0.2).unwrap();
        assert_eq!(
            l.genes,
            Genes::Pid {
                dt: 0.2,
                kp: 0,
                ki: 1,
                kd: 2
            }
        );
        let err = GenomeLayout::new("pid", 4, &f, &[], &[], 3.3, 0.2).unwrap_err();
        assert!(err.to_string().contains("fields hold 3 genes"), "{err}");
        let short = contiguous(&[("Kp", 1), ("Ki", 1)]);
        let err = GenomeLayout::new("pid", 2, &short, &[], &[], 3.3, 0.2).unwrap_err();
        assert!(err.to_string().contains("no field \"Kd\""), "{err}");
    }

    #[test]
    fn snn_field_sizes_follow_the_shape() {
        let edges = [0.0, 1.0];
        let f = contiguous(&[
            ("w_in", 6),
            ("theta", 2),
            ("tau_v", 2),
            ("alpha_v", 2),
            ("tau_t", 2),
            ("alpha_t", 2),
            ("w_out", 2),
        ]);
        assert!(GenomeLayout::new("snn", 18, &f, &edges, &[2], 3.3, 0.2).is_ok());
        let err = GenomeLayout::new("snn", 18, &f, &edges, &[3], 3.3, 0.2).unwrap_err();
        assert!(
            err.to_string().contains("w_in has 6 genes, expected 9"),
            "{err}"
        );
    }
}
