//! The Python binding layer: the only code that imports pyo3/numpy. Each submodule registers the
//! functions of one concern; bindings borrow numpy arrays, release the GIL, call the kernel and
//! wrap the result.

use pyo3::prelude::*;

mod convert;
mod errors;
mod geometry;
mod render;
mod scan;
mod tiling;

pub(crate) use convert::*;
pub(crate) use errors::to_py_err;

/// Set the number of threads the kernels use in this process.
#[pyfunction]
fn set_num_threads(n: i64) -> PyResult<()> {
    if n < 1 {
        return Err(to_py_err(crate::BevlocError::value("n", format!("thread count must be >= 1, got {n}"))));
    }
    crate::parallel::set_num_threads(n as usize).map_err(to_py_err)
}

/// The number of threads the next kernel call will use.
#[pyfunction]
fn get_num_threads() -> usize {
    crate::parallel::num_threads()
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(set_num_threads, m)?)?;
    m.add_function(wrap_pyfunction!(get_num_threads, m)?)?;
    geometry::register(m)?;
    tiling::register(m)?;
    scan::register(m)?;
    render::register(m)?;
    Ok(())
}
