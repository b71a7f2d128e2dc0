//! Python bindings of `crate::render`: the immutable `Scene` class.

use numpy::ndarray::{Ix2, Ix3};
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;

use super::{borrow, check_shape, to_py_err};
use crate::error::{fmt_shape, BevlocError};
use crate::render::{self, Camera, Lighting, RasterIn};

/// A length-3 float vector given as a sequence or array (`sky`, `sun_dir`).
fn vec3(obj: Option<&Bound<'_, PyAny>>, name: &str, default: [f64; 3]) -> PyResult<[f64; 3]> {
    let Some(obj) = obj else { return Ok(default) };
    let v: Vec<f64> = obj.extract().map_err(|_| {
        let ty = obj.get_type().name().map(|s| s.to_string()).unwrap_or_else(|_| "?".into());
        to_py_err(BevlocError::Dtype { arg: name.into(), expected: "a sequence of 3 floats".into(), actual: ty })
    })?;
    if v.len() != 3 {
        return Err(to_py_err(BevlocError::shape(name, "(3,)", fmt_shape(&[v.len()]))));
    }
    Ok([v[0], v[1], v[2]])
}

fn size(v: i64, name: &str) -> PyResult<usize> {
    usize::try_from(v).ok().filter(|&n| n > 0).ok_or_else(|| to_py_err(BevlocError::value(name, format!("must be >= 1, got {v}"))))
}

/// The synthetic world: terrain, albedo, cast shadows and objects, with a sun and a sky.
#[pyclass(frozen, name = "Scene", module = "bevloc._core")]
pub struct PyScene {
    inner: render::Scene,
}

#[pymethods]
impl PyScene {
    #[new]
    #[pyo3(signature = (height, height_res, albedo, albedo_res, objects, sky=None, sun_dir=None, ambient=0.35, shadow=None, shadow_res=None, haze=0.006, ground_detail=1.0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        height: &Bound<'_, PyAny>,
        height_res: f64,
        albedo: &Bound<'_, PyAny>,
        albedo_res: f64,
        objects: &Bound<'_, PyAny>,
        sky: Option<&Bound<'_, PyAny>>,
        sun_dir: Option<&Bound<'_, PyAny>>,
        ambient: f32,
        shadow: Option<&Bound<'_, PyAny>>,
        shadow_res: Option<f64>,
        haze: f32,
        ground_detail: f32,
    ) -> PyResult<Self> {
        let defaults = Lighting::default();
        let sky = vec3(sky, "sky", defaults.sky.map(f64::from))?;
        let sun = vec3(sun_dir, "sun_dir", defaults.sun)?;
        let light = Lighting::new(sky.map(|v| v as f32), sun, ambient, haze)
            .and_then(|l| l.with_ground_detail(ground_detail))
            .map_err(to_py_err)?;
        let h = borrow::<f32, Ix2>(height, "height", "(Hh, Wh)")?;
        let a = borrow::<u8, Ix3>(albedo, "albedo", "(Ha, Wa, 3)")?;
        check_shape("albedo", a.shape(), &[None, None, Some(3)], "(Ha, Wa, 3)")?;
        let o = borrow::<f32, Ix2>(objects, "objects", "(N, 12)")?;
        check_shape("objects", o.shape(), &[None, Some(render::OBJECT_COLS)], "(N, 12)")?;
        let (hs, as_) = (h.shape().to_vec(), a.shape().to_vec());
        let h: Vec<f32> = h.as_array().iter().copied().collect();
        let a: Vec<u8> = a.as_array().iter().copied().collect();
        let o: Vec<f32> = o.as_array().iter().copied().collect();
        let s = match shadow {
            None => None,
            Some(s) if s.is_none() => None,
            Some(s) => {
                let s = borrow::<f32, Ix2>(s, "shadow", "(Hs, Ws)")?;
                Some((s.shape().to_vec(), s.as_array().iter().copied().collect::<Vec<f32>>()))
            }
        };
        // Default: the shadow raster spans the albedo raster's extent.
        let s_res = match (&s, shadow_res) {
            (Some((shape, _)), None) => albedo_res * as_[1] as f64 / shape[1].max(1) as f64,
            (_, Some(r)) => r,
            (None, None) => 1.0,
        };
        let inner = py
            .detach(|| {
                render::Scene::new(
                    RasterIn { data: &h, rows: hs[0], cols: hs[1], res: height_res },
                    RasterIn { data: &a, rows: as_[0], cols: as_[1], res: albedo_res },
                    &o,
                    s.as_ref().map(|(shape, data)| RasterIn { data, rows: shape[0], cols: shape[1], res: s_res }),
                    light,
                )
            })
            .map_err(to_py_err)?;
        Ok(Self { inner })
    }

    /// Render the forward camera: `(rgb uint8 (height, width, 3), depth float32 (height, width))`.
    #[pyo3(signature = (T_world_cam, K, width, height, max_range=80.0))]
    #[allow(non_snake_case)]
    fn render_camera<'py>(
        &self,
        py: Python<'py>,
        T_world_cam: &Bound<'py, PyAny>,
        K: &Bound<'py, PyAny>,
        width: i64,
        height: i64,
        max_range: f64,
    ) -> PyResult<(Bound<'py, PyArray3<u8>>, Bound<'py, PyArray2<f32>>)> {
        let t = borrow::<f64, Ix2>(T_world_cam, "T_world_cam", "(4, 4)")?;
        check_shape("T_world_cam", t.shape(), &[Some(4), Some(4)], "(4, 4)")?;
        let k = borrow::<f64, Ix2>(K, "K", "(3, 3)")?;
        check_shape("K", k.shape(), &[Some(3), Some(3)], "(3, 3)")?;
        let mut tm = [0.0f64; 16];
        tm.iter_mut().zip(t.as_array().iter()).for_each(|(d, s)| *d = *s);
        let mut km = [0.0f64; 9];
        km.iter_mut().zip(k.as_array().iter()).for_each(|(d, s)| *d = *s);
        let (w, h) = (size(width, "width")?, size(height, "height")?);
        let cam = Camera::new(&tm, &km).map_err(to_py_err)?;
        let (rgb, depth) = py.detach(|| render::render_camera(&self.inner, &cam, w, h, max_range)).map_err(to_py_err)?;
        Ok((PyArray1::from_vec(py, rgb).reshape([h, w, 3])?, PyArray1::from_vec(py, depth).reshape([h, w])?))
    }

    /// Render the north-up orthographic view: uint8 `(height, width, 3)`.
    #[pyo3(signature = (x_min, y_max, width, height, resolution))]
    fn render_ortho<'py>(&self, py: Python<'py>, x_min: f64, y_max: f64, width: i64, height: i64, resolution: f64) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let (w, h) = (size(width, "width")?, size(height, "height")?);
        let rgb = py.detach(|| render::render_ortho(&self.inner, x_min, y_max, w, h, resolution)).map_err(to_py_err)?;
        PyArray1::from_vec(py, rgb).reshape([h, w, 3])
    }

    /// Terrain height (m) at each row of `xy` (float64 `(N, 2)`, world metres): float32 `(N,)`.
    fn height_at<'py>(&self, py: Python<'py>, xy: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let a = borrow::<f64, Ix2>(xy, "xy", "(N, 2)")?;
        check_shape("xy", a.shape(), &[None, Some(2)], "(N, 2)")?;
        let v: Vec<f64> = a.as_array().iter().copied().collect();
        let out = py.detach(|| render::heights_at(&self.inner, &v)).map_err(to_py_err)?;
        Ok(PyArray1::from_vec(py, out))
    }

    /// Number of objects in the scene.
    #[getter]
    fn num_objects(&self) -> usize {
        self.inner.objects.len()
    }

    /// World extent of the height raster `(width, height)` in metres (x east, y north).
    #[getter]
    fn extent(&self) -> (f64, f64) {
        self.inner.terrain.extent()
    }

    fn __repr__(&self) -> String {
        let (w, h) = self.inner.terrain.extent();
        format!("Scene(objects={}, extent={w:.1} x {h:.1} m)", self.inner.objects.len())
    }
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyScene>()
}
