//! Images in; depth maps (EXR, 16-bit PNG), previews, point clouds and meshes out.

pub mod mesh;
pub mod naming;

use std::path::Path;

use image::imageops::FilterType;

use crate::error::{Error, Result};
use crate::geometry::{Axes, pixel_ray};
use crate::tensor::HostTensor;

fn io_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Input {
        name: path.display().to_string(),
        message: e.to_string(),
    }
}

/// The most pixels an image or EXR may claim (a 16384x8192 panorama); larger claims
/// are refused from the header, before anything is allocated for the pixels.
pub const MAX_PIXELS: u64 = 16384 * 8192;

/// The most channels an EXR layer may claim (depth maps have one; RGBA plus depth five).
const MAX_EXR_CHANNELS: usize = 16;

fn check_pixels(path: &Path, width: u64, height: u64) -> Result<()> {
    if width.saturating_mul(height) > MAX_PIXELS {
        return Err(io_error(
            path,
            format!(
                "claims {width}x{height} pixels; pano-gpu reads images of at most {MAX_PIXELS} pixels (16384x8192)"
            ),
        ));
    }
    Ok(())
}

/// Decodes a PNG or JPEG (`what` names it in errors) after checking the size its
/// header claims against [`MAX_PIXELS`].
pub fn decode_image(path: &Path, what: &str) -> Result<image::DynamicImage> {
    use image::ImageDecoder;
    let cannot = |e: image::ImageError| io_error(path, format!("cannot decode the {what}: {e}"));
    let mut reader = image::ImageReader::open(path)
        .map_err(|e| io_error(path, e))?
        .with_guessed_format()
        .map_err(|e| io_error(path, e))?;
    let mut limits = image::Limits::default();
    // The pixel check below bounds the decoded image; this bounds the decoder's own
    // buffers (16 bits x 4 channels of the largest image).
    limits.max_alloc = Some(MAX_PIXELS * 8);
    reader.limits(limits);
    let decoder = reader.into_decoder().map_err(cannot)?;
    let (width, height) = decoder.dimensions();
    check_pixels(path, width.into(), height.into())?;
    image::DynamicImage::from_decoder(decoder).map_err(cannot)
}

/// A failure to write `path` (an output, not an input).
fn write_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Io {
        path: path.display().to_string(),
        source: std::io::Error::other(e.to_string()),
    }
}

/// `bytes` to `path` through [`write_atomically`].
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomically(path, |temp| {
        std::fs::write(temp, bytes).map_err(|e| write_error(path, e))
    })
}

/// Encodes `image` by the extension of `path` through [`write_atomically`].
pub fn write_image<P, C>(path: &Path, image: &image::ImageBuffer<P, C>) -> Result<()>
where
    P: image::Pixel + image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    write_atomically(path, |temp| {
        image.save(temp).map_err(|e| write_error(path, e))
    })
}

/// Writes `path` by `write` into a temporary file beside it (`.NAME.partial-PID-N.EXT`,
/// unique per call, keeping the extension that encoders go by), synced, given the
/// permissions of the file it replaces, then renamed over `path`: a
/// run killed midway leaves no half-written file under the requested name, and a file
/// already there stays whole until its replacement is complete. On failure the
/// temporary file is removed.
pub fn write_atomically(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    // A link is followed, so the rename replaces its target, not the link; a device or
    // a pipe (`/dev/stdout`) is written in place, as nothing can be renamed over it.
    let is_link = std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink());
    let resolved = if is_link {
        std::fs::canonicalize(path).ok()
    } else {
        None
    };
    let path = resolved.as_deref().unwrap_or(path);
    if path.exists() && !path.is_file() {
        return write(path);
    }
    let name = path
        .file_name()
        .ok_or_else(|| io_error(path, "not a file name"))?;
    let stem = Path::new(name).file_stem().unwrap_or(name);
    let mut temp = std::ffi::OsString::from(".");
    temp.push(stem);
    static CALLS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    temp.push(format!(".partial-{}-{call}", std::process::id()));
    if let Some(ext) = path.extension() {
        temp.push(".");
        temp.push(ext);
    }
    let temp = path.with_file_name(temp);
    let written = write(&temp).and_then(|()| {
        let io = |source| Error::Io {
            path: path.display().to_string(),
            source,
        };
        // Opened for writing: Windows flushes only handles that may write.
        let file = std::fs::OpenOptions::new()
            .write(true)
            .open(&temp)
            .map_err(io)?;
        file.sync_all().map_err(io)?;
        if let Ok(old) = std::fs::metadata(path) {
            file.set_permissions(old.permissions()).map_err(io)?;
        }
        drop(file);
        std::fs::rename(&temp, path).map_err(io)
    });
    if written.is_err() {
        let _ = std::fs::remove_file(&temp);
    }
    written
}

/// An RGB image as floats in [0, 1], any bit depth the file has (8 or 16 bits).
pub struct RgbImage {
    pub width: usize,
    pub height: usize,
    /// Row-major RGB triples.
    pixels: image::Rgb32FImage,
}

impl RgbImage {
    /// Decodes a PNG or JPEG; a missing, unreadable or corrupt file is an error naming it.
    pub fn read(path: &Path) -> Result<Self> {
        let img = decode_image(path, "image")?;
        Ok(Self::from_pixels(img.to_rgb32f()))
    }

    /// An image from decoded pixels.
    pub fn from_pixels(pixels: image::Rgb32FImage) -> Self {
        Self {
            width: pixels.width() as usize,
            height: pixels.height() as usize,
            pixels,
        }
    }

    /// Checks the 2:1 aspect of an equirectangular panorama.
    pub fn check_equirectangular(&self, path: &Path) -> Result<()> {
        if self.width != 2 * self.height {
            return Err(io_error(
                path,
                format!(
                    "is {}x{}, not a 2:1 equirectangular panorama (pass --any-aspect to resize it anyway)",
                    self.width, self.height
                ),
            ));
        }
        Ok(())
    }

    /// Bicubic resize to `[h, w]` (as the authors' PIL bicubic) into `[1, 3, h, w]`.
    pub fn to_tensor(&self, [h, w]: [usize; 2]) -> HostTensor {
        let resized = if (self.height, self.width) == (h, w) {
            self.pixels.clone()
        } else {
            image::imageops::resize(&self.pixels, w as u32, h as u32, FilterType::CatmullRom)
        };
        let mut data = vec![0.0; 3 * h * w];
        for (i, p) in resized.pixels().enumerate() {
            for c in 0..3 {
                data[c * h * w + i] = p.0[c].clamp(0.0, 1.0);
            }
        }
        HostTensor::new(&[1, 3, h, w], data)
    }

    /// Luma (Rec. 601 weights) in [0, 1], row-major.
    pub fn luminance(&self) -> Vec<f32> {
        self.pixels
            .pixels()
            .map(|p| (0.299 * p.0[0] + 0.587 * p.0[1] + 0.114 * p.0[2]).clamp(0.0, 1.0))
            .collect()
    }

    /// The colour of pixel (x, y) of an image resized to `[h, w]` (for point clouds).
    pub fn rgb8_at(&self, x: usize, y: usize, [h, w]: [usize; 2]) -> [u8; 3] {
        let sx = (x * self.width / w).min(self.width - 1) as u32;
        let sy = (y * self.height / h).min(self.height - 1) as u32;
        self.pixels
            .get_pixel(sx, sy)
            .0
            .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
    }
}

/// How a 16-bit grey PNG holds depth: metres per step, and the value that marks "no
/// reading" besides 0 (the datasets' conventions).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PngDepth {
    pub metres_per_step: f32,
    pub invalid: Option<u16>,
}

impl PngDepth {
    pub const MILLIMETRES: PngDepth = PngDepth {
        metres_per_step: 0.001,
        invalid: None,
    };

    /// `mm`, `cm`, `m`, a positive number of metres per step, or a dataset:
    /// `matterport` (1/4000 m), `stanford` (Stanford2D3D: 1/512 m, 65535 = none),
    /// `structured3d` (mm). 0 is "no reading" in all of them.
    pub fn parse(name: &str) -> Option<Self> {
        let unit = |metres_per_step| PngDepth {
            metres_per_step,
            invalid: None,
        };
        match name {
            "mm" | "structured3d" => Some(Self::MILLIMETRES),
            "cm" => Some(unit(0.01)),
            "m" => Some(unit(1.0)),
            "matterport" => Some(unit(0.00025)),
            "stanford" => Some(PngDepth {
                metres_per_step: 1.0 / 512.0,
                invalid: Some(u16::MAX),
            }),
            other => other
                .parse::<f32>()
                .ok()
                .filter(|u| u.is_finite() && *u > 0.0)
                .map(unit),
        }
    }

    fn metres(self, v: u16) -> f32 {
        if Some(v) == self.invalid {
            0.0
        } else {
            f32::from(v) * self.metres_per_step
        }
    }
}

/// The farthest a dense depth map's pixel is read as depth by default, metres: beyond
/// any room, and below the huge values datasets write for "no depth" (3D60 and Pano3D
/// write 1e10).
pub const DEFAULT_MAX_RANGE: f32 = 100.0;

/// Whether `d` is a depth: finite, above zero and at most `max_range` metres. Every
/// reader of a dense map holds its pixels to this; the rest is "no depth".
pub fn is_valid_depth(d: f32, max_range: f32) -> bool {
    d.is_finite() && d > 0.0 && d <= max_range
}

/// The pixels of a depth map that held no valid depth ([`is_valid_depth`]), by what
/// they held.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct InvalidDepth {
    /// The pixels of the map, valid or not.
    pub pixels: usize,
    /// 0 or below: every dataset's "no reading" (a PNG unit's own marker, such as
    /// Stanford2D3D's 65535, reads as 0).
    pub not_positive: usize,
    /// NaN or infinite.
    pub not_finite: usize,
    /// Beyond the maximum range (markers such as 1e10).
    pub beyond_range: usize,
    /// The maximum range they were held to, metres.
    pub max_range: f32,
}

impl InvalidDepth {
    /// How many pixels held no valid depth.
    pub fn count(&self) -> usize {
        self.not_positive + self.not_finite + self.beyond_range
    }

    /// Their share of the map's pixels, in [0, 1].
    pub fn share(&self) -> f64 {
        self.count() as f64 / self.pixels.max(1) as f64
    }
}

impl std::fmt::Display for InvalidDepth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} of {} pixels ({:.2}%) hold no valid depth ({} at 0 or below, {} not finite, {} beyond {} m)",
            self.count(),
            self.pixels,
            100.0 * self.share(),
            self.not_positive,
            self.not_finite,
            self.beyond_range,
            self.max_range
        )
    }
}

/// A depth map in metres, row-major `[height, width]`.
#[derive(Clone, Debug)]
pub struct DepthMap {
    pub width: usize,
    pub height: usize,
    pub metres: Vec<f32>,
}

impl DepthMap {
    /// The range map of `scene` seen from the origin (the camera), `width` x `height`.
    pub fn of_scene(scene: &crate::geometry::raycast::Scene, width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            metres: scene.ranges(width, height),
        }
    }

    pub fn from_tensor(t: &HostTensor) -> Self {
        let [h, w] = [t.shape[t.shape.len() - 2], t.shape[t.shape.len() - 1]];
        Self {
            width: w,
            height: h,
            metres: t.data.clone(),
        }
    }

    /// Sets every pixel without a valid depth ([`is_valid_depth`]) to 0, "no depth", and
    /// says what they held.
    pub fn keep_valid(&mut self, max_range: f32) -> InvalidDepth {
        let mut invalid = InvalidDepth {
            pixels: self.metres.len(),
            max_range,
            ..Default::default()
        };
        for d in &mut self.metres {
            if is_valid_depth(*d, max_range) {
                continue;
            }
            if !d.is_finite() {
                invalid.not_finite += 1;
            } else if *d <= 0.0 {
                invalid.not_positive += 1;
            } else {
                invalid.beyond_range += 1;
            }
            *d = 0.0;
        }
        invalid
    }

    /// Bilinear resize (e.g. back to the input's size), as `F.interpolate(..,
    /// mode="bilinear", align_corners=False)` but circular along the width (longitude
    /// wraps). Written out rather than `image::imageops::resize`, which clamps float
    /// pixels to [0, 1]: depths beyond 1 m came back as 1 m.
    pub fn resized(&self, [h, w]: [usize; 2]) -> Self {
        let (sw, sh) = (self.width, self.height);
        // Source coordinate of output index i along an axis of n -> m samples.
        let source = |i: usize, n: usize, m: usize| (i as f64 + 0.5) * n as f64 / m as f64 - 0.5;
        let columns: Vec<(usize, usize, f32)> = (0..w)
            .map(|x| {
                let u = source(x, sw, w);
                let x0 = u.floor();
                let left = (x0 as isize).rem_euclid(sw as isize) as usize;
                (left, (left + 1) % sw, (u - x0) as f32)
            })
            .collect();
        let mut metres = Vec::with_capacity(h * w);
        for y in 0..h {
            let v = source(y, sh, h).clamp(0.0, (sh - 1) as f64);
            let y0 = v.floor() as usize;
            let (y1, fy) = ((y0 + 1).min(sh - 1), (v - y0 as f64) as f32);
            let (top, bottom) = (&self.metres[y0 * sw..][..sw], &self.metres[y1 * sw..][..sw]);
            for &(x0, x1, fx) in &columns {
                let upper = top[x0] + (top[x1] - top[x0]) * fx;
                let lower = bottom[x0] + (bottom[x1] - bottom[x0]) * fx;
                metres.push(upper + (lower - upper) * fy);
            }
        }
        Self {
            width: w,
            height: h,
            metres,
        }
    }

    /// Reads a depth map by extension: float EXR in metres, or a 16-bit grey PNG
    /// encoded as `png` says (0 = no reading). An 8-bit PNG is refused: it cannot hold
    /// metric depth, and widening it would scale it silently.
    pub fn read(path: &Path, png: PngDepth) -> Result<Self> {
        let is_exr = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("exr"));
        if is_exr {
            return Self::read_exr(path);
        }
        let img = decode_image(path, "depth image")?;
        if !matches!(img.color(), image::ColorType::L16 | image::ColorType::La16) {
            return Err(io_error(
                path,
                format!(
                    "is a {:?} image: a depth PNG must be 16-bit grey",
                    img.color()
                ),
            ));
        }
        let grey = img.into_luma16();
        Ok(Self {
            width: grey.width() as usize,
            height: grey.height() as usize,
            metres: grey.as_raw().iter().map(|&v| png.metres(v)).collect(),
        })
    }

    /// Sparse depth resized to `[h, w]` so that samples stay samples, as `[1, 1, h, w]`:
    /// every sample goes to the cell that holds its centre and, where several land in
    /// one cell, the one nearest the cell's centre is kept (a cell never mixes depths
    /// from either side of an edge, and shrinking a map by 2 keeps a sample in each cell
    /// that had one, not only those on even pixels). A sparse map holds depths or 0, so
    /// a value that is not finite, negative or beyond `max_range` is an error naming
    /// how many there are, the first and the largest: anchoring would carry a "no
    /// depth" marker such as 1e10 into the output.
    pub fn to_sparse_tensor(
        &self,
        path: &Path,
        [h, w]: [usize; 2],
        max_range: f32,
    ) -> Result<HostTensor> {
        let bad = |d: f32| d != 0.0 && !is_valid_depth(d, max_range);
        if let Some(i) = self.metres.iter().position(|&d| bad(d)) {
            let count =
                |test: &dyn Fn(f32) -> bool| self.metres.iter().filter(|&&d| test(d)).count();
            let kinds = [
                (count(&|d| !d.is_finite()), "not finite"),
                (count(&|d| d < 0.0), "negative"),
                (
                    count(&|d| d.is_finite() && d > max_range),
                    "beyond the maximum range",
                ),
            ];
            let largest = self
                .metres
                .iter()
                .copied()
                .filter(|d| d.is_finite())
                .fold(0.0f32, f32::max);
            let listed: Vec<String> = kinds
                .iter()
                .filter(|(n, _)| *n > 0)
                .map(|(n, what)| format!("{n} {what}"))
                .collect();
            return Err(io_error(
                path,
                format!(
                    "has {} samples that are not depths within {max_range} m ({}; first at x={}, y={}: {}; the largest finite {largest} m): \
                     use 0 for no sample, or --max-range for a longer range",
                    count(&bad),
                    listed.join(", "),
                    i % self.width,
                    i / self.width,
                    self.metres[i]
                ),
            ));
        }
        let (sx, sy) = (w as f64 / self.width as f64, h as f64 / self.height as f64);
        let mut data = vec![0.0; h * w];
        let mut best = vec![f64::INFINITY; h * w];
        for (i, &d) in self.metres.iter().enumerate() {
            if d == 0.0 {
                continue;
            }
            // The sample's centre in the target grid, the cell holding it, and its
            // squared distance to that cell's centre.
            let (x, y) = (
                ((i % self.width) as f64 + 0.5) * sx,
                ((i / self.width) as f64 + 0.5) * sy,
            );
            let (cx, cy) = ((x as usize).min(w - 1), (y as usize).min(h - 1));
            let off = (x - cx as f64 - 0.5).powi(2) + (y - cy as f64 - 0.5).powi(2);
            let cell = cy * w + cx;
            if off < best[cell] {
                best[cell] = off;
                data[cell] = d;
            }
        }
        Ok(HostTensor::new(&[1, 1, h, w], data))
    }

    /// Single-channel float EXR, channel "Y", metres.
    pub fn write_exr(&self, path: &Path) -> Result<()> {
        use exr::prelude::*;
        let channel = AnyChannel::new("Y", FlatSamples::F32(self.metres.clone()));
        let layer = Layer::new(
            (self.width, self.height),
            LayerAttributes::named("depth"),
            Encoding::FAST_LOSSLESS,
            AnyChannels::sort(SmallVec::from_vec(vec![channel])),
        );
        write_atomically(path, |temp| {
            Image::from_layer(layer)
                .write()
                .to_file(temp)
                .map_err(|e| write_error(path, e))
        })
    }

    /// Reads a float EXR depth map: the channel named Y, Z, depth or R (the names
    /// datasets use), else the first one; samples in metres.
    pub fn read_exr(path: &Path) -> Result<Self> {
        let meta =
            exr::meta::MetaData::read_from_file(path, false).map_err(|e| io_error(path, e))?;
        for header in &meta.headers {
            check_pixels(path, header.layer_size.0 as u64, header.layer_size.1 as u64)?;
            let channels = header.channels.list.len();
            if channels > MAX_EXR_CHANNELS {
                return Err(io_error(
                    path,
                    format!(
                        "claims {channels} channels; pano-gpu reads EXRs of at most {MAX_EXR_CHANNELS}"
                    ),
                ));
            }
        }
        let image =
            exr::prelude::read_first_flat_layer_from_file(path).map_err(|e| io_error(path, e))?;
        let layer = &image.layer_data;
        let size = layer.size;
        let channels = &layer.channel_data.list;
        let pick = ["Y", "Z", "depth", "R"]
            .iter()
            .find_map(|name| channels.iter().find(|c| c.name.to_string() == *name))
            .or_else(|| channels.first())
            .ok_or_else(|| io_error(path, "has no channels"))?;
        Ok(Self {
            width: size.0,
            height: size.1,
            metres: pick.sample_data.values_as_f32().collect(),
        })
    }

    /// 16-bit grey PNG, `unit` metres per step (e.g. 0.001 for millimetres); depths that
    /// are not finite or not positive are written as 0 (no reading), larger ones clamp.
    /// 16-bit grey PNG encoded as `png` says; no depth (not positive or not finite)
    /// is written as its "no reading" value.
    pub fn write_png16(&self, path: &Path, png: PngDepth) -> Result<()> {
        let top = png.invalid.map_or(u16::MAX, |v| v.saturating_sub(1));
        let raw: Vec<u16> = self
            .metres
            .iter()
            .map(|&d| {
                if d.is_finite() && d > 0.0 {
                    (d / png.metres_per_step).round().clamp(1.0, f32::from(top)) as u16
                } else {
                    png.invalid.unwrap_or(0)
                }
            })
            .collect();
        let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(
            self.width as u32,
            self.height as u32,
            raw,
        )
        .expect("sizes match");
        write_image(path, &img)
    }

    /// A colour-mapped 8-bit preview (near = warm, far = cool), scaled to the 2nd-98th
    /// percentile of the finite depths.
    pub fn write_preview(&self, path: &Path) -> Result<()> {
        let mut finite: Vec<f32> = self
            .metres
            .iter()
            .copied()
            .filter(|d| d.is_finite())
            .collect();
        finite.sort_by(f32::total_cmp);
        let pick = |q: f32| {
            finite
                .get(((finite.len() as f32 - 1.0) * q) as usize)
                .copied()
                .unwrap_or(0.0)
        };
        let (lo, hi) = (pick(0.02), pick(0.98).max(pick(0.02) + 1e-6));
        let mut img = image::RgbImage::new(self.width as u32, self.height as u32);
        for (p, &d) in img.pixels_mut().zip(&self.metres) {
            let t = if d.is_finite() {
                ((d - lo) / (hi - lo)).clamp(0.0, 1.0)
            } else {
                1.0
            };
            *p = image::Rgb(colormap(t));
        }
        write_image(path, &img)
    }

    /// A binary PLY point cloud: each pixel unprojected along its ray (geometry module
    /// convention), coloured from `colour`; pixels without a valid depth are left out.
    /// The coloured point cloud of the depth (every valid pixel unprojected along its
    /// ray), binary PLY in `axes`.
    pub fn write_ply(&self, path: &Path, colour: &RgbImage, axes: Axes) -> Result<()> {
        let mut body = Vec::new();
        let mut count = 0usize;
        for y in 0..self.height {
            for x in 0..self.width {
                let d = self.metres[y * self.width + x];
                if !(d.is_finite() && d > 0.0) {
                    continue;
                }
                let p = axes.apply((pixel_ray(x, y, self.width, self.height) * d).to_array());
                for v in p {
                    body.extend_from_slice(&v.to_le_bytes());
                }
                body.extend_from_slice(&colour.rgb8_at(x, y, [self.height, self.width]));
                count += 1;
            }
        }
        let header = format!(
            "ply\nformat binary_little_endian 1.0\ncomment pano-gpu depth, metres, {}\n\
             element vertex {count}\nproperty float x\nproperty float y\nproperty float z\n\
             property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n",
            axes.describe()
        );
        write_file(path, &[header.as_bytes(), &body].concat())
    }
}

/// A perceptually ordered blue-to-red ramp (piecewise linear through five colours).
fn colormap(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [0.19, 0.07, 0.23],
        [0.16, 0.47, 0.93],
        [0.24, 0.87, 0.46],
        [0.98, 0.73, 0.21],
        [0.48, 0.02, 0.01],
    ];
    // Near (t = 0) is warm: run the ramp backwards.
    let s = (1.0 - t) * (STOPS.len() - 1) as f32;
    let i = (s as usize).min(STOPS.len() - 2);
    let f = s - i as f32;
    let c = |k: usize| ((STOPS[i][k] * (1.0 - f) + STOPS[i + 1][k] * f) * 255.0).round() as u8;
    [c(0), c(1), c(2)]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn listing(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    /// Metric depths survive a resize whole (an earlier resize clamped them to 1 m),
    /// a linear ramp stays linear, and the width wraps as longitude does.
    #[test]
    fn resizing_keeps_metric_depth_and_wraps_the_longitude() {
        let ramp = DepthMap {
            width: 4,
            height: 2,
            metres: vec![2.0, 3.0, 4.0, 5.0, 2.0, 3.0, 4.0, 5.0],
        };
        let up = ramp.resized([4, 8]);
        assert_eq!((up.width, up.height), (8, 4));
        // Output column x samples source column (x + 0.5) / 2 - 0.5.
        let row: Vec<f32> = up.metres[..8].to_vec();
        assert_eq!(row, vec![2.75, 2.25, 2.75, 3.25, 3.75, 4.25, 4.75, 4.25]);
        assert!(up.metres.chunks(8).all(|r| r == row.as_slice()));
        let same = ramp.resized([2, 4]);
        assert_eq!(same.metres, ramp.metres);
        let tall = DepthMap {
            width: 1,
            height: 2,
            metres: vec![1.5, 9.5],
        };
        assert_eq!(tall.resized([4, 1]).metres, vec![1.5, 3.5, 7.5, 9.5]);
    }

    /// Shrinking a sparse map keeps a sample in every cell that had one (the earlier
    /// nearest-pixel pick read only even pixels and lost 3 samples in 4 at half size),
    /// keeps the sample nearest a cell's centre, and growing one adds no samples.
    #[test]
    fn resizing_sparse_depth_keeps_its_samples() {
        let path = Path::new("sparse");
        // 4x8, samples on odd pixels only: one per 2x2 block.
        let mut metres = vec![0.0; 32];
        for (k, i) in [9, 11, 13, 15, 25, 27, 29, 31].into_iter().enumerate() {
            metres[i] = 1.0 + k as f32;
        }
        let odd = DepthMap {
            width: 8,
            height: 4,
            metres,
        };
        let half = odd
            .to_sparse_tensor(path, [2, 4], DEFAULT_MAX_RANGE)
            .unwrap();
        assert_eq!(half.data, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]);
        let grown = odd
            .to_sparse_tensor(path, [8, 16], DEFAULT_MAX_RANGE)
            .unwrap();
        let mut kept: Vec<f32> = grown.data.iter().copied().filter(|&d| d > 0.0).collect();
        kept.sort_by(f32::total_cmp);
        assert_eq!(kept, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]);
        // A 3x3 block shrunk to one cell: its centre sample wins over a corner's.
        let mut block = vec![0.0; 9];
        block[4] = 2.5;
        block[8] = 7.0; // after the centre in scan order: the last written does not win
        let one = DepthMap {
            width: 3,
            height: 3,
            metres: block,
        };
        assert_eq!(
            one.to_sparse_tensor(path, [1, 1], DEFAULT_MAX_RANGE)
                .unwrap()
                .data,
            vec![2.5]
        );
    }

    /// A sparse map with a sample that is no depth is refused, naming how many, by kind,
    /// and the largest; within a longer range the far ones are samples.
    #[test]
    fn sparse_samples_beyond_the_range_are_refused() {
        let path = Path::new("sparse");
        let map = DepthMap {
            width: 4,
            height: 2,
            metres: vec![0.0, 2.0, 1e10, f32::NAN, 0.0, 150.0, f32::INFINITY, 3.0],
        };
        let err = map
            .to_sparse_tensor(path, [2, 4], DEFAULT_MAX_RANGE)
            .unwrap_err()
            .to_string();
        for part in [
            "has 4 samples",
            "2 not finite",
            "2 beyond the maximum range",
            "x=2, y=0",
        ] {
            assert!(err.contains(part), "{part}: {err}");
        }
        assert!(err.contains("10000000000 m"), "the largest named: {err}");
        let far = DepthMap {
            metres: vec![0.0, 2.0, 0.0, 0.0, 0.0, 150.0, 0.0, 3.0],
            ..map
        };
        assert!(
            far.to_sparse_tensor(path, [2, 4], DEFAULT_MAX_RANGE)
                .is_err()
        );
        let kept = far.to_sparse_tensor(path, [2, 4], 200.0).unwrap();
        assert_eq!(kept.data, far.metres);
        let negative = DepthMap {
            metres: vec![-1.0; 8],
            ..far
        };
        let err = negative
            .to_sparse_tensor(path, [2, 4], DEFAULT_MAX_RANGE)
            .unwrap_err()
            .to_string();
        assert!(err.contains("8 negative"), "{err}");
    }

    /// Every marker datasets write for "no depth" becomes 0, counted by kind.
    #[test]
    fn dense_maps_keep_valid_depths_only() {
        let mut map = DepthMap {
            width: 3,
            height: 2,
            metres: vec![0.0, 1e10, f32::INFINITY, f32::NAN, 2.5, -1.0],
        };
        let invalid = map.keep_valid(DEFAULT_MAX_RANGE);
        assert_eq!(map.metres, vec![0.0, 0.0, 0.0, 0.0, 2.5, 0.0]);
        assert_eq!(
            (
                invalid.not_positive,
                invalid.not_finite,
                invalid.beyond_range
            ),
            (2, 2, 1)
        );
        assert_eq!((invalid.count(), invalid.pixels), (5, 6));
        let line = invalid.to_string();
        assert!(line.starts_with("5 of 6 pixels (83.33%)"), "{line}");
        assert!(line.contains("1 beyond 100 m"), "{line}");
        let stanford = PngDepth::parse("stanford").unwrap();
        assert_eq!(stanford.metres(u16::MAX), 0.0);
        assert_eq!(stanford.metres(512), 1.0);
    }

    /// Replaces a file whole, leaves nothing beside it, keeps the old file when the
    /// writer fails, and writes through a link to its target, the link kept.
    #[test]
    fn atomic_writes_replace_whole_files_only() {
        let dir = std::env::temp_dir().join(format!("pano-gpu-atomic-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("out.txt");
        write_file(&path, b"first").unwrap();
        write_file(&path, b"second").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        assert_eq!(listing(&dir), ["out.txt"]);
        let failed = write_atomically(&path, |temp| {
            std::fs::write(temp, b"half").unwrap();
            Err(write_error(temp, "the encoder failed"))
        });
        assert!(failed.is_err());
        assert_eq!(
            std::fs::read(&path).unwrap(),
            b"second",
            "the old file is kept"
        );
        assert_eq!(listing(&dir), ["out.txt"], "the temporary file is removed");
        #[cfg(unix)]
        {
            let link = dir.join("link.txt");
            std::os::unix::fs::symlink(&path, &link).unwrap();
            write_file(&link, b"third").unwrap();
            assert!(
                std::fs::symlink_metadata(&link)
                    .unwrap()
                    .file_type()
                    .is_symlink()
            );
            assert_eq!(std::fs::read(&path).unwrap(), b"third");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
