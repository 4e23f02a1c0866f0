//! The module's functions: files as the CLI reads and writes them, sparse sensors,
//! metrics, conversion and the device's description.

use std::path::PathBuf;

use numpy::{IntoPyArray, PyArray2, PyReadonlyArrayDyn};
use pyo3::exceptions::PyFileExistsError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use pano_gpu::io::{DEFAULT_MAX_RANGE, DepthMap};

use crate::arrays::{array2, check_range, dense_depth_of, depth_of};
use crate::{device, options, py_error, value_error};

/// Reads a panorama as the CLI decodes it: an `H x W x 3` uint8 array (8-bit PNG,
/// JPEG) or uint16 (16-bit PNG).
#[pyfunction]
pub(crate) fn read_image<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyAny>> {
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
pub(crate) fn read_depth<'py>(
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
pub(crate) fn write_depth(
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
pub(crate) fn simulate_lidar<'py>(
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
pub(crate) fn eval_depth<'py>(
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
pub(crate) fn convert<'py>(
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
pub(crate) fn info(
    py: Python<'_>,
    adapter: Option<&Bound<'_, PyAny>>,
    tier: Option<&str>,
) -> PyResult<String> {
    Ok(device(py, options(adapter, tier)?)?.describe())
}
