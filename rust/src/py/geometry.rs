//! Python bindings of `crate::geometry`: borrow, validate shapes, release the GIL, call the
//! kernel, wrap the result. Non-contiguous arrays are copied once into a contiguous buffer.

use std::borrow::Cow;

use numpy::ndarray::{ArrayView, Dimension, Ix1, Ix2, Ix3, Ix4};
use numpy::{PyArray1, PyArray3, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;

use super::{borrow, check_shape, to_py_err};
use crate::error::{fmt_shape, BevlocError};
use crate::geometry::{self as g, BevStack, DepthImage, DepthRange, Features, GridSpec, Intrinsics, PlaneGrid, Rigid3};

type Py1<'py, T> = Bound<'py, PyArray1<T>>;

/// The elements of `view` in row-major order, borrowed when already contiguous.
fn contiguous<'a, T: Clone, D: Dimension>(view: &'a ArrayView<'_, T, D>) -> Cow<'a, [T]> {
    match view.as_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(view.iter().cloned().collect()),
    }
}

/// A tuple/sequence of exactly `N` numbers, with typed errors naming `name`.
fn numbers<'py, T: FromPyObjectOwned<'py>, const N: usize>(obj: &Bound<'py, PyAny>, name: &str, what: &str) -> PyResult<[T; N]> {
    let items: Vec<T> = obj.extract().map_err(|_| {
        to_py_err(BevlocError::Dtype { arg: name.into(), expected: format!("a sequence of {N} {what}"), actual: type_name(obj) })
    })?;
    let n = items.len();
    items.try_into().map_err(|_| to_py_err(BevlocError::shape(name, format!("({N},)"), format!("({n},)"))))
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type().name().map(|s| s.to_string()).unwrap_or_else(|_| "?".into())
}

fn grid_spec(voxel_size: &Bound<'_, PyAny>, shape: &Bound<'_, PyAny>, origin: &Bound<'_, PyAny>) -> PyResult<GridSpec> {
    let v = numbers::<f64, 3>(voxel_size, "voxel_size", "floats")?;
    let s = numbers::<i64, 3>(shape, "shape", "ints")?;
    let o = numbers::<f64, 3>(origin, "origin", "floats")?;
    GridSpec::new(v, s, o).map_err(to_py_err)
}

fn intrinsics(k: &Bound<'_, PyAny>) -> PyResult<Intrinsics> {
    let a = borrow::<f64, Ix2>(k, "K", "(3, 3)")?;
    check_shape("K", a.shape(), &[Some(3), Some(3)], "(3, 3)")?;
    let v = a.as_array();
    Intrinsics::from_matrix(std::array::from_fn(|r| std::array::from_fn(|c| v[[r, c]]))).map_err(to_py_err)
}

fn rigid(t: &Bound<'_, PyAny>, name: &str) -> PyResult<Rigid3> {
    let a = borrow::<f64, Ix2>(t, name, "(4, 4)")?;
    check_shape(name, a.shape(), &[Some(4), Some(4)], "(4, 4)")?;
    let v = a.as_array();
    Rigid3::from_matrix(std::array::from_fn(|r| std::array::from_fn(|c| v[[r, c]])), name).map_err(to_py_err)
}

fn poses_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<[f64; 3]>> {
    let a = borrow::<f64, Ix2>(obj, name, "(B, 3)")?;
    check_shape(name, a.shape(), &[None, Some(3)], "(B, 3)")?;
    Ok(a.as_array().rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect())
}

fn plane_grid(voxel_xy: &Bound<'_, PyAny>, origin_xy: &Bound<'_, PyAny>) -> PyResult<PlaneGrid> {
    let v = numbers::<f64, 2>(voxel_xy, "voxel_xy", "floats")?;
    let o = numbers::<f64, 2>(origin_xy, "origin_xy", "floats")?;
    PlaneGrid::new(v, o).map_err(to_py_err)
}

#[pyfunction]
#[pyo3(signature = (depth, K, stride = 1, min_depth = 0.0, max_depth = f64::INFINITY))]
#[allow(non_snake_case)]
fn unproject<'py>(py: Python<'py>, depth: &Bound<'py, PyAny>, K: &Bound<'py, PyAny>, stride: i64, min_depth: f64, max_depth: f64) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let d = borrow::<f32, Ix2>(depth, "depth", "(H, W)")?;
    let k = intrinsics(K)?;
    let range = DepthRange::new(min_depth, max_depth).map_err(to_py_err)?;
    let (h, w) = (d.shape()[0], d.shape()[1]);
    let view = d.as_array();
    let data = contiguous(&view);
    let out = py.detach(|| DepthImage::new(&data, h, w, stride).and_then(|img| g::unproject(&img, &k, &range))).map_err(to_py_err)?;
    let points = PyArray1::from_vec(py, out.points).reshape([out.rows, out.cols, 3])?;
    let valid = PyArray1::from_vec(py, out.valid).reshape([out.rows, out.cols])?;
    Ok((points.into_any(), valid.into_any()))
}

#[pyfunction]
#[pyo3(signature = (points, T_grid_cam, voxel_size, shape, origin, valid = None))]
#[allow(non_snake_case)]
fn voxelize<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    T_grid_cam: &Bound<'py, PyAny>,
    voxel_size: &Bound<'py, PyAny>,
    shape: &Bound<'py, PyAny>,
    origin: &Bound<'py, PyAny>,
    valid: Option<&Bound<'py, PyAny>>,
) -> PyResult<Py1<'py, i64>> {
    let p = borrow::<f32, Ix2>(points, "points", "(N, 3)")?;
    check_shape("points", p.shape(), &[None, Some(3)], "(N, 3)")?;
    let n = p.shape()[0];
    let mask = valid.map(|v| borrow::<bool, Ix1>(v, "valid", "(N,)")).transpose()?;
    if let Some(m) = &mask {
        check_shape("valid", m.shape(), &[Some(n)], &format!("({n},) like points"))?;
    }
    let t = rigid(T_grid_cam, "T_grid_cam")?;
    let grid = grid_spec(voxel_size, shape, origin)?;
    let pv = p.as_array();
    let pts = contiguous(&pv);
    let mv = mask.as_ref().map(|m| m.as_array());
    let mdata = mv.as_ref().map(contiguous);
    let idx = py.detach(|| g::voxelize(&pts, mdata.as_deref(), &t, &grid)).map_err(to_py_err)?;
    Ok(PyArray1::from_vec(py, idx))
}

#[pyfunction]
#[pyo3(signature = (features, voxel_idx, shape))]
fn pool_bev<'py>(py: Python<'py>, features: &Bound<'py, PyAny>, voxel_idx: &Bound<'py, PyAny>, shape: &Bound<'py, PyAny>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let f = borrow::<f32, Ix2>(features, "features", "(N, C)")?;
    let (n, c) = (f.shape()[0], f.shape()[1]);
    let vi = borrow::<i64, Ix1>(voxel_idx, "voxel_idx", "(N,)")?;
    check_shape("voxel_idx", vi.shape(), &[Some(n)], &format!("({n},) (one per feature row)"))?;
    let shape = GridSpec::checked_shape(numbers::<i64, 3>(shape, "shape", "ints")?).map_err(to_py_err)?;
    let fv = f.as_array();
    let fdata = contiguous(&fv);
    let iv = vi.as_array();
    let idata = contiguous(&iv);
    let bev = py.detach(|| Features::point_major(&fdata, n, c).and_then(|f| g::pool_bev(&f, &idata, shape))).map_err(to_py_err)?;
    bev_out(py, bev)
}

fn bev_out(py: Python<'_>, bev: g::Bev) -> PyResult<(Bound<'_, PyAny>, Bound<'_, PyAny>)> {
    let data = PyArray1::from_vec(py, bev.data).reshape([bev.channels, bev.nx, bev.ny])?;
    let occ = PyArray1::from_vec(py, bev.occupancy).reshape([bev.nx, bev.ny])?;
    Ok((data.into_any(), occ.into_any()))
}

#[pyfunction]
#[pyo3(signature = (voxel_idx))]
fn voxel_segments<'py>(py: Python<'py>, voxel_idx: &Bound<'py, PyAny>) -> PyResult<(Py1<'py, i64>, Py1<'py, i64>, Py1<'py, i64>)> {
    let vi = borrow::<i64, Ix1>(voxel_idx, "voxel_idx", "(N,)")?;
    let iv = vi.as_array();
    let idata = contiguous(&iv);
    let s = py.detach(|| g::voxel_segments(&idata)).map_err(to_py_err)?;
    Ok((PyArray1::from_vec(py, s.order), PyArray1::from_vec(py, s.starts), PyArray1::from_vec(py, s.voxels)))
}

#[pyfunction]
#[pyo3(signature = (features, depth, K, T_grid_cam, voxel_size, shape, origin, stride = 1, min_depth = 0.0, max_depth = f64::INFINITY))]
#[allow(non_snake_case, clippy::too_many_arguments)]
fn lift_bev<'py>(
    py: Python<'py>,
    features: &Bound<'py, PyAny>,
    depth: &Bound<'py, PyAny>,
    K: &Bound<'py, PyAny>,
    T_grid_cam: &Bound<'py, PyAny>,
    voxel_size: &Bound<'py, PyAny>,
    shape: &Bound<'py, PyAny>,
    origin: &Bound<'py, PyAny>,
    stride: i64,
    min_depth: f64,
    max_depth: f64,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let f = borrow::<f32, Ix3>(features, "features", "(C, H // stride, W // stride)")?;
    let d = borrow::<f32, Ix2>(depth, "depth", "(H, W)")?;
    let k = intrinsics(K)?;
    let t = rigid(T_grid_cam, "T_grid_cam")?;
    let grid = grid_spec(voxel_size, shape, origin)?;
    let range = DepthRange::new(min_depth, max_depth).map_err(to_py_err)?;
    let (h, w) = (d.shape()[0], d.shape()[1]);
    let dv = d.as_array();
    let ddata = contiguous(&dv);
    let img = DepthImage::new(&ddata, h, w, stride).map_err(to_py_err)?;
    let (rows, cols) = img.cells();
    check_shape("features", f.shape(), &[None, Some(rows), Some(cols)], &format!("(C, {rows}, {cols}) = (C, H // stride, W // stride)"))?;
    let c = f.shape()[0];
    let fv = f.as_array();
    let fdata = contiguous(&fv);
    let bev = py.detach(|| g::lift_bev(&fdata, c, &img, &k, &range, &t, &grid)).map_err(to_py_err)?;
    bev_out(py, bev)
}

fn bev_stack_dims(shape: &[usize]) -> (usize, usize, usize, usize) {
    match shape {
        [c, x, y] => (1, *c, *x, *y),
        [b, c, x, y] => (*b, *c, *x, *y),
        _ => (0, 0, 0, 0),
    }
}

#[pyfunction]
#[pyo3(signature = (bev, T_src_dst, voxel_xy, origin_xy))]
#[allow(non_snake_case)]
fn warp_bev<'py>(py: Python<'py>, bev: &Bound<'py, PyAny>, T_src_dst: &Bound<'py, PyAny>, voxel_xy: &Bound<'py, PyAny>, origin_xy: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let b = borrow::<f32, Ix3>(bev, "bev", "(C, X, Y)")?;
    let t = borrow::<f64, Ix1>(T_src_dst, "T_src_dst", "(3,)")?;
    check_shape("T_src_dst", t.shape(), &[Some(3)], "(3,) = [x, y, yaw]")?;
    let tv = t.as_array();
    let pose = [tv[0], tv[1], tv[2]];
    let grid = plane_grid(voxel_xy, origin_xy)?;
    let (_, c, x, y) = bev_stack_dims(b.shape());
    let bv = b.as_array();
    let data = contiguous(&bv);
    let out = py.detach(|| BevStack::new(&data, 1, c, x, y, "bev").and_then(|s| g::warp_bev(&s, pose, &grid))).map_err(to_py_err)?;
    Ok(PyArray1::from_vec(py, out).reshape([c, x, y])?.into_any())
}

#[pyfunction]
#[pyo3(signature = (poses))]
fn relative_poses<'py>(py: Python<'py>, poses: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let p = poses_arg(poses, "poses")?;
    let rel = g::relative_poses(&p).map_err(to_py_err)?;
    let n = rel.len();
    Ok(PyArray1::from_vec(py, rel.into_iter().flatten().collect()).reshape([n, 3])?.into_any())
}

#[pyfunction]
#[pyo3(signature = (bevs, poses, voxel_xy, origin_xy, out = None))]
fn temporal_stack<'py>(
    py: Python<'py>,
    bevs: &Bound<'py, PyAny>,
    poses: &Bound<'py, PyAny>,
    voxel_xy: &Bound<'py, PyAny>,
    origin_xy: &Bound<'py, PyAny>,
    out: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let b = borrow::<f32, Ix4>(bevs, "bevs", "(B, C, X, Y)")?;
    let (nb, c, x, y) = bev_stack_dims(b.shape());
    let p = poses_arg(poses, "poses")?;
    if p.len() != nb {
        return Err(to_py_err(BevlocError::shape("poses", format!("({nb}, 3) (one per BEV)"), format!("({}, 3)", p.len()))));
    }
    let grid = plane_grid(voxel_xy, origin_xy)?;
    let bv = b.as_array();
    let data = contiguous(&bv);
    let Some(out) = out else {
        let warped = py.detach(|| BevStack::new(&data, nb, c, x, y, "bevs").and_then(|s| g::temporal_stack(&s, &p, &grid))).map_err(to_py_err)?;
        return Ok(PyArray1::from_vec(py, warped).reshape([nb * c, x, y])?.into_any());
    };
    let expected = format!("({}, {x}, {y})", nb * c);
    let arr = out.cast::<PyArray3<f32>>().map_err(|_| {
        let actual = match out.cast::<PyUntypedArray>() {
            Ok(a) => format!("{} array of {}", fmt_shape(a.shape()), a.dtype()),
            Err(_) => type_name(out),
        };
        to_py_err(BevlocError::Dtype { arg: "out".into(), expected: format!("float32 array {expected}"), actual })
    })?;
    check_shape("out", arr.shape(), &[Some(nb * c), Some(x), Some(y)], &expected)?;
    // The borrow fails when `out` is read-only or shares memory with `bevs` (numpy's borrow
    // tracking); the slice when it is not C-contiguous.
    let mut rw = arr.try_readwrite().map_err(|e| to_py_err(BevlocError::value("out", format!("cannot be written ({e}): a writeable array that does not share memory with bevs"))))?;
    let dst = rw.as_slice_mut().map_err(|_| to_py_err(BevlocError::value("out", "must be C-contiguous")))?;
    py.detach(|| BevStack::new(&data, nb, c, x, y, "bevs").and_then(|s| g::temporal_stack_into(&s, &p, &grid, dst))).map_err(to_py_err)?;
    Ok(out.clone())
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(unproject, m)?)?;
    m.add_function(wrap_pyfunction!(voxelize, m)?)?;
    m.add_function(wrap_pyfunction!(pool_bev, m)?)?;
    m.add_function(wrap_pyfunction!(voxel_segments, m)?)?;
    m.add_function(wrap_pyfunction!(lift_bev, m)?)?;
    m.add_function(wrap_pyfunction!(warp_bev, m)?)?;
    m.add_function(wrap_pyfunction!(relative_poses, m)?)?;
    m.add_function(wrap_pyfunction!(temporal_stack, m)?)?;
    Ok(())
}
