//! The networks as Python classes: `Depth`, `Complete`, `Layout` and the `Mesh` it
//! returns, each running what its CLI command runs.

use std::path::PathBuf;
use std::sync::Mutex;

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2};
use pyo3::exceptions::PyFileExistsError;
use pyo3::prelude::*;

use pano_gpu::geometry::fit::fit_to_depth;
use pano_gpu::geometry::mesh::TriangleMesh;
use pano_gpu::io::{DEFAULT_MAX_RANGE, DepthMap};
use pano_gpu::{Deep3DLayout, Dpc, Error, SliceNet};

use crate::arrays::{array2, check_range, dense_depth_of, depth_of, one_or_many, rgb_of};
use crate::{device, options, py_error, value_error};

/// SliceNet: an RGB panorama to dense depth in metres.
///
/// `Depth(weights, *, adapter=None, tier=None)` loads the weights (safetensors) once;
/// `adapter` is a name fragment (`"llvmpipe"`) or a discrete GPU's index, `None` the
/// environment's choice (`WGPU_ADAPTER_NAME`, `CUDA_VISIBLE_DEVICES`); `tier` is
/// `"cpu"` or `"gpu"` (default: the adapter's). Objects on the same adapter and tier
/// share one device.
#[pyclass(frozen, module = "pano_gpu")]
pub(crate) struct Depth {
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
            .detach(|| SliceNet::load(&gpu, &weights))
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
pub(crate) struct Complete {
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
        let net = py.detach(|| Dpc::load(&gpu, &weights)).map_err(py_error)?;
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
pub(crate) struct Mesh {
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
pub(crate) struct Layout {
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
                let net = Deep3DLayout::load(&gpu, &weights)?;
                let depth_net = match &depth_weights {
                    Some(path) => Some(SliceNet::load(&gpu, path)?),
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
