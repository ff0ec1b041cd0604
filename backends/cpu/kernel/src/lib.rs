//! Event-driven kernels for neuroblimp networks.
//!
//! Pure Rust: no Python here, so the crate also builds natively on a Raspberry Pi.
//! The step semantics are those of `snnir/SPEC.md`.

/// Version of the IR format this kernel implements.
pub const IR_VERSION: u32 = 1;

/// Node type tags this kernel understands; tests check them against `snnir`'s registry.
pub const NODE_TYPES: &[&str] = &[];

#[cfg(test)]
mod tests {
    #[test]
    fn ir_version_is_one() {
        assert_eq!(super::IR_VERSION, 1);
    }
}
