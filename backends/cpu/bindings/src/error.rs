//! All conversion of kernel errors to Python exceptions happens here.

use neuroblimp_kernel::KernelError;
use pyo3::exceptions::PyValueError;
use pyo3::PyErr;

/// Every kernel error is bad input: a `ValueError` with the kernel's message.
pub fn to_py(e: KernelError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

pub fn value_error(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}
