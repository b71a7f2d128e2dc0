//! Typed errors of every kernel. The Python binding maps each variant to one exception class
//! defined in `bevloc.errors` (see `py::errors`); nothing panics across the boundary.

use thiserror::Error;

/// Everything a kernel can refuse. Messages name the offending argument and say what was
/// expected and what was given.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum BevlocError {
    /// An array has the wrong number of dimensions or wrong extents.
    /// Python: `bevloc.errors.ShapeError` (a `ValueError`).
    #[error("{arg}: expected shape {expected}, got {actual}")]
    Shape { arg: String, expected: String, actual: String },

    /// An array has the wrong element type. Python: `bevloc.errors.DtypeError` (a `TypeError`).
    #[error("{arg}: expected dtype {expected}, got {actual}")]
    Dtype { arg: String, expected: String, actual: String },

    /// A value is out of its domain: non-finite or singular intrinsics, a non-rigid transform,
    /// a non-positive size... Python: `bevloc.errors.InvalidValueError` (a `ValueError`).
    #[error("{arg}: {message}")]
    Value { arg: String, message: String },

    /// An input that must not be empty is empty. Python: `bevloc.errors.EmptyInputError`.
    #[error("{arg}: must not be empty")]
    Empty { arg: String },

    /// A requested region lies (partly) outside the data it reads from, e.g. a robot outside the
    /// aerial map. Python: `bevloc.errors.OutOfBoundsError` (a `ValueError`).
    #[error("{what}: {message}")]
    OutOfBounds { what: String, message: String },

    /// A worker thread panicked; caught and reported instead of unwinding into Python.
    /// Python: `bevloc.errors.KernelPanicError` (a `RuntimeError`).
    #[error("internal error in {kernel}: {message}")]
    Internal { kernel: String, message: String },
}

pub type Result<T> = std::result::Result<T, BevlocError>;

impl BevlocError {
    pub fn shape(arg: impl Into<String>, expected: impl Into<String>, actual: impl Into<String>) -> Self {
        Self::Shape { arg: arg.into(), expected: expected.into(), actual: actual.into() }
    }
    pub fn value(arg: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Value { arg: arg.into(), message: message.into() }
    }
    pub fn empty(arg: impl Into<String>) -> Self {
        Self::Empty { arg: arg.into() }
    }
    pub fn out_of_bounds(what: impl Into<String>, message: impl Into<String>) -> Self {
        Self::OutOfBounds { what: what.into(), message: message.into() }
    }
}

/// Format a shape like numpy does: `(3, 4)`.
pub fn fmt_shape(shape: &[usize]) -> String {
    match shape.len() {
        1 => format!("({},)", shape[0]),
        _ => format!("({})", shape.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", ")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_the_argument() {
        let e = BevlocError::shape("depth", "(H, W)", fmt_shape(&[3, 4, 5]));
        assert_eq!(e.to_string(), "depth: expected shape (H, W), got (3, 4, 5)");
        assert_eq!(fmt_shape(&[7]), "(7,)");
    }
}
