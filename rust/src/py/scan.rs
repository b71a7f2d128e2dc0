//! Python bindings of `crate::scan`.

use numpy::ndarray::{Ix1, Ix3, Ix4};
use numpy::{PyArray, PyArrayMethods, PyReadonlyArray, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::{borrow, check_shape, to_py_err};
use crate::scan::{self, Method, Normalize, ScanParams};
use crate::BevlocError;

/// Copy a borrowed array into a row-major vector (any memory layout) with its shape.
fn owned<T: numpy::Element + Copy, D: numpy::ndarray::Dimension>(a: &PyReadonlyArray<'_, T, D>) -> (Vec<T>, Vec<usize>) {
    (a.as_array().iter().copied().collect(), a.shape().to_vec())
}

fn parse_params(normalize: &str, min_overlap: f64, canvas: Option<usize>, method: &str) -> PyResult<ScanParams> {
    let normalize = match normalize {
        "ncc" => Normalize::Ncc,
        "dot" => Normalize::Dot,
        o => return Err(to_py_err(BevlocError::value("normalize", format!("expected one of 'ncc', 'dot', got {o:?}")))),
    };
    let method = match method {
        "auto" => Method::Auto,
        "fft" => Method::Fft,
        "direct" => Method::Direct,
        o => return Err(to_py_err(BevlocError::value("method", format!("expected one of 'auto', 'fft', 'direct', got {o:?}")))),
    };
    Ok(ScanParams { normalize, min_overlap, canvas, method })
}

/// Masked correlation volume of a rotated BEV template over a map-aligned raster.
#[pyfunction]
#[pyo3(signature = (template, template_mask, target, target_mask, yaws, normalize="ncc", min_overlap=0.5, canvas=None, method="auto"))]
#[allow(clippy::too_many_arguments)]
fn dense_scan<'py>(
    py: Python<'py>,
    template: &Bound<'py, PyAny>,
    template_mask: &Bound<'py, PyAny>,
    target: &Bound<'py, PyAny>,
    target_mask: &Bound<'py, PyAny>,
    yaws: &Bound<'py, PyAny>,
    normalize: &str,
    min_overlap: f64,
    canvas: Option<usize>,
    method: &str,
) -> PyResult<Bound<'py, PyArray<f32, Ix3>>> {
    let params = parse_params(normalize, min_overlap, canvas, method)?;
    let (t, ts) = owned(&borrow::<f32, Ix3>(template, "template", "(C, h, w)")?);
    let (tm, tms) = owned(&borrow::<f32, numpy::ndarray::Ix2>(template_mask, "template_mask", "(h, w)")?);
    check_shape("template_mask", &tms, &[Some(ts[1]), Some(ts[2])], &format!("({}, {}) (h, w of template)", ts[1], ts[2]))?;
    let (x, xs) = owned(&borrow::<f32, Ix3>(target, "target", "(C, H, W)")?);
    let (xm, xms) = owned(&borrow::<f32, numpy::ndarray::Ix2>(target_mask, "target_mask", "(H, W)")?);
    check_shape("target_mask", &xms, &[Some(xs[1]), Some(xs[2])], &format!("({}, {}) (H, W of target)", xs[1], xs[2]))?;
    let (y, _) = owned(&borrow::<f64, Ix1>(yaws, "yaws", "(R,)")?);
    let r = py
        .detach(|| scan::dense_scan(&t, [ts[0], ts[1], ts[2]], &tm, &x, [xs[0], xs[1], xs[2]], &xm, &y, &params))
        .map_err(to_py_err)?;
    PyArray::from_vec(py, r.scores).reshape(r.shape)
}

/// Dot products of one ground embedding with aerial chip embeddings.
#[pyfunction]
fn chip_scores<'py>(py: Python<'py>, ground: &Bound<'py, PyAny>, chips: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray<f32, Ix3>>> {
    let (g, _) = owned(&borrow::<f32, Ix1>(ground, "ground", "(D,)")?);
    let (c, cs) = owned(&borrow::<f32, Ix4>(chips, "chips", "(R, X, Y, D)")?);
    let shape = [cs[0], cs[1], cs[2], cs[3]];
    let out = py.detach(|| scan::chip_scores(&g, &c, shape)).map_err(to_py_err)?;
    PyArray::from_vec(py, out).reshape([shape[0], shape[1], shape[2]])
}

/// Softmax, peaks, mean, covariance and marginals of a score volume, as a dict of arrays.
#[pyfunction]
#[pyo3(signature = (scores, xs, ys, yaws, temperature, top_k, nms_radius=1))]
#[allow(clippy::too_many_arguments)]
fn volume_stats<'py>(
    py: Python<'py>,
    scores: &Bound<'py, PyAny>,
    xs: &Bound<'py, PyAny>,
    ys: &Bound<'py, PyAny>,
    yaws: &Bound<'py, PyAny>,
    temperature: f64,
    top_k: usize,
    nms_radius: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let (s, ss) = owned(&borrow::<f32, Ix3>(scores, "scores", "(R, X, Y)")?);
    let (x, _) = owned(&borrow::<f64, Ix1>(xs, "xs", "(X,)")?);
    let (y, _) = owned(&borrow::<f64, Ix1>(ys, "ys", "(Y,)")?);
    let (w, _) = owned(&borrow::<f64, Ix1>(yaws, "yaws", "(R,)")?);
    let shape = [ss[0], ss[1], ss[2]];
    let st = py.detach(|| scan::volume_stats(&s, shape, &x, &y, &w, temperature, top_k, nms_radius)).map_err(to_py_err)?;
    let d = PyDict::new(py);
    d.set_item("prob", PyArray::from_vec(py, st.prob).reshape(shape)?)?;
    d.set_item("mean", PyArray::from_vec(py, st.mean.to_vec()))?;
    d.set_item("cov", PyArray::from_vec(py, st.cov.to_vec()).reshape([2, 2])?)?;
    d.set_item("yaw_mean", st.yaw_mean)?;
    d.set_item("yaw_var", st.yaw_var)?;
    d.set_item("yaw_marginal", PyArray::from_vec(py, st.yaw_marginal))?;
    d.set_item("xy_marginal", PyArray::from_vec(py, st.xy_marginal).reshape([shape[1], shape[2]])?)?;
    let k = st.peaks.len();
    let idx: Vec<i64> = st.peaks.iter().flat_map(|p| p.index.map(|i| i as i64)).collect();
    d.set_item("peak_index", PyArray::from_vec(py, idx).reshape([k, 3])?)?;
    d.set_item("peak_xyyaw", PyArray::from_vec(py, st.peaks.iter().flat_map(|p| [p.x, p.y, p.yaw]).collect()).reshape([k, 3])?)?;
    d.set_item("peak_score", PyArray::from_vec(py, st.peaks.iter().map(|p| p.score).collect()))?;
    d.set_item("peak_prob", PyArray::from_vec(py, st.peaks.iter().map(|p| p.prob).collect()))?;
    Ok(d)
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(dense_scan, m)?)?;
    m.add_function(wrap_pyfunction!(chip_scores, m)?)?;
    m.add_function(wrap_pyfunction!(volume_stats, m)?)?;
    Ok(())
}
