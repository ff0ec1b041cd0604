//! Lane groups: the float types a group computes in, and the dispatch to the widest
//! instruction set the CPU has.
//!
//! A group is `L` individuals side by side, every quantity a `[T; L]` (structure of arrays,
//! the lane count fixed at compile time), every per-individual decision a select on a lane
//! mask instead of a branch. Written as plain loops over `0..L`, the bodies vectorize when
//! compiled inside [`dispatch`]'s AVX-512 or AVX2 builds (the same operations, wider
//! registers); a lane's result never depends on its neighbours or on the build.
//!
//! Two paths are written in explicit intrinsics instead: SPEC's plain episode of a float64
//! SNN group (`super::snn512`) and of a float64 1-3-2-1 ANN group (`super::ann512`) on
//! AVX-512F (issue 19), because LLVM kept these loops' accumulators and state in memory
//! between neurons and steps; the same operations, the same bits, and these portable loops
//! remain the fallback (AVX2, generic, other shapes) and their reference.

use core::ops::{Add, Div, Mul, Neg, Sub};

/// Lanes of a float64 group: one AVX-512 register, two AVX2 registers.
pub const LANES: usize = 8;
/// Lanes of a float64 group of SPEC's episode: several registers per quantity, so that the
/// step's long dependency chain (encoder, neurons, readout, tanh, plant: one step needs the
/// last) of one register's lanes overlaps the others' (issue 19).
pub const WIDE: usize = 32;
/// Lanes of a float32 group of SPEC's episode: 16 per AVX-512 register (8 per AVX2 one), and
/// as many registers per quantity as [`WIDE`] has.
pub const WIDE_F32: usize = 64;

/// The float a controller's lanes compute in (f64: the reference's arithmetic; f32: the
/// search mode). Conversions from f64 round to nearest.
pub trait Lane:
    Copy
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Send
    + Sync
    + 'static
{
    const ZERO: Self;
    const ONE: Self;
    const HALF: Self;
    /// Whether the SNN step counts the encoder's column index once per step before picking
    /// (f32: cheaper than narrowing a float64 compare's mask for every pick).
    const INDEX_FIRST: bool;
    fn of(x: f64) -> Self;
    fn wide(self) -> f64;
    /// `if c { a } else { b }` as bit operations on a lane mask: unlike [`sel`], it cannot
    /// become a branch or a select of addresses (which LLVM makes of a select between two
    /// loads, and which does not vectorize).
    fn pick(c: bool, a: Self, b: Self) -> Self;
    /// f64: `self`. f32: zero below 2^-100 in magnitude, so that a decaying trace never
    /// reaches the subnormals (each of their operations costs about a hundred cycles on x86;
    /// float32 decays get there in a few hundred steps).
    fn flush(self) -> Self;
    /// A vectorizable tanh (`crate::vmath`'s: with FMA for f64; the ANN lanes').
    fn tanh(self) -> Self;
    /// The SNN readout's tanh: for f64 `crate::tanh` (no FMA: the bits of the evaluator
    /// before issue 19, which the paper preset's stored digests hold), for f32
    /// `crate::vmath::tanh_f32`.
    fn snn_tanh(self) -> Self;
}

impl Lane for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const HALF: Self = 0.5;
    const INDEX_FIRST: bool = false;
    #[inline(always)]
    fn of(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn wide(self) -> f64 {
        self
    }
    #[inline(always)]
    fn pick(c: bool, a: Self, b: Self) -> Self {
        let m = (c as u64).wrapping_neg();
        f64::from_bits((a.to_bits() & m) | (b.to_bits() & !m))
    }
    #[inline(always)]
    fn flush(self) -> Self {
        self
    }
    #[inline(always)]
    fn tanh(self) -> Self {
        crate::vmath::tanh(self)
    }
    #[inline(always)]
    fn snn_tanh(self) -> Self {
        crate::tanh::tanh(self)
    }
}

impl Lane for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const HALF: Self = 0.5;
    const INDEX_FIRST: bool = true;
    #[inline(always)]
    fn of(x: f64) -> Self {
        x as f32
    }
    #[inline(always)]
    fn wide(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn pick(c: bool, a: Self, b: Self) -> Self {
        let m = (c as u32).wrapping_neg();
        f32::from_bits((a.to_bits() & m) | (b.to_bits() & !m))
    }
    #[inline(always)]
    fn flush(self) -> Self {
        const TINY: f32 = 7.888_609e-31; // 2^-100
        Self::pick(self.abs() < TINY, 0.0, self)
    }
    #[inline(always)]
    fn tanh(self) -> Self {
        crate::vmath::tanh_f32(self)
    }
    #[inline(always)]
    fn snn_tanh(self) -> Self {
        crate::vmath::tanh_f32(self)
    }
}

/// `if c { a } else { b }` on a lane: a select, not a branch, once vectorized.
#[inline(always)]
pub fn sel<T: Copy>(c: bool, a: T, b: T) -> T {
    if c {
        a
    } else {
        b
    }
}

/// `np.clip(y, -m, m)` (NaN passes through, as in numpy).
#[inline(always)]
pub fn clip<T: Lane>(y: T, m: T) -> T {
    let lo = -m;
    if y < lo {
        lo
    } else if y > m {
        m
    } else {
        y
    }
}

/// Whether any lane of `m` is set.
#[inline(always)]
pub fn any<const L: usize>(m: &[bool; L]) -> bool {
    m.iter().fold(false, |a, &b| a | b)
}

/// Work compiled once per instruction set: `run` must be `#[inline(always)]` so that its
/// whole body (controller steps included) lands in the target-feature build that calls it.
pub trait Work {
    type Out;
    fn run(self) -> Self::Out;
}

/// `w.run()` in the AVX-512 build where the CPU has AVX-512F, else the AVX2 + FMA build, else
/// the portable one.
#[inline]
pub fn dispatch<W: Work>(w: W) -> W::Out {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked above), the only requirement of this build.
            return unsafe { run_avx512(w) };
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA (checked above).
            return unsafe { run_avx2(w) };
        }
    }
    w.run()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn run_avx512<W: Work>(w: W) -> W::Out {
    w.run()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn run_avx2<W: Work>(w: W) -> W::Out {
    w.run()
}

/// Which build [`dispatch`] runs here ("avx512", "avx2" or "generic").
pub fn isa() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            return "avx512";
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            return "avx2";
        }
    }
    "generic"
}
