//! The kernel's one error type: plain data, converted to Python exceptions by the bindings.

use std::fmt;

/// Bad input to a kernel or the evaluator. The message says what is wrong and where.
#[derive(Debug, Clone, PartialEq)]
pub enum KernelError {
    /// A parameter is invalid (shape, range, finiteness); the string names it.
    Invalid(String),
    /// An error value is NaN or infinite, at this step index.
    NonFinite { index: usize, value: f64 },
}

impl fmt::Display for KernelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            KernelError::Invalid(msg) => f.write_str(msg),
            KernelError::NonFinite { index, value } => {
                write!(f, "error must be finite, got {value} at index {index}")
            }
        }
    }
}

impl std::error::Error for KernelError {}

pub type Result<T> = std::result::Result<T, KernelError>;

pub(crate) fn invalid<T>(msg: impl Into<String>) -> Result<T> {
    Err(KernelError::Invalid(msg.into()))
}

/// Check that `a` has `n` finite values; `name` is used in the message.
pub(crate) fn check_len(name: &str, a: &[f64], n: usize) -> Result<()> {
    if a.len() != n {
        return invalid(format!("{name}: expected {n} values, got {}", a.len()));
    }
    if let Some((i, v)) = a.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return invalid(format!("{name}[{i}] must be finite, got {v}"));
    }
    Ok(())
}

/// Check every value of `a` with `ok`; the message reads "`name`[i] `what`, got v".
pub(crate) fn check_all(name: &str, a: &[f64], ok: impl Fn(f64) -> bool, what: &str) -> Result<()> {
    if let Some((i, v)) = a.iter().enumerate().find(|(_, &v)| !ok(v)) {
        return invalid(format!("{name}[{i}] {what}, got {v}"));
    }
    Ok(())
}
