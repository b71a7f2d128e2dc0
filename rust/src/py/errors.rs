//! `BevlocError` -> the Python exception classes of `bevloc.errors` (defined there, once).

use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;

use crate::BevlocError;

fn class_name(e: &BevlocError) -> &'static str {
    match e {
        BevlocError::Shape { .. } => "ShapeError",
        BevlocError::Dtype { .. } => "DtypeError",
        BevlocError::Value { .. } => "InvalidValueError",
        BevlocError::Empty { .. } => "EmptyInputError",
        BevlocError::OutOfBounds { .. } => "OutOfBoundsError",
        BevlocError::Internal { .. } => "KernelPanicError",
    }
}

/// Build the matching `bevloc.errors` exception. Falls back to `RuntimeError` only if that module
/// cannot be imported (a broken install), never silently.
pub(crate) fn to_py_err(e: BevlocError) -> PyErr {
    Python::attach(|py| {
        let msg = e.to_string();
        match py.import("bevloc.errors").and_then(|m| m.getattr(class_name(&e))) {
            Ok(cls) => match cls.call1((msg.clone(),)) {
                Ok(inst) => PyErr::from_value(inst),
                Err(err) => err,
            },
            Err(_) => PyRuntimeError::new_err(format!("{} (bevloc.errors unavailable)", msg)),
        }
    })
}
