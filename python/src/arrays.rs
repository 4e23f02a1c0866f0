//! numpy arrays in and out: panoramas and depth maps checked as the CLI checks its
//! files, and the one-or-a-list calling convention of `predict`.

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyList;

use pano_gpu::io::{DepthMap, RgbImage};

use crate::{py_error, value_error};

/// A panorama from an `H x W x 3` array: uint8 or uint16 (converted as the CLI
/// converts a PNG or JPEG of that depth) or float32 in [0, 1]; 2:1.
pub(crate) fn rgb_of(array: &Bound<'_, PyAny>) -> PyResult<RgbImage> {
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
pub(crate) fn dtype_of(array: &Bound<'_, PyAny>) -> String {
    match array.getattr("dtype") {
        Ok(dtype) => format!("{dtype} array"),
        Err(_) => array
            .get_type()
            .name()
            .map_or_else(|_| "?".into(), |n| n.to_string()),
    }
}

/// A depth map from an `H x W` float array in metres (float32 or float64).
pub(crate) fn depth_of(array: &Bound<'_, PyAny>, what: &str) -> PyResult<DepthMap> {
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
pub(crate) fn dense_depth_of(
    array: &Bound<'_, PyAny>,
    what: &str,
    max_range: f32,
) -> PyResult<DepthMap> {
    let mut map = depth_of(array, what)?;
    map.hold_to_range(max_range, what).map_err(py_error)?;
    Ok(map)
}

pub(crate) fn check_range(max_range: f32) -> PyResult<f32> {
    if max_range.is_finite() && max_range > 0.0 {
        Ok(max_range)
    } else {
        Err(value_error(format!(
            "max_range {max_range}: a positive number of metres"
        )))
    }
}

pub(crate) fn array2<'py>(py: Python<'py>, map: DepthMap) -> Bound<'py, PyArray2<f32>> {
    Array2::from_shape_vec((map.height, map.width), map.metres)
        .expect("a map's size holds its pixels")
        .into_pyarray(py)
}

/// `f` on one array, or on each of a list of them (returning a list).
pub(crate) fn one_or_many<'py>(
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
