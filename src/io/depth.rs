//! Depth maps: how 16-bit PNGs hold depth, which pixels hold a depth at all, and the
//! map itself (read, resized, written as EXR, PNG or a point cloud).

use std::path::Path;

use super::{
    MAX_EXR_CHANNELS, RgbImage, check_pixels, decode_image, io_error, write_atomically,
    write_error, write_file, write_image,
};
use crate::error::{Error, Result};
use crate::geometry::{Axes, pixel_ray};
use crate::tensor::HostTensor;

/// How a 16-bit grey PNG holds depth: metres per step, and the value that marks "no
/// reading" besides 0 (the datasets' conventions).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PngDepth {
    /// Metres per step of the 16-bit value (0.001: millimetres).
    pub metres_per_step: f32,
    /// A value besides 0 that means "no reading" (Stanford2D3D's 65535), if any.
    pub invalid: Option<u16>,
}

impl PngDepth {
    /// Millimetres, 0 for "no reading" (Structured3D's convention).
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
    /// Columns (pixels).
    pub width: usize,
    /// Rows (pixels).
    pub height: usize,
    /// Range along each pixel's ray ([`crate::geometry`]), metres, row after row;
    /// 0 (or any value [`is_valid_depth`] refuses) where there is no depth.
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

    /// The map in a network's output tensor, whose last two axes are `[H, W]`
    /// (`[1, 1, H, W]` or `[1, H, W]`); the values are copied as they are, metres.
    pub fn from_tensor(t: &HostTensor) -> Self {
        let [h, w] = [t.shape[t.shape.len() - 2], t.shape[t.shape.len() - 1]];
        Self {
            width: w,
            height: h,
            metres: t.data.clone(),
        }
    }

    /// [`DepthMap::keep_valid`], as every reader of a dense map holds it: a map in which
    /// no pixel holds a valid depth is an error naming `what` (a unit or a range that
    /// does not fit the file, most often).
    pub fn hold_to_range(&mut self, max_range: f32, what: &str) -> Result<InvalidDepth> {
        let invalid = self.keep_valid(max_range);
        if invalid.count() == invalid.pixels {
            return Err(Error::Input {
                name: what.to_string(),
                message: format!(
                    "no pixel holds a valid depth: {invalid} (check the depth unit and --max-range)"
                ),
            });
        }
        Ok(invalid)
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

    /// 16-bit grey PNG encoded as `png` says; no depth (not positive or not finite)
    /// is written as its "no reading" value, depths past the largest step clamp to it.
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
