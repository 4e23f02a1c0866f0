//! `pano_gpu._native`: the Python module, a thin layer over the pano-gpu library. Each
//! call does what the CLI's command does, step for step, so that its arrays equal the
//! CLI's output files bit for bit; the GIL is released while the library works.

mod arrays;
mod functions;
mod networks;

use std::sync::{Arc, Mutex};

use pyo3::exceptions::{PyException, PyFileNotFoundError, PyValueError};
use pyo3::prelude::*;

use pano_gpu::{Error, Gpu, GpuOptions, Tier};

pyo3::create_exception!(
    _native,
    PanoGpuError,
    PyException,
    "A failure of pano-gpu that is not the caller's input: the GPU, the weights, a file."
);

/// The Python exception for a library error: `ValueError` for input the caller gave
/// (sizes, values), `FileNotFoundError` for a missing file, `PanoGpuError` else; the
/// message is the CLI's.
pub(crate) fn py_error(e: Error) -> PyErr {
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

pub(crate) fn value_error(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}

/// The devices opened so far, by their options: objects asking for the same adapter
/// and tier share one.
static DEVICES: Mutex<Vec<(GpuOptions, Arc<Gpu>)>> = Mutex::new(Vec::new());

/// `adapter`: None (the environment's: `WGPU_ADAPTER_NAME`, `PANO_GPU_TIER`,
/// `CUDA_VISIBLE_DEVICES`), a name fragment, or the index of a discrete GPU.
pub(crate) fn options(
    adapter: Option<&Bound<'_, PyAny>>,
    tier: Option<&str>,
) -> PyResult<GpuOptions> {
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

pub(crate) fn device(py: Python<'_>, options: GpuOptions) -> PyResult<Arc<Gpu>> {
    let mut devices = DEVICES.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((_, gpu)) = devices.iter().find(|(o, _)| *o == options) {
        return Ok(gpu.clone());
    }
    let gpu = Arc::new(py.detach(|| Gpu::new(&options)).map_err(py_error)?);
    devices.push((options, gpu.clone()));
    Ok(gpu)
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
    m.add_class::<networks::Depth>()?;
    m.add_class::<networks::Complete>()?;
    m.add_class::<networks::Layout>()?;
    m.add_class::<networks::Mesh>()?;
    m.add_function(wrap_pyfunction!(functions::read_image, m)?)?;
    m.add_function(wrap_pyfunction!(functions::read_depth, m)?)?;
    m.add_function(wrap_pyfunction!(functions::write_depth, m)?)?;
    m.add_function(wrap_pyfunction!(functions::simulate_lidar, m)?)?;
    m.add_function(wrap_pyfunction!(functions::eval_depth, m)?)?;
    m.add_function(wrap_pyfunction!(functions::convert, m)?)?;
    m.add_function(wrap_pyfunction!(functions::info, m)?)?;
    Ok(())
}
