//! Images in; depth maps (EXR, 16-bit PNG), previews, point clouds and meshes out.

mod depth;
pub mod mesh;
pub mod naming;
mod preview;

pub use depth::{DEFAULT_MAX_RANGE, DepthMap, InvalidDepth, PngDepth, is_valid_depth};

use std::path::Path;

use image::imageops::FilterType;

use crate::error::{Error, Result};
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
    /// Columns (pixels).
    pub width: usize,
    /// Rows (pixels).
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
