//! Python bindings of `crate::tiling`: chips, cells and crop rotation on u8 or f32 images.

use numpy::ndarray::{Array3, Array4, ArrayView3, Ix1, Ix2};
use numpy::{Element, IntoPyArray, PyArray3, PyArrayDescrMethods, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;

use super::{borrow, check_shape, to_py_err};
use crate::error::{fmt_shape, BevlocError};
use crate::tiling::{self, Chips, ImageView, Sample};

type ChipArrays<'py> = (Bound<'py, PyAny>, Bound<'py, PyAny>);

/// Run `f` on `image` viewed as a contiguous (H, W, C) u8 or f32 image, without the GIL.
fn with_image<'py, R: Send>(
    image: &Bound<'py, PyAny>,
    f: impl Fn(&ImageView<'_, u8>) -> crate::Result<R> + Send + Sync,
    g: impl Fn(&ImageView<'_, f32>) -> crate::Result<R> + Send + Sync,
) -> PyResult<R> {
    let py = image.py();
    let dtype_error = |actual: String| {
        to_py_err(BevlocError::Dtype { arg: "image".into(), expected: "uint8 or float32 (H, W, C) array".into(), actual })
    };
    let arr = image.cast::<PyUntypedArray>().map_err(|_| dtype_error(image.get_type().name().map(|s| s.to_string()).unwrap_or_default()))?;
    if arr.ndim() != 3 {
        return Err(to_py_err(BevlocError::shape("image", "(H, W, C)", fmt_shape(arr.shape()))));
    }
    let dtype = arr.dtype();
    if dtype.is_equiv_to(&u8::get_dtype(py)) {
        run_on::<u8, R>(image, f)
    } else if dtype.is_equiv_to(&f32::get_dtype(py)) {
        run_on::<f32, R>(image, g)
    } else {
        Err(dtype_error(dtype.to_string()))
    }
}

fn run_on<'py, T: Sample + Element, R: Send>(
    image: &Bound<'py, PyAny>,
    f: impl Fn(&ImageView<'_, T>) -> crate::Result<R> + Send + Sync,
) -> PyResult<R> {
    let arr = image.cast::<PyArray3<T>>()?.readonly();
    let view: ArrayView3<'_, T> = arr.as_array();
    let (h, w, c) = view.dim();
    // Contiguous arrays are read in place; any other layout is copied once.
    let std = view.as_standard_layout();
    let data = std
        .as_slice()
        .ok_or_else(|| to_py_err(BevlocError::Internal { kernel: "tiling".into(), message: "image copy is not contiguous".into() }))?;
    image.py().detach(|| ImageView::new(data, h, w, c).and_then(|img| f(&img))).map_err(to_py_err)
}

fn chips_to_py(py: Python<'_>, chips: Chips) -> PyResult<ChipArrays<'_>> {
    let (b, s, c) = (chips.batch, chips.size, chips.channels);
    let data = Array4::from_shape_vec((b, s, s, c), chips.data).map_err(|e| to_py_err(BevlocError::Internal { kernel: "tiling".into(), message: e.to_string() }))?;
    let valid = Array3::from_shape_vec((b, s, s), chips.valid).map_err(|e| to_py_err(BevlocError::Internal { kernel: "tiling".into(), message: e.to_string() }))?;
    Ok((data.into_pyarray(py).into_any(), valid.into_pyarray(py).into_any()))
}

fn centers_arg(centers: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<[f64; 2]>> {
    let arr = borrow::<f64, Ix2>(centers, name, "(B, 2)")?;
    check_shape(name, arr.shape(), &[None, Some(2)], "(B, 2)")?;
    Ok(arr.as_array().rows().into_iter().map(|r| [r[0], r[1]]).collect())
}

fn size_arg(value: i64, name: &str) -> PyResult<usize> {
    usize::try_from(value).ok().filter(|&s| s > 0).ok_or_else(|| to_py_err(BevlocError::value(name, format!("must be >= 1 pixel, got {value}"))))
}

/// Bilinear chips `(B, S, S, C)` f32 and their validity `(B, S, S)` bool.
#[pyfunction]
#[pyo3(signature = (image, centers, yaws, size, scale = 1.0))]
fn extract_chips<'py>(image: &Bound<'py, PyAny>, centers: &Bound<'py, PyAny>, yaws: &Bound<'py, PyAny>, size: i64, scale: f64) -> PyResult<ChipArrays<'py>> {
    let centers = centers_arg(centers, "centers")?;
    let yaws: Vec<f64> = borrow::<f64, Ix1>(yaws, "yaws", "(B,)")?.as_array().to_vec();
    let size = size_arg(size, "size")?;
    let chips = with_image(
        image,
        |img| tiling::extract_chips(img, &centers, &yaws, size, scale),
        |img| tiling::extract_chips(img, &centers, &yaws, size, scale),
    )?;
    chips_to_py(image.py(), chips)
}

/// Map-aligned cells of a crop: `(N, S_cell, S_cell, C)` f32, centres `(N, 2)` pixels, validity.
#[pyfunction]
#[pyo3(signature = (image, center, crop_size, cell_size, stride = None))]
fn extract_cells<'py>(
    image: &Bound<'py, PyAny>,
    center: (f64, f64),
    crop_size: i64,
    cell_size: i64,
    stride: Option<i64>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let (crop, cell) = (size_arg(crop_size, "crop_size")?, size_arg(cell_size, "cell_size")?);
    let stride = match stride {
        Some(s) => size_arg(s, "stride")?,
        None => cell,
    };
    let center = [center.0, center.1];
    let cells = with_image(
        image,
        |img| tiling::extract_cells(img, center, crop, cell, stride),
        |img| tiling::extract_cells(img, center, crop, cell, stride),
    )?;
    let py = image.py();
    let n = cells.grid.centers.len();
    let centers = numpy::ndarray::Array2::from_shape_vec((n, 2), cells.grid.centers.concat())
        .map_err(|e| to_py_err(BevlocError::Internal { kernel: "extract_cells".into(), message: e.to_string() }))?;
    let (data, valid) = chips_to_py(py, cells.chips)?;
    Ok((data, centers.into_pyarray(py).into_any(), valid))
}

/// One chip `(S, S, C)` f32 of the map around `center` rotated into `yaw`, and its validity.
#[pyfunction]
fn rotate_crop<'py>(image: &Bound<'py, PyAny>, center: (f64, f64), yaw: f64, size: i64) -> PyResult<ChipArrays<'py>> {
    let size = size_arg(size, "size")?;
    let center = [center.0, center.1];
    let chips = with_image(image, |img| tiling::rotate_crop(img, center, yaw, size), |img| tiling::rotate_crop(img, center, yaw, size))?;
    let (data, valid) = chips_to_py(image.py(), chips)?;
    Ok((data.get_item(0)?, valid.get_item(0)?))
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(extract_chips, m)?)?;
    m.add_function(wrap_pyfunction!(extract_cells, m)?)?;
    m.add_function(wrap_pyfunction!(rotate_crop, m)?)?;
    Ok(())
}
