//! `PositionEncoder`: position coding of the error (SPEC section 1).
//!
//! `j = #{ i : b_i <= e }`: exactly one input neuron spikes per step. The comparison is in
//! float64 in every mode (the error arrives as float64; fixed mode keeps float64 edges).

use crate::error::{check_len, invalid, Result};

#[derive(Debug, Clone)]
pub struct PositionEncoder {
    edges: Vec<f64>,
}

impl PositionEncoder {
    pub const TYPE: &'static str = "PositionEncoder";

    pub fn new(edges: &[f64]) -> Result<Self> {
        if edges.is_empty() {
            return invalid("edges: needs at least one edge (two input neurons)");
        }
        check_len("edges", edges, edges.len())?;
        if let Some(i) = (1..edges.len()).find(|&i| edges[i] <= edges[i - 1]) {
            return invalid(format!(
                "edges[{i}]: edges must be strictly increasing, got {} then {}",
                edges[i - 1],
                edges[i]
            ));
        }
        Ok(PositionEncoder {
            edges: edges.to_vec(),
        })
    }

    /// Number of edges (E = N - 1).
    pub fn n_edges(&self) -> usize {
        self.edges.len()
    }

    /// Number of input neurons N.
    pub fn n_out(&self) -> usize {
        self.edges.len() + 1
    }

    pub fn edges(&self) -> &[f64] {
        &self.edges
    }

    /// The input neuron that spikes for error `e` (finite): the number of edges `<= e`.
    #[inline(always)]
    pub fn index(&self, e: f64) -> usize {
        self.edges.partition_point(|&b| b <= e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_are_closed_on_the_left() {
        let enc = PositionEncoder::new(&[-0.4, -0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3, 0.4]).unwrap();
        assert_eq!(enc.index(-1.0), 0);
        assert_eq!(enc.index(-0.4), 1);
        assert_eq!(enc.index(-0.35), 1);
        assert_eq!(enc.index(0.0), 5);
        assert_eq!(enc.index(0.39), 8);
        assert_eq!(enc.index(0.4), 9);
        assert_eq!(enc.index(7.0), 9);
    }

    #[test]
    fn rejects_unsorted_edges() {
        assert!(PositionEncoder::new(&[0.0, 0.0]).is_err());
        assert!(PositionEncoder::new(&[]).is_err());
        assert!(PositionEncoder::new(&[f64::NAN]).is_err());
    }
}
