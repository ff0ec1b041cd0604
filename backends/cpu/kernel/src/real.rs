//! The float types a kernel runs in: `f64` (the reference's precision) and `f32`.

use core::ops::{Add, Mul, Sub};

/// A float the kernels compute in. Conversions from `f64` round to nearest.
pub trait Real:
    Copy + PartialOrd + Add<Output = Self> + Mul<Output = Self> + Sub<Output = Self> + Send + Sync
{
    const ZERO: Self;
    /// Name used in backend names and messages ("f64", "f32").
    const NAME: &'static str;
    fn from_f64(x: f64) -> Self;
    fn to_f64(self) -> f64;
    fn tanh(self) -> Self;
    fn div(self, other: Self) -> Self;
}

impl Real for f64 {
    const ZERO: Self = 0.0;
    const NAME: &'static str = "f64";
    #[inline(always)]
    fn from_f64(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn tanh(self) -> Self {
        f64::tanh(self)
    }
    #[inline(always)]
    fn div(self, other: Self) -> Self {
        self / other
    }
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    const NAME: &'static str = "f32";
    #[inline(always)]
    fn from_f64(x: f64) -> Self {
        x as f32
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn tanh(self) -> Self {
        f32::tanh(self)
    }
    #[inline(always)]
    fn div(self, other: Self) -> Self {
        self / other
    }
}
