//! Event-driven kernels for neuroblimp networks.
//!
//! Pure Rust: no Python here, so the crate also builds natively on a Raspberry Pi.
//! The step semantics are those of `snnir/SPEC.md`; fixed point follows its "Fixed point"
//! section (Lava 0.10's bit-accurate LIF and Dense). `kernel` holds one module per IR
//! primitive, `episode` the batched closed-loop evaluator, `genome` the genome layouts it
//! reads, `noise` SPEC's generator.

// Index loops mirror SPEC's left-to-right sums and keep the lane loops vectorizable.
#![allow(clippy::needless_range_loop)]

pub mod counters;
pub mod episode;
pub mod error;
pub mod genome;
pub mod kernel;
pub mod noise;
pub mod real;
pub mod tanh;
pub mod vmath;

pub use counters::{CountModel, Counts, NAMES as COUNTER_NAMES};
pub use error::{KernelError, Result};
pub use kernel::{FixedSnnParams, Kernel, SnnParams, StateValue};

use kernel::{dense, encoder, lif, pid, readout, trace};

/// Version of the IR format this kernel implements.
pub const IR_VERSION: u32 = 1;

/// Node type tags this kernel understands; tests check them against `snnir`'s registry.
pub const NODE_TYPES: &[&str] = &[
    encoder::PositionEncoder::TYPE,
    lif::Lif::<f64>::TYPE,
    trace::Trace::<f64>::TYPE,
    readout::TanhReadout::<f64>::TYPE,
    dense::DenseTanh::<f64>::TYPE,
    dense::LinearClamp::<f64>::TYPE,
    pid::Pid::<f64>::TYPE,
];

#[cfg(test)]
mod tests {
    #[test]
    fn ir_version_is_one() {
        assert_eq!(super::IR_VERSION, 1);
    }

    #[test]
    fn fixed_and_float_tags_agree() {
        assert_eq!(super::lif::LifFixed::TYPE, super::lif::Lif::<f32>::TYPE);
        assert_eq!(
            super::trace::TraceFixed::TYPE,
            super::trace::Trace::<f32>::TYPE
        );
        assert_eq!(super::readout::TanhReadoutFixed::TYPE, "TanhReadout");
    }
}
