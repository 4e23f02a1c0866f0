//! The papers' evaluation metrics: depth maps against ground truth (standard
//! definitions, or the SliceNet paper's protocol) and room meshes against each other
//! ([`layout`]).

pub mod layout;

use crate::error::{Error, Result};
use crate::io::DepthMap;

/// Which definitions the depth metrics follow.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Protocol {
    /// Means over valid pixels: MAE, MSE, RMSE (with the square root), RMSE(log),
    /// AbsRel, SqRel, delta < 1.25^n, SSIM.
    Standard,
    /// The SliceNet paper's script (docs/networks/slicenet.md): pixels with
    /// gt <= 1e-3 are set to 1 in both maps; deltas over valid pixels; "rmse" is
    /// mean((p - g)^2) over all pixels without the root; then both maps are divided by
    /// their own maximum and "rmse_log" = sqrt(mean(log p' - log g')^2), "mae" =
    /// mean(|p' - g'| / g'), "mre" = mean((p' - g')^2 / g'), over all pixels.
    SliceNet,
}

impl Protocol {
    /// `standard` or `slicenet`; `None` for any other name.
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "standard" => Some(Protocol::Standard),
            "slicenet" => Some(Protocol::SliceNet),
            _ => None,
        }
    }
}

/// Which ground-truth pixels count.
#[derive(Clone, Debug, Default)]
pub struct Validity {
    /// Pixels whose ground truth lies beyond this (metres) are left out (e.g. 10 m).
    pub max_depth: Option<f32>,
    /// Pixels where this is false are left out (row-major, the ground truth's size).
    pub mask: Option<Vec<bool>>,
}

/// Where a pixel's ground truth lies against the room's layout (its walls, floor and
/// ceiling alone), for scoring the two apart: a network can get the room right and the
/// things in it wrong.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Region {
    /// Within [`REGION_TOLERANCE`] of the layout's range: the walls, floor and ceiling.
    Room,
    /// Nearer than that: furniture and whatever else stands in front of them (a ceiling
    /// lowered below the layout's included).
    Objects,
}

/// The relative distance from the layout's range within which a pixel is the room's.
pub const REGION_TOLERANCE: f32 = 0.03;

impl Region {
    /// `room` or `objects` ([`Region::name`]); `None` for any other name.
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "room" => Some(Region::Room),
            "objects" => Some(Region::Objects),
            _ => None,
        }
    }

    /// `room` or `objects`.
    pub fn name(self) -> &'static str {
        match self {
            Region::Room => "room",
            Region::Objects => "objects",
        }
    }

    /// Which pixels of `gt` lie in this region of the room whose range along each
    /// pixel's ray is `layout` (the ground truth's size; 0 where the ray leaves the
    /// layout). Pixels beyond the layout (through doorways and windows) lie in neither.
    pub fn mask(self, gt: &DepthMap, layout: &[f32]) -> Vec<bool> {
        gt.metres
            .iter()
            .zip(layout)
            .map(|(&g, &l)| {
                let near = l > 0.0 && g < (1.0 - REGION_TOLERANCE) * l;
                let on = l > 0.0 && (g - l).abs() <= REGION_TOLERANCE * l;
                g.is_finite() && g > 0.0 && if self == Region::Room { on } else { near }
            })
            .collect()
    }
}

/// The depth a prediction that is not positive is taken for in ratio and log metrics
/// (metres).
const MIN_PREDICTION: f64 = 1e-3;

fn positive(p: f64) -> f64 {
    if p > 0.0 { p } else { MIN_PREDICTION }
}

/// The metrics of `pred` against `gt` under `protocol`, as (name, value) pairs in a
/// fixed order (names as in the CLI's JSON). The maps must have the same size; a
/// prediction that is not finite where it is evaluated, or a mask that leaves no
/// pixel, is an error.
pub fn depth_metrics(
    pred: &DepthMap,
    gt: &DepthMap,
    protocol: Protocol,
    validity: &Validity,
) -> Result<Vec<(&'static str, f64)>> {
    let input = |message: String| Error::Input {
        name: "depth evaluation".into(),
        message,
    };
    if (pred.width, pred.height) != (gt.width, gt.height) {
        return Err(input(format!(
            "the prediction is {}x{} and the ground truth {}x{}",
            pred.width, pred.height, gt.width, gt.height
        )));
    }
    if let Some(mask) = &validity.mask
        && mask.len() != gt.metres.len()
    {
        return Err(input(format!(
            "the mask has {} pixels, the ground truth {}",
            mask.len(),
            gt.metres.len()
        )));
    }
    // The SliceNet script's own validity test is gt > 1e-3.
    let floor = if protocol == Protocol::SliceNet {
        1e-3
    } else {
        0.0
    };
    let valid: Vec<bool> = gt
        .metres
        .iter()
        .enumerate()
        .map(|(i, &g)| {
            g.is_finite()
                && g > floor
                && validity.max_depth.is_none_or(|m| g <= m)
                && validity.mask.as_ref().is_none_or(|m| m[i])
        })
        .collect();
    let count = valid.iter().filter(|&&v| v).count();
    if count == 0 {
        return Err(input(
            "no valid ground-truth pixel is left to evaluate (check the mask, --max-depth and the depth unit)".into(),
        ));
    }
    if let Some(i) = (0..valid.len()).find(|&i| valid[i] && !pred.metres[i].is_finite()) {
        return Err(input(format!(
            "the prediction is not finite at pixel ({}, {})",
            i % pred.width,
            i / pred.width
        )));
    }
    Ok(match protocol {
        Protocol::Standard => standard(pred, gt, &valid, count),
        Protocol::SliceNet => slicenet(pred, gt, &valid, count),
    })
}

/// Fractions of valid pixels with max(p/g, g/p) < 1.25^n, n = 1, 2, 3.
fn deltas(pairs: impl Iterator<Item = (f64, f64)>, count: usize) -> [f64; 3] {
    let mut hits = [0usize; 3];
    for (p, g) in pairs {
        let ratio = (positive(p) / g).max(g / positive(p));
        for (n, h) in hits.iter_mut().enumerate() {
            *h += usize::from(ratio < 1.25f64.powi(n as i32 + 1));
        }
    }
    hits.map(|h| h as f64 / count as f64)
}

fn standard(
    pred: &DepthMap,
    gt: &DepthMap,
    valid: &[bool],
    count: usize,
) -> Vec<(&'static str, f64)> {
    let pairs = || {
        (0..valid.len())
            .filter(|&i| valid[i])
            .map(|i| (f64::from(pred.metres[i]), f64::from(gt.metres[i])))
    };
    let mean =
        |f: &dyn Fn(f64, f64) -> f64| pairs().map(|(p, g)| f(p, g)).sum::<f64>() / count as f64;
    let mse = mean(&|p, g| (p - g).powi(2));
    let [d1, d2, d3] = deltas(pairs(), count);
    vec![
        ("mae", mean(&|p, g| (p - g).abs())),
        ("mse", mse),
        ("rmse", mse.sqrt()),
        (
            "rmse_log",
            mean(&|p, g| (positive(p).ln() - g.ln()).powi(2)).sqrt(),
        ),
        ("abs_rel", mean(&|p, g| (p - g).abs() / g)),
        ("sq_rel", mean(&|p, g| (p - g).powi(2) / g)),
        ("delta1", d1),
        ("delta2", d2),
        ("delta3", d3),
        ("ssim", ssim(pred, gt, valid)),
    ]
}

fn slicenet(
    pred: &DepthMap,
    gt: &DepthMap,
    valid: &[bool],
    count: usize,
) -> Vec<(&'static str, f64)> {
    // Invalid pixels become 1 in both maps and stay in every mean but the deltas.
    let p: Vec<f64> = (0..valid.len())
        .map(|i| {
            if valid[i] {
                f64::from(pred.metres[i])
            } else {
                1.0
            }
        })
        .collect();
    let g: Vec<f64> = (0..valid.len())
        .map(|i| {
            if valid[i] {
                f64::from(gt.metres[i])
            } else {
                1.0
            }
        })
        .collect();
    let n = p.len() as f64;
    let [d1, d2, d3] = deltas(
        (0..valid.len()).filter(|&i| valid[i]).map(|i| (p[i], g[i])),
        count,
    );
    let squared = p.iter().zip(&g).map(|(p, g)| (p - g).powi(2)).sum::<f64>() / n;
    let max = |v: &[f64]| v.iter().copied().fold(f64::MIN, f64::max);
    let (pm, gm) = (max(&p), max(&g));
    let pairs = || {
        p.iter()
            .zip(&g)
            .map(move |(p, g)| (positive(*p) / pm, g / gm))
    };
    vec![
        (
            "mae",
            pairs().map(|(p, g)| (p - g).abs() / g).sum::<f64>() / n,
        ),
        (
            "mre",
            pairs().map(|(p, g)| (p - g).powi(2) / g).sum::<f64>() / n,
        ),
        ("rmse", squared),
        (
            "rmse_log",
            (pairs().map(|(p, g)| (p.ln() - g.ln()).powi(2)).sum::<f64>() / n).sqrt(),
        ),
        ("delta1", d1),
        ("delta2", d2),
        ("delta3", d3),
    ]
}

/// Mean SSIM (Wang et al. 2004: 11x11 Gaussian window, sigma 1.5, K1 0.01, K2 0.03)
/// over valid pixels, both maps divided by the largest valid ground truth (dynamic
/// range 1) and invalid pixels set to 0 in both. Columns wrap around the seam.
fn ssim(pred: &DepthMap, gt: &DepthMap, valid: &[bool]) -> f64 {
    let (w, h) = (gt.width, gt.height);
    let scale = (0..valid.len())
        .filter(|&i| valid[i])
        .map(|i| f64::from(gt.metres[i]))
        .fold(0.0, f64::max);
    let norm = |m: &DepthMap| -> Vec<f64> {
        (0..valid.len())
            .map(|i| {
                if valid[i] {
                    f64::from(m.metres[i]) / scale
                } else {
                    0.0
                }
            })
            .collect()
    };
    let (x, y) = (norm(pred), norm(gt));
    // sigma 1.5 blurs out to 5 pixels: the 11x11 window.
    let blur = |v: &[f64]| {
        let v: Vec<f32> = v.iter().map(|&x| x as f32).collect();
        crate::geometry::blur(&v, w, h, 1.5)
            .into_iter()
            .map(f64::from)
            .collect::<Vec<f64>>()
    };
    let product = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(a, b)| a * b).collect::<Vec<_>>();
    let (mx, my) = (blur(&x), blur(&y));
    let (sxx, syy, sxy) = (
        blur(&product(&x, &x)),
        blur(&product(&y, &y)),
        blur(&product(&x, &y)),
    );
    let (c1, c2) = (0.01f64.powi(2), 0.03f64.powi(2));
    let mut total = 0.0;
    let mut n = 0usize;
    for i in (0..valid.len()).filter(|&i| valid[i]) {
        let (vx, vy, cxy) = (
            sxx[i] - mx[i] * mx[i],
            syy[i] - my[i] * my[i],
            sxy[i] - mx[i] * my[i],
        );
        total += ((2.0 * mx[i] * my[i] + c1) * (2.0 * cxy + c2))
            / ((mx[i] * mx[i] + my[i] * my[i] + c1) * (vx + vy + c2));
        n += 1;
    }
    total / n as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regions_split_the_room_from_what_stands_in_it() {
        // The layout 4 m away everywhere; the ground truth the wall (4.05 m), a thing at
        // 2 m, a doorway's view at 6 m, no depth, and a pixel whose ray leaves the layout.
        let layout = [4.0, 4.0, 4.0, 4.0, 0.0];
        let gt = DepthMap {
            width: 5,
            height: 1,
            metres: vec![4.05, 2.0, 6.0, 0.0, 3.0],
        };
        assert_eq!(
            Region::Room.mask(&gt, &layout),
            [true, false, false, false, false]
        );
        assert_eq!(
            Region::Objects.mask(&gt, &layout),
            [false, true, false, false, false]
        );
        // The boundary: 3% nearer is the room's, a little more the objects'.
        let edge = DepthMap {
            width: 2,
            height: 1,
            metres: vec![3.881, 3.879],
        };
        assert_eq!(Region::Room.mask(&edge, &layout[..2]), [true, false]);
        assert_eq!(Region::Objects.mask(&edge, &layout[..2]), [false, true]);
    }

    fn map(width: usize, height: usize, f: impl Fn(usize, usize) -> f32) -> DepthMap {
        DepthMap {
            width,
            height,
            metres: (0..width * height)
                .map(|i| f(i % width, i / width))
                .collect(),
        }
    }

    fn get(m: &[(&str, f64)], name: &str) -> f64 {
        m.iter().find(|(n, _)| *n == name).unwrap().1
    }

    #[test]
    fn a_map_against_itself_is_perfect() {
        let gt = map(64, 32, |x, y| 1.0 + (x + 2 * y) as f32 / 20.0);
        let m = depth_metrics(&gt, &gt, Protocol::Standard, &Validity::default()).unwrap();
        for name in ["mae", "mse", "rmse", "rmse_log", "abs_rel", "sq_rel"] {
            assert!(get(&m, name).abs() < 1e-12, "{name} {}", get(&m, name));
        }
        for name in ["delta1", "delta2", "delta3", "ssim"] {
            assert!(
                (get(&m, name) - 1.0).abs() < 1e-9,
                "{name} {}",
                get(&m, name)
            );
        }
    }

    #[test]
    fn known_errors_give_known_metrics() {
        let gt = map(64, 32, |x, _| if x < 32 { 2.0 } else { 4.0 });
        // +0.5 m everywhere: MAE 0.5, RMSE 0.5, AbsRel mean(0.25, 0.125).
        let shifted = map(64, 32, |x, _| if x < 32 { 2.5 } else { 4.5 });
        let m = depth_metrics(&shifted, &gt, Protocol::Standard, &Validity::default()).unwrap();
        let near = |name: &str, want: f64| {
            assert!(
                (get(&m, name) - want).abs() < 1e-9,
                "{name}: {} != {want}",
                get(&m, name)
            );
        };
        near("mae", 0.5);
        near("mse", 0.25);
        near("rmse", 0.5);
        near("abs_rel", (0.25 + 0.125) / 2.0);
        near("sq_rel", (0.25 / 2.0 + 0.25 / 4.0) / 2.0);
        near(
            "rmse_log",
            (((2.5f64 / 2.0).ln().powi(2) + (4.5f64 / 4.0).ln().powi(2)) / 2.0).sqrt(),
        );
        // Ratios 1.25 (not < 1.25) and 1.125: half the pixels pass delta1.
        near("delta1", 0.5);
        near("delta2", 1.0);
        assert!(get(&m, "ssim") < 1.0);
        // Noise of known spread: RMSE near its standard deviation.
        let noisy = map(64, 32, |x, y| {
            3.0 + if (x + y) % 2 == 0 { 0.1 } else { -0.1 }
        });
        let flat = map(64, 32, |_, _| 3.0);
        let m = depth_metrics(&noisy, &flat, Protocol::Standard, &Validity::default()).unwrap();
        assert!((get(&m, "rmse") - 0.1).abs() < 1e-6);
        assert!((get(&m, "mae") - 0.1).abs() < 1e-6);
    }

    #[test]
    fn validity_masks_and_max_depth_leave_pixels_out() {
        // Ground truth invalid (0) in the left half, where the prediction is wild.
        let gt = map(64, 32, |x, _| if x < 32 { 0.0 } else { 3.0 });
        let pred = map(64, 32, |x, _| if x < 32 { 100.0 } else { 3.0 });
        let m = depth_metrics(&pred, &gt, Protocol::Standard, &Validity::default()).unwrap();
        assert_eq!(get(&m, "mae"), 0.0);
        let far = Validity {
            max_depth: Some(2.0),
            ..Default::default()
        };
        let e = depth_metrics(&pred, &gt, Protocol::Standard, &far).unwrap_err();
        assert!(e.to_string().contains("no valid"), "{e}");
        let nothing = Validity {
            mask: Some(vec![false; 64 * 32]),
            ..Default::default()
        };
        assert!(depth_metrics(&pred, &gt, Protocol::Standard, &nothing).is_err());
        let mut nan = pred.metres.clone();
        nan[40] = f32::NAN;
        let nan = DepthMap {
            metres: nan,
            ..pred
        };
        let e = depth_metrics(&nan, &gt, Protocol::Standard, &Validity::default()).unwrap_err();
        assert!(e.to_string().contains("(40, 0)"), "{e}");
        let small = map(32, 16, |_, _| 1.0);
        assert!(depth_metrics(&small, &gt, Protocol::Standard, &Validity::default()).is_err());
    }

    #[test]
    fn the_slicenet_protocol_follows_the_papers_script() {
        // Valid right half: pred 1.4x the ground truth; invalid left half set to 1.
        let gt = map(8, 4, |x, _| if x < 4 { 0.0 } else { 2.0 });
        let pred = map(8, 4, |x, _| if x < 4 { 9.0 } else { 2.8 });
        let m = depth_metrics(&pred, &gt, Protocol::SliceNet, &Validity::default()).unwrap();
        let near = |name: &str, want: f64| {
            assert!(
                (get(&m, name) - want).abs() < 1e-6,
                "{name}: {} != {want}",
                get(&m, name)
            );
        };
        // Squared error over all pixels, no root: half the pixels at 0.8^2.
        near("rmse", 0.5 * 0.64);
        // Divided by their maxima (2.8 and 2): valid p' = g' = 1; invalid p' = 1/2.8,
        // g' = 0.5.
        let (p, g): (f64, f64) = (1.0 / 2.8, 0.5);
        near("mae", 0.5 * (p - g).abs() / g);
        near("mre", 0.5 * (p - g) * (p - g) / g);
        near("rmse_log", (0.5 * (f64::ln(p) - f64::ln(g)).powi(2)).sqrt());
        // Deltas over the valid pixels only: ratio 1.4 fails 1.25, passes 1.5625.
        near("delta1", 0.0);
        near("delta2", 1.0);
        near("delta3", 1.0);
    }
}
