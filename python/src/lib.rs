//! `pano_gpu._native`: the Python module, a thin layer over the pano-gpu library. Each
//! call does what the CLI's command does, step for step, so that its arrays equal the
//! CLI's output files bit for bit; the GIL is released while the library works.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyException, PyFileExistsError, PyFileNotFoundError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use pano_gpu::geometry::fit::fit_to_depth;
use pano_gpu::geometry::gravity::Tilt;
use pano_gpu::geometry::mesh::TriangleMesh;
use pano_gpu::io::{DEFAULT_MAX_RANGE, DepthMap, RgbImage};
use pano_gpu::{Deep3DLayout, Dpc, Error, Gpu, GpuOptions, SliceNet, Tier, WeightSource, Weights};

pyo3::create_exception!(
    _native,
    PanoGpuError,
    PyException,
    "A failure of pano-gpu that is not the caller's input: the GPU, the weights, a file."
);

/// The Python exception for a library error: `ValueError` for input the caller gave
/// (sizes, values), `FileNotFoundError` for a missing file, `PanoGpuError` else; the
/// message is the CLI's.
fn py_error(e: Error) -> PyErr {
    let message = e.to_string();
    match e {
        Error::Input { .. } | Error::Shape { .. } | Error::TooLarge { .. } => {
            PyValueError::new_err(message)
        }
        Error::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(message)
        }
        _ => PanoGpuError::new_err(message),
    }
}

fn value_error(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}

/// The devices opened so far, by their options: objects asking for the same adapter
/// and tier share one.
static DEVICES: Mutex<Vec<(GpuOptions, Arc<Gpu>)>> = Mutex::new(Vec::new());

/// `adapter`: None (the environment's: `WGPU_ADAPTER_NAME`, `PANO_GPU_TIER`,
/// `CUDA_VISIBLE_DEVICES`), a name fragment, or the index of a discrete GPU.
fn options(adapter: Option<&Bound<'_, PyAny>>, tier: Option<&str>) -> PyResult<GpuOptions> {
    let mut options = GpuOptions::from_env().map_err(py_error)?;
    if let Some(adapter) = adapter {
        if let Ok(n) = adapter.extract::<usize>() {
            options.adapter = None;
            options.gpu = Some(n);
        } else if let Ok(name) = adapter.extract::<String>() {
            options.adapter = Some(name);
        } else {
            return Err(value_error(
                "adapter: a name fragment (e.g. \"llvmpipe\") or a GPU index",
            ));
        }
    }
    if let Some(name) = tier {
        let tier =
            Tier::parse(name).ok_or_else(|| value_error(format!("tier {name:?}: cpu or gpu")))?;
        options.tier = Some(tier);
    }
    Ok(options)
}

fn device(py: Python<'_>, options: GpuOptions) -> PyResult<Arc<Gpu>> {
    let mut devices = DEVICES.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((_, gpu)) = devices.iter().find(|(o, _)| *o == options) {
        return Ok(gpu.clone());
    }
    let gpu = Arc::new(py.detach(|| Gpu::new(&options)).map_err(py_error)?);
    devices.push((options, gpu.clone()));
    Ok(gpu)
}

/// A panorama from an `H x W x 3` array: uint8 or uint16 (converted as the CLI
/// converts a PNG or JPEG of that depth) or float32 in [0, 1]; 2:1.
fn rgb_of(array: &Bound<'_, PyAny>) -> PyResult<RgbImage> {
    let shape_of = |shape: &[usize]| -> PyResult<(u32, u32)> {
        match *shape {
            [h, w, 3] if h > 0 && w > 0 => Ok((w as u32, h as u32)),
            _ => Err(value_error(format!(
                "rgb has shape {shape:?}: an H x W x 3 array"
            ))),
        }
    };
    let pixels = if let Ok(a) = array.extract::<PyReadonlyArrayDyn<'_, u8>>() {
        let (w, h) = shape_of(a.shape())?;
        let raw = a.as_array().iter().copied().collect();
        let img = image::RgbImage::from_raw(w, h, raw).expect("the shape holds it");
        image::DynamicImage::ImageRgb8(img).to_rgb32f()
    } else if let Ok(a) = array.extract::<PyReadonlyArrayDyn<'_, u16>>() {
        let (w, h) = shape_of(a.shape())?;
        let raw = a.as_array().iter().copied().collect();
        let img = image::ImageBuffer::from_raw(w, h, raw).expect("the shape holds it");
        image::DynamicImage::ImageRgb16(img).to_rgb32f()
    } else if let Ok(a) = array.extract::<PyReadonlyArrayDyn<'_, f32>>() {
        let (w, h) = shape_of(a.shape())?;
        if let Some(v) = a.as_array().iter().find(|v| !v.is_finite()) {
            return Err(value_error(format!("rgb holds {v}: colours are finite")));
        }
        let raw = a.as_array().iter().copied().collect();
        image::Rgb32FImage::from_raw(w, h, raw).expect("the shape holds it")
    } else {
        return Err(value_error(format!(
            "rgb is a {}: an H x W x 3 numpy array of uint8, uint16 or float32",
            dtype_of(array)
        )));
    };
    let rgb = RgbImage::from_pixels(pixels);
    rgb.check_equirectangular("rgb".as_ref())
        .map_err(py_error)?;
    Ok(rgb)
}

/// What `array` is, for messages: its dtype, or its Python type.
fn dtype_of(array: &Bound<'_, PyAny>) -> String {
    match array.getattr("dtype") {
        Ok(dtype) => format!("{dtype} array"),
        Err(_) => array
            .get_type()
            .name()
            .map_or_else(|_| "?".into(), |n| n.to_string()),
    }
}

/// A depth map from an `H x W` float array in metres (float32 or float64).
fn depth_of(array: &Bound<'_, PyAny>, what: &str) -> PyResult<DepthMap> {
    let (shape, metres): (Vec<usize>, Vec<f32>) =
        if let Ok(a) = array.extract::<PyReadonlyArrayDyn<'_, f32>>() {
            (a.shape().to_vec(), a.as_array().iter().copied().collect())
        } else if let Ok(a) = array.extract::<PyReadonlyArrayDyn<'_, f64>>() {
            let metres = a.as_array().iter().map(|&d| d as f32).collect();
            (a.shape().to_vec(), metres)
        } else {
            return Err(value_error(format!(
                "{what} is a {}: an H x W numpy array of float32 or float64 metres",
                dtype_of(array)
            )));
        };
    match shape[..] {
        [height, width] if height > 0 && width > 0 => Ok(DepthMap {
            width,
            height,
            metres,
        }),
        _ => Err(value_error(format!(
            "{what} has shape {shape:?}: an H x W array"
        ))),
    }
}

/// A dense map held to the range, as the CLI reads one: every pixel without a valid
/// depth set to 0; a map with none at all is an error.
fn dense_depth_of(array: &Bound<'_, PyAny>, what: &str, max_range: f32) -> PyResult<DepthMap> {
    let mut map = depth_of(array, what)?;
    let invalid = map.keep_valid(max_range);
    if invalid.count() == invalid.pixels {
        return Err(value_error(format!(
            "{what}: no pixel holds a valid depth: {invalid} (check the unit and max_range)"
        )));
    }
    Ok(map)
}

fn check_range(max_range: f32) -> PyResult<f32> {
    if max_range.is_finite() && max_range > 0.0 {
        Ok(max_range)
    } else {
        Err(value_error(format!(
            "max_range {max_range}: a positive number of metres"
        )))
    }
}

fn array2<'py>(py: Python<'py>, map: DepthMap) -> Bound<'py, PyArray2<f32>> {
    Array2::from_shape_vec((map.height, map.width), map.metres)
        .expect("a map's size holds its pixels")
        .into_pyarray(py)
}

/// `f` on one array, or on each of a list of them (returning a list).
fn one_or_many<'py>(
    py: Python<'py>,
    input: &Bound<'py, PyAny>,
    mut f: impl FnMut(&Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    if let Ok(list) = input.cast::<PyList>() {
        let out = PyList::empty(py);
        for item in list.iter() {
            out.append(f(&item)?)?;
        }
        Ok(out.into_any())
    } else {
        f(input)
    }
}

/// SliceNet: an RGB panorama to dense depth in metres.
///
/// `Depth(weights, *, adapter=None, tier=None)` loads the weights (safetensors) once;
/// `adapter` is a name fragment (`"llvmpipe"`) or a discrete GPU's index, `None` the
/// environment's choice (`WGPU_ADAPTER_NAME`, `CUDA_VISIBLE_DEVICES`); `tier` is
/// `"cpu"` or `"gpu"` (default: the adapter's). Objects on the same adapter and tier
/// share one device.
#[pyclass(frozen, module = "pano_gpu")]
struct Depth {
    net: Mutex<SliceNet>,
    size: [usize; 2],
}

#[pymethods]
impl Depth {
    #[new]
    #[pyo3(signature = (weights, *, adapter = None, tier = None))]
    fn new(
        py: Python<'_>,
        weights: PathBuf,
        adapter: Option<&Bound<'_, PyAny>>,
        tier: Option<&str>,
    ) -> PyResult<Self> {
        let gpu = device(py, options(adapter, tier)?)?;
        let net = py
            .detach(|| -> pano_gpu::Result<SliceNet> {
                let w = Weights::load(&weights)?;
                let config = SliceNet::config_of(&w)?;
                SliceNet::new(&gpu, &WeightSource::file(&w), &config, Tilt::default())
            })
            .map_err(py_error)?;
        Ok(Self {
            size: net.size(),
            net: Mutex::new(net),
        })
    }

    /// Depth in metres of `rgb` (an `H x W x 3` uint8, uint16 or float32 array, 2:1,
    /// or a list of them): float32 `H x W` at the input's size (the network's depth
    /// resized back, as `pano-gpu depth --resize-back` writes it), or a list.
    fn predict<'py>(
        &self,
        py: Python<'py>,
        rgb: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        one_or_many(py, rgb, |item| {
            let rgb = rgb_of(item)?;
            let depth = py
                .detach(|| {
                    let net = self.net.lock().unwrap_or_else(|e| e.into_inner());
                    let depth = DepthMap::from_tensor(&net.predict(&rgb.to_tensor(self.size))?);
                    Ok(depth.resized([rgb.height, rgb.width]))
                })
                .map_err(py_error)?;
            Ok(array2(py, depth).into_any())
        })
    }

    /// The network's input size, (H, W).
    #[getter]
    fn size(&self) -> (usize, usize) {
        (self.size[0], self.size[1])
    }

    fn __repr__(&self) -> String {
        format!("Depth(size={:?})", self.size)
    }
}

/// DPC: an RGB panorama and optional sparse depth to dense depth in metres.
///
/// `Complete(weights, *, adapter=None, tier=None)`, as `Depth`.
#[pyclass(frozen, module = "pano_gpu")]
struct Complete {
    net: Mutex<Dpc>,
    size: [usize; 2],
}

#[pymethods]
impl Complete {
    #[new]
    #[pyo3(signature = (weights, *, adapter = None, tier = None))]
    fn new(
        py: Python<'_>,
        weights: PathBuf,
        adapter: Option<&Bound<'_, PyAny>>,
        tier: Option<&str>,
    ) -> PyResult<Self> {
        let gpu = device(py, options(adapter, tier)?)?;
        let net = py
            .detach(|| -> pano_gpu::Result<Dpc> {
                let w = Weights::load(&weights)?;
                let config = Dpc::config_of(&w)?;
                Dpc::new(&gpu, &WeightSource::file(&w), &config, Tilt::default())
            })
            .map_err(py_error)?;
        Ok(Self {
            size: net.size(),
            net: Mutex::new(net),
        })
    }

    /// Depth in metres of `rgb` (as `Depth.predict`, one array) and `sparse`, an
    /// `H x W` float array of metres at the image's size (0 = no sample; a value that is
    /// not finite or beyond `max_range` is refused). With samples and `anchor`, the
    /// depth is anchored to them, as `pano-gpu complete` does. Returns float32 `H x W`
    /// at the input's size (as `--resize-back`).
    #[pyo3(signature = (rgb, sparse = None, anchor = true, max_range = DEFAULT_MAX_RANGE))]
    fn predict<'py>(
        &self,
        py: Python<'py>,
        rgb: &Bound<'py, PyAny>,
        sparse: Option<&Bound<'py, PyAny>>,
        anchor: bool,
        max_range: f32,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let max_range = check_range(max_range)?;
        let rgb = rgb_of(rgb)?;
        let [h, w] = self.size;
        let samples = match sparse {
            Some(sparse) => {
                let map = depth_of(sparse, "sparse")?;
                if (map.width, map.height) != (rgb.width, rgb.height) {
                    return Err(value_error(format!(
                        "the sparse depth is {}x{}, the image {}x{}: they must be registered at the same size",
                        map.width, map.height, rgb.width, rgb.height
                    )));
                }
                Some(
                    map.to_sparse_tensor("sparse".as_ref(), [h, w], max_range)
                        .map_err(py_error)?,
                )
            }
            None => None,
        };
        let depth = py
            .detach(|| -> pano_gpu::Result<DepthMap> {
                let zeros = pano_gpu::HostTensor::zeros(&[1, 1, h, w]);
                let tensor = samples.as_ref().unwrap_or(&zeros);
                let net = self.net.lock().unwrap_or_else(|e| e.into_inner());
                let depth = DepthMap::from_tensor(&net.predict(&rgb.to_tensor([h, w]), tensor)?);
                let depth = match &samples {
                    Some(s) if anchor => {
                        pano_gpu::sparse::anchor::anchor(&depth, &DepthMap::from_tensor(s))?
                    }
                    _ => depth,
                };
                Ok(depth.resized([rgb.height, rgb.width]))
            })
            .map_err(py_error)?;
        Ok(array2(py, depth))
    }

    /// The network's input size, (H, W).
    #[getter]
    fn size(&self) -> (usize, usize) {
        (self.size[0], self.size[1])
    }

    fn __repr__(&self) -> String {
        format!("Complete(size={:?})", self.size)
    }
}

/// A closed room mesh: `vertices` (float32 `N x 3`, metres, camera at the origin, Z
/// up) and `faces` (int32 `M x 3`). Unpacks as `vertices, faces = mesh`.
#[pyclass(frozen, module = "pano_gpu")]
struct Mesh {
    mesh: TriangleMesh,
}

#[pymethods]
impl Mesh {
    /// float32 `N x 3`, metres, camera at the origin, Z up.
    #[getter]
    fn vertices<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        let flat: Vec<f32> = self.mesh.verts.iter().flatten().copied().collect();
        Array2::from_shape_vec((self.mesh.verts.len(), 3), flat)
            .expect("three per vertex")
            .into_pyarray(py)
    }

    /// int32 `M x 3`, indices into `vertices`.
    #[getter]
    fn faces<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i32>> {
        let flat: Vec<i32> = self
            .mesh
            .faces
            .iter()
            .flatten()
            .map(|&i| i as i32)
            .collect();
        Array2::from_shape_vec((self.mesh.faces.len(), 3), flat)
            .expect("three per face")
            .into_pyarray(py)
    }

    /// Writes the mesh as `pano-gpu layout -o` does, by extension: `.obj`, `.ply` or
    /// `.glb`; `axes` is `network` (default), `y-up` or `z-up-x-forward`. An existing
    /// file is replaced only with `overwrite`.
    #[pyo3(signature = (path, *, axes = "network", overwrite = false))]
    fn save(&self, py: Python<'_>, path: PathBuf, axes: &str, overwrite: bool) -> PyResult<()> {
        let axes = pano_gpu::geometry::Axes::parse(axes).ok_or_else(|| {
            value_error(format!("axes {axes:?}: network, y-up or z-up-x-forward"))
        })?;
        let kind = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        if !matches!(kind.as_deref(), Some("obj" | "ply" | "glb")) {
            return Err(value_error(format!(
                "{}: a mesh is written as .obj, .ply or .glb",
                path.display()
            )));
        }
        if path.exists() && !overwrite {
            return Err(PyFileExistsError::new_err(format!(
                "{} exists (pass overwrite=True to replace it)",
                path.display()
            )));
        }
        py.detach(|| self.mesh.write(&path, axes)).map_err(py_error)
    }

    fn __iter__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let pair = (self.vertices(py), self.faces(py)).into_pyobject(py)?;
        pair.try_iter().map(Bound::into_any)
    }

    fn __len__(&self) -> usize {
        2
    }

    fn __repr__(&self) -> String {
        format!(
            "Mesh({} vertices, {} faces)",
            self.mesh.verts.len(),
            self.mesh.faces.len()
        )
    }
}

/// Deep3DLayout: an RGB panorama to a closed room mesh.
///
/// `Layout(weights, *, depth_weights=None, adapter=None, tier=None)`: with
/// `depth_weights` (SliceNet's), every mesh is fitted to the depth they predict from
/// the same panorama, as `pano-gpu layout --depth-weights` does.
#[pyclass(frozen, module = "pano_gpu")]
struct Layout {
    net: Mutex<Deep3DLayout>,
    depth_net: Option<Mutex<SliceNet>>,
    size: [usize; 2],
}

#[pymethods]
impl Layout {
    #[new]
    #[pyo3(signature = (weights, *, depth_weights = None, adapter = None, tier = None))]
    fn new(
        py: Python<'_>,
        weights: PathBuf,
        depth_weights: Option<PathBuf>,
        adapter: Option<&Bound<'_, PyAny>>,
        tier: Option<&str>,
    ) -> PyResult<Self> {
        let gpu = device(py, options(adapter, tier)?)?;
        let (net, depth_net) = py
            .detach(|| -> pano_gpu::Result<_> {
                let w = Weights::load(&weights)?;
                let config = Deep3DLayout::config_of(&w)?;
                let net =
                    Deep3DLayout::new(&gpu, &WeightSource::file(&w), &config, Tilt::default())?;
                let depth_net = match &depth_weights {
                    Some(path) => {
                        let w = Weights::load(path)?;
                        let config = SliceNet::config_of(&w)?;
                        Some(SliceNet::new(
                            &gpu,
                            &WeightSource::file(&w),
                            &config,
                            Tilt::default(),
                        )?)
                    }
                    None => None,
                };
                Ok((net, depth_net))
            })
            .map_err(py_error)?;
        Ok(Self {
            size: net.size(),
            net: Mutex::new(net),
            depth_net: depth_net.map(Mutex::new),
        })
    }

    /// The room mesh of `rgb` (as `Depth.predict`, one array): a `Mesh`. With `depth`
    /// (an `H x W` float array of metres of the same view, 2:1; pixels without a valid
    /// depth, see `max_range`, count as unknown), or with the object's
    /// `depth_weights`, the mesh is fitted to that depth, as `pano-gpu layout --depth`.
    #[pyo3(signature = (rgb, depth = None, max_range = DEFAULT_MAX_RANGE))]
    fn predict(
        &self,
        py: Python<'_>,
        rgb: &Bound<'_, PyAny>,
        depth: Option<&Bound<'_, PyAny>>,
        max_range: f32,
    ) -> PyResult<Mesh> {
        let max_range = check_range(max_range)?;
        let rgb = rgb_of(rgb)?;
        if depth.is_some() && self.depth_net.is_some() {
            return Err(value_error(
                "depth given to a Layout with depth_weights: fit to one or the other",
            ));
        }
        let given = match depth {
            Some(depth) => {
                let map = dense_depth_of(depth, "depth", max_range)?;
                if map.width != 2 * map.height {
                    return Err(value_error(format!(
                        "the depth map is {}x{}, not an equirectangular 2:1 map",
                        map.width, map.height
                    )));
                }
                Some(map)
            }
            None => None,
        };
        let mesh = py
            .detach(|| -> pano_gpu::Result<TriangleMesh> {
                let net = self.net.lock().unwrap_or_else(|e| e.into_inner());
                let mesh = net.predict(&rgb.to_tensor(self.size))?;
                closed(&mesh, "the predicted mesh")?;
                let depth = match &self.depth_net {
                    Some(d) => {
                        let d = d.lock().unwrap_or_else(|e| e.into_inner());
                        Some(DepthMap::from_tensor(&d.predict(&rgb.to_tensor(d.size()))?))
                    }
                    None => given,
                };
                match depth {
                    Some(d) => {
                        let fitted = fit_to_depth(&mesh, &d.metres, d.width)?;
                        closed(&fitted, "the mesh fitted to the depth")?;
                        Ok(fitted)
                    }
                    None => Ok(mesh),
                }
            })
            .map_err(py_error)?;
        Ok(Mesh { mesh })
    }

    /// The network's input size, (H, W).
    #[getter]
    fn size(&self) -> (usize, usize) {
        (self.size[0], self.size[1])
    }

    fn __repr__(&self) -> String {
        format!(
            "Layout(size={:?}, fitted to depth: {})",
            self.size,
            self.depth_net.is_some()
        )
    }
}

/// An error unless `mesh` is a closed surface (the CLI writes nothing then either).
fn closed(mesh: &TriangleMesh, what: &str) -> pano_gpu::Result<()> {
    match mesh.closedness_problem() {
        Some(problem) => Err(Error::Gpu(format!(
            "{what} is not a closed surface: {problem}"
        ))),
        None => Ok(()),
    }
}

/// Reads a panorama as the CLI decodes it: an `H x W x 3` uint8 array (8-bit PNG,
/// JPEG) or uint16 (16-bit PNG).
#[pyfunction]
fn read_image<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyAny>> {
    let img = py
        .detach(|| pano_gpu::io::decode_image(&path, "image"))
        .map_err(py_error)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    Ok(match img {
        image::DynamicImage::ImageRgb16(_)
        | image::DynamicImage::ImageRgba16(_)
        | image::DynamicImage::ImageLuma16(_)
        | image::DynamicImage::ImageLumaA16(_) => {
            numpy::ndarray::Array3::from_shape_vec((h, w, 3), img.into_rgb16().into_raw())
                .expect("three per pixel")
                .into_pyarray(py)
                .into_any()
        }
        other => numpy::ndarray::Array3::from_shape_vec((h, w, 3), other.into_rgb8().into_raw())
            .expect("three per pixel")
            .into_pyarray(py)
            .into_any(),
    })
}

/// The `unit` of a 16-bit depth PNG (`mm`, `cm`, `m`, metres per step, `matterport`,
/// `stanford`, `structured3d`).
fn png_unit(unit: &str) -> PyResult<pano_gpu::io::PngDepth> {
    pano_gpu::io::PngDepth::parse(unit).ok_or_else(|| {
        value_error(format!(
            "unit {unit:?}: use mm, cm, m, a positive number of metres per step, matterport, stanford or structured3d"
        ))
    })
}

/// Reads a depth map as the CLI does: a float EXR in metres (channel Y, Z, depth or R,
/// else the first) or a 16-bit grey PNG in `unit` (0, and the unit's own marker, read
/// as 0). Returns float32 `H x W` as the file holds it: "no depth" markers such as
/// 1e10 stay; the functions that take a map hold it to their `max_range`.
#[pyfunction]
#[pyo3(signature = (path, *, unit = "mm"))]
fn read_depth<'py>(
    py: Python<'py>,
    path: PathBuf,
    unit: &str,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let unit = png_unit(unit)?;
    let map = py
        .detach(|| DepthMap::read(&path, unit))
        .map_err(py_error)?;
    Ok(array2(py, map))
}

/// Writes `depth` (an `H x W` float array of metres) by extension, as the CLI's `-o`:
/// `.exr` (float, channel Y) or `.png` (16-bit, `unit`). An existing file is replaced
/// only with `overwrite`.
#[pyfunction]
#[pyo3(signature = (path, depth, *, unit = "mm", overwrite = false))]
fn write_depth(
    py: Python<'_>,
    path: PathBuf,
    depth: &Bound<'_, PyAny>,
    unit: &str,
    overwrite: bool,
) -> PyResult<()> {
    let unit = png_unit(unit)?;
    let map = depth_of(depth, "depth")?;
    if path.exists() && !overwrite {
        return Err(PyFileExistsError::new_err(format!(
            "{} exists (pass overwrite=True to replace it)",
            path.display()
        )));
    }
    let kind = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    py.detach(|| match kind.as_deref() {
        Some("exr") => Ok(map.write_exr(&path)),
        Some("png") => Ok(map.write_png16(&path, unit)),
        _ => Err(value_error(format!(
            "{}: a depth map is written as .exr or .png",
            path.display()
        ))),
    })?
    .map_err(py_error)
}

/// Sparse depth as a spinning LiDAR head at the camera (or offset by `x`, `y`, `z`
/// metres) would return it from `depth` (an `H x W` float array of metres, as
/// `pano-gpu simulate --lidar`; pixels without a valid depth, see `max_range`, return
/// nothing): float32 `H x W`, 0 where there is no return.
#[pyfunction]
#[pyo3(signature = (depth, *, beams = 16, vfov = 30.0, step = 0.2, yaw = 0.0, pitch = 0.0,
    roll = 0.0, noise = 0.0, range = DEFAULT_MAX_RANGE, x = 0.0, y = 0.0, z = 0.0, seed = 0,
    max_range = DEFAULT_MAX_RANGE))]
#[allow(clippy::too_many_arguments)]
fn simulate_lidar<'py>(
    py: Python<'py>,
    depth: &Bound<'py, PyAny>,
    beams: usize,
    vfov: f32,
    step: f32,
    yaw: f32,
    pitch: f32,
    roll: f32,
    noise: f32,
    range: f32,
    x: f32,
    y: f32,
    z: f32,
    seed: u64,
    max_range: f32,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let dense = dense_depth_of(depth, "depth", check_range(max_range)?)?;
    if step.is_nan() || step <= 0.0 {
        return Err(value_error("step must be positive"));
    }
    if range.is_nan() || range <= 0.0 {
        return Err(value_error("range must be positive"));
    }
    let head = pano_gpu::sparse::LidarHead {
        beams,
        vfov_deg: vfov,
        azimuth_step_deg: step,
        yaw_deg: yaw,
        pitch_deg: pitch,
        roll_deg: roll,
        noise_m: noise,
        range_m: range,
        position: glam::Vec3::new(x, y, z),
    };
    let sparse = py
        .detach(|| pano_gpu::sparse::lidar(pano_gpu::sparse::Room::Depth(&dense), &[head], seed))
        .map_err(py_error)?;
    Ok(array2(py, sparse))
}

/// Depth metrics of `pred` against `gt` (both `H x W` float arrays of metres), as
/// `pano-gpu eval depth` computes them: a dict of `mae`, `mse`, `rmse`, `rmse_log`,
/// `abs_rel`, `sq_rel`, `delta1`-`delta3`, `ssim` (standard protocol), or the SliceNet
/// paper's (`protocol="slicenet"`). Ground truth without a valid depth (see
/// `max_range`), beyond `max_depth`, or where `mask` (a bool array) is false is left
/// out; a prediction of another size with the same aspect is resized to the truth's.
#[pyfunction]
#[pyo3(signature = (pred, gt, *, protocol = "standard", max_depth = None,
    max_range = DEFAULT_MAX_RANGE, mask = None))]
fn eval_depth<'py>(
    py: Python<'py>,
    pred: &Bound<'py, PyAny>,
    gt: &Bound<'py, PyAny>,
    protocol: &str,
    max_depth: Option<f32>,
    max_range: f32,
    mask: Option<PyReadonlyArrayDyn<'py, bool>>,
) -> PyResult<Bound<'py, PyDict>> {
    let protocol = pano_gpu::metrics::Protocol::parse(protocol)
        .ok_or_else(|| value_error(format!("protocol {protocol:?}: standard or slicenet")))?;
    let truth = dense_depth_of(gt, "gt", check_range(max_range)?)?;
    let mut prediction = depth_of(pred, "pred")?;
    if (prediction.width, prediction.height) != (truth.width, truth.height)
        && prediction.width * truth.height == truth.width * prediction.height
    {
        prediction = prediction.resized([truth.height, truth.width]);
    }
    let mask = mask.map(|m| m.as_array().iter().copied().collect());
    let validity = pano_gpu::metrics::Validity { max_depth, mask };
    let metrics = py
        .detach(|| pano_gpu::metrics::depth_metrics(&prediction, &truth, protocol, &validity))
        .map_err(py_error)?;
    let out = PyDict::new(py);
    for (name, value) in metrics {
        out.set_item(name, value)?;
    }
    Ok(out)
}

/// Converts a PyTorch checkpoint (`.pth`, read without running its pickle) to the
/// safetensors the predictors load, as `pano-gpu convert`: every tensor checked
/// against the model it belongs to; `half` stores float16. An existing `output` is
/// replaced only with `overwrite`. Returns a dict: `model`, `tensors`, `parameters`,
/// `dropped` (entries that are not weights).
#[pyfunction]
#[pyo3(signature = (checkpoint, output, *, half = false, overwrite = false))]
fn convert<'py>(
    py: Python<'py>,
    checkpoint: PathBuf,
    output: PathBuf,
    half: bool,
    overwrite: bool,
) -> PyResult<Bound<'py, PyDict>> {
    if output.exists() && !overwrite {
        return Err(PyFileExistsError::new_err(format!(
            "{} exists (pass overwrite=True to replace it)",
            output.display()
        )));
    }
    if let (Ok(out), Ok(input)) = (output.canonicalize(), checkpoint.canonicalize())
        && out == input
    {
        return Err(value_error(format!(
            "{}: the output would replace the checkpoint",
            output.display()
        )));
    }
    let storage = if half {
        pano_gpu::checkpoint::Storage::F16
    } else {
        pano_gpu::checkpoint::Storage::F32
    };
    let c = py
        .detach(|| pano_gpu::checkpoint::convert(&checkpoint, &output, storage))
        .map_err(py_error)?;
    let out = PyDict::new(py);
    out.set_item("model", c.identity.describe())?;
    out.set_item("tensors", c.tensors)?;
    out.set_item("parameters", c.parameters)?;
    out.set_item("dropped", c.dropped.clone())?;
    Ok(out)
}

/// The adapter, backend, driver, kernel tier and limits of the device `adapter` and
/// `tier` choose (as for `Depth`), as `pano-gpu info` prints them.
#[pyfunction]
#[pyo3(signature = (*, adapter = None, tier = None))]
fn info(
    py: Python<'_>,
    adapter: Option<&Bound<'_, PyAny>>,
    tier: Option<&str>,
) -> PyResult<String> {
    Ok(device(py, options(adapter, tier)?)?.describe())
}

/// Indoor 360° panoramas to depth and room layout on any GPU wgpu reaches (and on
/// lavapipe without one): SliceNet (`Depth`), DPC (`Complete`), Deep3DLayout
/// (`Layout`), sparse sensors (`simulate_lidar`), metrics (`eval_depth`) and checkpoint
/// conversion (`convert`).
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // SAFETY: it writes the environment only on a machine without a desktop session,
    // at import, under the GIL and before the library starts any thread of its own.
    unsafe { pano_gpu::gpu::quiet_headless_vulkan() };
    m.add("PanoGpuError", m.py().get_type::<PanoGpuError>())?;
    m.add_class::<Depth>()?;
    m.add_class::<Complete>()?;
    m.add_class::<Layout>()?;
    m.add_class::<Mesh>()?;
    m.add_function(wrap_pyfunction!(read_image, m)?)?;
    m.add_function(wrap_pyfunction!(read_depth, m)?)?;
    m.add_function(wrap_pyfunction!(write_depth, m)?)?;
    m.add_function(wrap_pyfunction!(simulate_lidar, m)?)?;
    m.add_function(wrap_pyfunction!(eval_depth, m)?)?;
    m.add_function(wrap_pyfunction!(convert, m)?)?;
    m.add_function(wrap_pyfunction!(info, m)?)?;
    Ok(())
}
