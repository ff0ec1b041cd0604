//! Python module `backends.cpu._native`: thin wrappers over `neuroblimp-kernel`.
use pyo3::prelude::*;

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("IR_VERSION", neuroblimp_kernel::IR_VERSION)?;
    m.add("NODE_TYPES", neuroblimp_kernel::NODE_TYPES.to_vec())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
