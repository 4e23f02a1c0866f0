//! Feature-point sparse depth (docs/networks/dpc.md: "depth kept only at image keypoints, as an SfM
//! pipeline would give"): a SIFT-style difference-of-Gaussians detector (Lowe 2004)
//! with its contrast and edge tests, run on the panorama's luminance. Blurs wrap around
//! the 360° seam and clamp at the poles. Detection only: an SfM pipeline triangulates
//! exactly these points, so their depth is what it would give.

/// Detector settings; the defaults are the thesis' (contrast 0.1, edge 5, 8k points).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeatureParams {
    /// At most this many keypoints, the strongest |DoG| responses first.
    pub max_points: usize,
    /// Lowe's contrast threshold on a [0, 1] image (OpenCV's `contrastThreshold`:
    /// a refined extremum is kept when |D| * scales >= this).
    pub contrast_threshold: f32,
    /// Principal-curvature ratio r (OpenCV's `edgeThreshold`): keep when
    /// trace(H)^2 / det(H) < (r + 1)^2 / r.
    pub edge_threshold: f32,
    /// Scales per octave (3 in SIFT).
    pub scales: usize,
    /// Blur of each octave's base image.
    pub sigma: f32,
    /// Start from the image upsampled 2x, as Lowe and OpenCV do (about 3x the points).
    pub double_image: bool,
}

impl Default for FeatureParams {
    fn default() -> Self {
        Self {
            max_points: 8000,
            contrast_threshold: 0.1,
            edge_threshold: 5.0,
            scales: 3,
            sigma: 1.6,
            double_image: true,
        }
    }
}

/// A detected keypoint in the input image's pixel coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keypoint {
    /// Column, pixels (sub-pixel, pixel centres at integers).
    pub x: f32,
    /// Row, pixels (sub-pixel, pixel centres at integers).
    pub y: f32,
    /// Blur scale in input pixels.
    pub sigma: f32,
    /// |DoG| at the refined extremum.
    pub response: f32,
}

/// A grey image, row-major.
#[derive(Clone)]
struct Plane {
    width: usize,
    height: usize,
    data: Vec<f32>,
}

impl Plane {
    fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    fn blur(&self, sigma: f32) -> Plane {
        Plane {
            width: self.width,
            height: self.height,
            data: crate::geometry::blur(&self.data, self.width, self.height, sigma),
        }
    }

    /// Bilinear 2x upsampling (pixel centres kept; columns wrap, rows clamp).
    fn doubled(&self) -> Plane {
        let (width, height) = (2 * self.width, 2 * self.height);
        let mut data = Vec::with_capacity(width * height);
        for y in 0..height {
            let sy = ((y as f32 + 0.5) / 2.0 - 0.5).clamp(0.0, (self.height - 1) as f32);
            let (y0, fy) = (sy.floor() as usize, sy.fract());
            let y1 = (y0 + 1).min(self.height - 1);
            for x in 0..width {
                let sx = (x as f32 + 0.5) / 2.0 - 0.5;
                let fx = sx - sx.floor();
                let x0 = (sx.floor() as isize).rem_euclid(self.width as isize) as usize;
                let x1 = (x0 + 1) % self.width;
                let top = self.at(x0, y0) * (1.0 - fx) + self.at(x1, y0) * fx;
                let bottom = self.at(x0, y1) * (1.0 - fx) + self.at(x1, y1) * fx;
                data.push(top * (1.0 - fy) + bottom * fy);
            }
        }
        Plane {
            width,
            height,
            data,
        }
    }

    /// Every second pixel (the next octave's base).
    fn halved(&self) -> Plane {
        let (width, height) = (self.width / 2, self.height / 2);
        let data = (0..height)
            .flat_map(|y| (0..width).map(move |x| (x, y)))
            .map(|(x, y)| self.at(2 * x, 2 * y))
            .collect();
        Plane {
            width,
            height,
            data,
        }
    }

    fn minus(&self, other: &Plane) -> Plane {
        Plane {
            width: self.width,
            height: self.height,
            data: self
                .data
                .iter()
                .zip(&other.data)
                .map(|(a, b)| a - b)
                .collect(),
        }
    }
}

/// SIFT-style keypoints of a grey `width` x `height` image with values in [0, 1],
/// strongest first, at most `params.max_points`.
pub fn detect(grey: &[f32], width: usize, height: usize, params: &FeatureParams) -> Vec<Keypoint> {
    assert_eq!(grey.len(), width * height, "grey image size");
    let s = params.scales.max(1);
    let k = 2f32.powf(1.0 / s as f32);
    let input = Plane {
        width,
        height,
        data: grey.to_vec(),
    };
    // The input is taken to carry a blur of 0.5 pixel (Lowe), 1 pixel once doubled.
    let (input, mut scale, blur) = if params.double_image {
        (input.doubled(), 0.5f32, 1.0f32)
    } else {
        (input, 1.0, 0.5)
    };
    let mut base = input.blur((params.sigma.powi(2) - blur * blur).max(0.01).sqrt());
    // Each blur step takes sigma_i to sigma_{i+1} = k * sigma_i.
    let steps: Vec<f32> = (1..s + 3)
        .map(|i| {
            let prev = params.sigma * k.powi(i as i32 - 1);
            (prev * k).powi(2) - prev.powi(2)
        })
        .map(f32::sqrt)
        .collect();
    // Lowe's pre-threshold: half the final contrast test.
    let prethreshold = 0.5 * params.contrast_threshold / s as f32;
    let max_ratio = (params.edge_threshold + 1.0).powi(2) / params.edge_threshold;
    let mut points = Vec::new();
    while base.width >= 16 && base.height >= 16 {
        let mut gaussians = vec![base.clone()];
        for &step in &steps {
            let next = gaussians.last().expect("base").blur(step);
            gaussians.push(next);
        }
        let dogs: Vec<Plane> = gaussians.windows(2).map(|g| g[1].minus(&g[0])).collect();
        for layer in 1..=s {
            find_extrema(
                &dogs,
                layer,
                prethreshold,
                |x, y, layer_offset, response, hessian| {
                    let [dxx, dyy, dxy] = hessian;
                    let det = dxx * dyy - dxy * dxy;
                    let trace = dxx + dyy;
                    if response * (s as f32) < params.contrast_threshold
                        || det <= 0.0
                        || trace * trace / det >= max_ratio
                    {
                        return;
                    }
                    points.push(Keypoint {
                        x: (x + 0.5) * scale - 0.5,
                        y: (y + 0.5) * scale - 0.5,
                        sigma: params.sigma * k.powf(layer as f32 + layer_offset) * scale,
                        response,
                    });
                },
            );
        }
        base = gaussians[s].halved();
        scale *= 2.0;
    }
    points.sort_by(|a, b| b.response.total_cmp(&a.response));
    points.truncate(params.max_points);
    points
}

/// Scale-space extrema of `dogs[layer]` above `threshold`, refined by one quadratic
/// step (Lowe's equation 3); `keep(x, y, scale offset, |D(x^)|, [dxx, dyy, dxy])`.
fn find_extrema(
    dogs: &[Plane],
    layer: usize,
    threshold: f32,
    mut keep: impl FnMut(f32, f32, f32, f32, [f32; 3]),
) {
    let (below, here, above) = (&dogs[layer - 1], &dogs[layer], &dogs[layer + 1]);
    let (w, h) = (here.width, here.height);
    for y in 1..h - 1 {
        for x in 0..w {
            let v = here.at(x, y);
            if v.abs() <= threshold {
                continue;
            }
            let (xl, xr) = ((x + w - 1) % w, (x + 1) % w);
            // A strict extremum of its 26 neighbours in space and scale.
            let mut neighbours = [below, here, above].into_iter().flat_map(|p| {
                [y - 1, y, y + 1]
                    .into_iter()
                    .flat_map(move |yy| [xl, x, xr].into_iter().map(move |xx| (p, xx, yy)))
            });
            let extremum = neighbours.all(|(p, xx, yy)| {
                let n = p.at(xx, yy);
                (std::ptr::eq(p, here) && (xx, yy) == (x, y))
                    || (v > 0.0 && v > n)
                    || (v < 0.0 && v < n)
            });
            if !extremum {
                continue;
            }
            // Gradient and Hessian by central differences in (x, y, scale).
            let d = |p: &Plane, xx: usize, yy: usize| p.at(xx, yy);
            let gx = 0.5 * (d(here, xr, y) - d(here, xl, y));
            let gy = 0.5 * (d(here, x, y + 1) - d(here, x, y - 1));
            let gs = 0.5 * (d(above, x, y) - d(below, x, y));
            let dxx = d(here, xr, y) + d(here, xl, y) - 2.0 * v;
            let dyy = d(here, x, y + 1) + d(here, x, y - 1) - 2.0 * v;
            let dss = d(above, x, y) + d(below, x, y) - 2.0 * v;
            let dxy = 0.25
                * (d(here, xr, y + 1) - d(here, xl, y + 1) - d(here, xr, y - 1)
                    + d(here, xl, y - 1));
            let dxs =
                0.25 * (d(above, xr, y) - d(above, xl, y) - d(below, xr, y) + d(below, xl, y));
            let dys = 0.25
                * (d(above, x, y + 1) - d(above, x, y - 1) - d(below, x, y + 1)
                    + d(below, x, y - 1));
            let hessian =
                glam::Mat3::from_cols_array(&[dxx, dxy, dxs, dxy, dyy, dys, dxs, dys, dss]);
            if hessian.determinant().abs() < 1e-12 {
                continue;
            }
            let offset = -(hessian.inverse() * glam::Vec3::new(gx, gy, gs));
            // An offset beyond half a sample belongs to a neighbour's extremum.
            if offset.abs().max_element() > 0.5 {
                continue;
            }
            let response = (v + 0.5 * glam::Vec3::new(gx, gy, gs).dot(offset)).abs();
            keep(
                x as f32 + offset.x,
                y as f32 + offset.y,
                offset.z,
                response,
                [dxx, dyy, dxy],
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Grey background with dark and bright Gaussian blobs at known places.
    fn blobs(width: usize, height: usize, centres: &[(f32, f32, f32)]) -> Vec<f32> {
        let mut img = vec![0.5; width * height];
        for (i, p) in img.iter_mut().enumerate() {
            let (x, y) = ((i % width) as f32, (i / width) as f32);
            for &(cx, cy, amplitude) in centres {
                let r2 = (x - cx).powi(2) + (y - cy).powi(2);
                *p += amplitude * (-r2 / (2.0 * 4.0f32.powi(2))).exp();
            }
        }
        img
    }

    #[test]
    fn finds_blobs_where_they_are_and_nothing_on_flat_or_edges() {
        let (w, h) = (256, 128);
        let centres = [(60.0, 40.0, 0.4), (180.0, 90.0, -0.4), (2.0, 64.0, 0.4)];
        let points = detect(&blobs(w, h, &centres), w, h, &FeatureParams::default());
        for &(cx, cy, _) in &centres {
            // The blob on the seam (x = 2) is found too: blurs wrap around.
            assert!(
                points.iter().any(|p| {
                    let dx = (p.x - cx).abs().min(w as f32 - (p.x - cx).abs());
                    dx < 1.5 && (p.y - cy).abs() < 1.5
                }),
                "no keypoint at ({cx}, {cy}): {points:?}"
            );
        }
        assert!(points.len() <= 2 * centres.len(), "{points:?}");
        assert!(detect(&vec![0.5; w * h], w, h, &FeatureParams::default()).is_empty());
        // A straight step edge gives no keypoints (no strict extrema along it).
        let step: Vec<f32> = (0..w * h)
            .map(|i| if i % w < w / 2 { 0.2 } else { 0.8 })
            .collect();
        let on_edge = detect(&step, w, h, &FeatureParams::default());
        assert!(on_edge.is_empty(), "{on_edge:?}");
    }

    #[test]
    fn keeps_at_most_the_strongest_points() {
        let (w, h) = (256, 128);
        let centres: Vec<(f32, f32, f32)> = (0..12)
            .map(|i| (20.0 + 18.0 * i as f32, 64.0, 0.1 + 0.05 * i as f32))
            .collect();
        let all = detect(&blobs(w, h, &centres), w, h, &FeatureParams::default());
        let params = FeatureParams {
            max_points: 3,
            ..Default::default()
        };
        let few = detect(&blobs(w, h, &centres), w, h, &params);
        assert_eq!(few.len(), 3);
        assert_eq!(few, all[..3]);
        assert!(few.windows(2).all(|p| p[0].response >= p[1].response));
    }

    #[test]
    fn the_edge_test_rejects_elongated_ridges() {
        let (w, h) = (256, 128);
        // A ridge 12x longer than wide: principal curvatures far apart.
        let ridge: Vec<f32> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32 - 128.0, (i / w) as f32 - 64.0);
                0.5 + 0.4 * (-(x / 30.0).powi(2) / 2.0 - (y / 2.5).powi(2) / 2.0).exp()
            })
            .collect();
        assert!(detect(&ridge, w, h, &FeatureParams::default()).is_empty());
        let lenient = FeatureParams {
            edge_threshold: 1000.0,
            ..Default::default()
        };
        assert!(!detect(&ridge, w, h, &lenient).is_empty());
    }
}
