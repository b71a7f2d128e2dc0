//! Borrowing numpy arrays with errors that name the argument.
//!
//! Policy (documented in `_core.pyi`): dtypes are never converted silently — a wrong dtype is a
//! `DtypeError`; arrays of any memory layout are accepted (kernels read through strides or copy
//! once into a contiguous buffer).

use numpy::ndarray::Dimension;
use numpy::{Element, PyArray, PyArrayDescrMethods, PyArrayMethods, PyReadonlyArray, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;

use super::errors::to_py_err;
use crate::error::{fmt_shape, BevlocError};

/// Borrow `obj` as a read-only numpy array of element `T` and dimension `D`.
pub(crate) fn borrow<'py, T: Element, D: Dimension>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    expected_shape: &str,
) -> PyResult<PyReadonlyArray<'py, T, D>> {
    let py = obj.py();
    let untyped = obj.cast::<PyUntypedArray>().map_err(|_| {
        to_py_err(BevlocError::Dtype {
            arg: name.into(),
            expected: format!("numpy.ndarray of {}", T::get_dtype(py).str().map(|s| s.to_string()).unwrap_or_default()),
            actual: obj.get_type().name().map(|s| s.to_string()).unwrap_or_else(|_| "?".into()),
        })
    })?;
    if let Some(nd) = D::NDIM {
        if untyped.ndim() != nd {
            return Err(to_py_err(BevlocError::shape(name, expected_shape, fmt_shape(untyped.shape()))));
        }
    }
    let want = T::get_dtype(py);
    let got = untyped.dtype();
    if !got.is_equiv_to(&want) {
        return Err(to_py_err(BevlocError::Dtype {
            arg: name.into(),
            expected: want.to_string(),
            actual: got.to_string(),
        }));
    }
    let arr = obj.cast::<PyArray<T, D>>().map_err(|e| to_py_err(BevlocError::value(name, e.to_string())))?;
    Ok(arr.readonly())
}

/// Check an extracted shape against an expectation, `None` meaning "any extent".
pub(crate) fn check_shape(name: &str, shape: &[usize], expected: &[Option<usize>], expected_text: &str) -> PyResult<()> {
    let ok = shape.len() == expected.len() && shape.iter().zip(expected).all(|(s, e)| e.map_or(true, |e| e == *s));
    if ok {
        Ok(())
    } else {
        Err(to_py_err(BevlocError::shape(name, expected_text, fmt_shape(shape))))
    }
}
