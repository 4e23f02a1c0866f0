//! Anchoring a dense depth prediction to the sparse depth it was given.
//!
//! A network's depth is right in its shapes more often than in its distances: on the
//! validation set an earlier DPC, given a 32-beam LiDAR, still drew the walls of
//! three rooms in nine a third too far or more (more than twice, in one). The samples
//! are measurements, so the output should agree with them, and their correction should
//! spread to the surfaces they lie on and no further.
//! `anchor` multiplies the prediction by `exp(r)`, with the log-depth correction `r`
//! minimising, over the equirectangular grid,
//!
//! ```text
//!   sum over samples p        huber(r_p - ln(s_p / d_p))
//! + sum over neighbours p, q  w_pq (r_p - r_q)^2,   w_pq = exp(-|ln d_p - ln d_q| / e)
//! + eps * sum over pixels p   r_p^2
//! ```
//!
//! `d` the prediction, `s` the samples, 4-connected neighbours with the longitude
//! wrapping. The weights stop the correction at depth edges of the prediction
//! (e = EDGE_LOG_DEPTH_PER_RADIAN times a pixel's angle), and eps makes it fade to no
//! correction about DECAY_DEGREES away from the nearest sample. Huber's penalty is
//! quadratic up to HUBER_LOG_DEPTH and linear beyond: a few samples that the correction
//! misses by more than that (on a window frame the prediction blurred into the view
//! outside, on a chair leg it missed) pull with a bounded force, so they drag the wall
//! or floor around them far less, while a patch of samples large enough to set the
//! correction around it is followed. It is minimised by iteratively
//! reweighted least squares: each round is a symmetric positive definite system,
//! solved by conjugate gradients with a Jacobi preconditioner from the last round's
//! solution. The first two constants were chosen on held-out synthetic rooms (20 of
//! `synth --seed 1000019`, 32-beam LiDAR), not on the validation set. Re-checked on
//! other held-out rooms, an edge constant of 1.6 gained 0.002 delta1 there and cost the
//! shipped network 0.007 on validation, so 0.8 stayed. The
//! figures, and how the third was chosen, are in weights/dpc_synth_256x512.md.

use crate::error::{Error, Result};
use crate::io::DepthMap;

/// Edge sensitivity: a log-depth step of this much per radian of view between two
/// pixels weakens their coupling by e (a wall seen head-on changes by far less, a
/// depth edge by far more).
pub const EDGE_LOG_DEPTH_PER_RADIAN: f64 = 0.8;
/// How far from its samples a correction reaches (the decay length), degrees of view.
pub const DECAY_DEGREES: f64 = 70.0;
/// Where a sample's penalty turns from quadratic to linear: the correction's misfit at
/// the sample, in log depth (0.1 = 10%).
pub const HUBER_LOG_DEPTH: f64 = 0.1;
/// Reweighting rounds after the first, least-squares solve.
const REWEIGHTINGS: usize = 5;
/// The solve stops at this residual, relative to the right-hand side's norm.
const TOLERANCE: f64 = 1e-4;
const MAX_ITERATIONS: usize = 3000;
/// Predictions are clamped to at least this many metres before their logarithm.
const MIN_DEPTH_M: f32 = 1e-3;

/// `prediction` anchored to the samples of `sparse` (same size; 0 = no sample). With no
/// samples the prediction comes back unchanged; with some, depths under 1 mm count as
/// 1 mm. A prediction that is not finite somewhere is an error naming the pixel.
pub fn anchor(prediction: &DepthMap, sparse: &DepthMap) -> Result<DepthMap> {
    let (w, h) = (prediction.width, prediction.height);
    if (sparse.width, sparse.height) != (w, h) {
        return Err(Error::shape(
            "anchor",
            format!(
                "the sparse depth is {}x{}, the prediction {w}x{h}",
                sparse.width, sparse.height
            ),
        ));
    }
    if let Some(bad) = prediction.metres.iter().position(|d| !d.is_finite()) {
        return Err(Error::shape(
            "anchor",
            format!(
                "the prediction is not finite at x={}, y={}",
                bad % w,
                bad / w
            ),
        ));
    }
    let is_sample: Vec<f64> = sparse
        .metres
        .iter()
        .map(|&s| f64::from(u8::from(s > 0.0 && s.is_finite())))
        .collect();
    if !is_sample.contains(&1.0) {
        return Ok(prediction.clone());
    }
    let log_d: Vec<f64> = prediction
        .metres
        .iter()
        .map(|&d| f64::from(d.max(MIN_DEPTH_M)).ln())
        .collect();
    let pixel = std::f64::consts::TAU / w as f64;
    let edge = EDGE_LOG_DEPTH_PER_RADIAN * pixel;
    let eps = (pixel / DECAY_DEGREES.to_radians()).powi(2);
    let n = w * h;
    // The neighbours of pixel i to its right and left (the longitude wraps), and the
    // couplings to the right-hand neighbour and to the one below.
    let right_of: Vec<usize> = (0..n)
        .map(|i| if (i + 1) % w == 0 { i + 1 - w } else { i + 1 })
        .collect();
    let left_of: Vec<usize> = (0..n)
        .map(|i| if i % w == 0 { i + w - 1 } else { i - 1 })
        .collect();
    let coupling = |a: usize, b: usize| (-(log_d[a] - log_d[b]).abs() / edge).exp();
    // (A single column is its own neighbour: no coupling.)
    let right: Vec<f64> = (0..n)
        .map(|i| if w > 1 { coupling(i, right_of[i]) } else { 0.0 })
        .collect();
    let down: Vec<f64> = (0..n)
        .map(|i| if i + w < n { coupling(i, i + w) } else { 0.0 })
        .collect();
    // ln(s / d) at the samples, 0 elsewhere.
    let target: Vec<f64> = (0..n)
        .map(|i| {
            if is_sample[i] > 0.0 {
                f64::from(sparse.metres[i]).ln() - log_d[i]
            } else {
                0.0
            }
        })
        .collect();
    // One weighted least-squares solve: each sample p weighs `weight[p]`.
    let solve = |weight: &[f64], start: Vec<f64>| {
        let apply = |r: &[f64], out: &mut [f64]| {
            for i in 0..n {
                let (l, mut v) = (left_of[i], (weight[i] + eps) * r[i]);
                v += right[i] * (r[i] - r[right_of[i]]);
                v += right[l] * (r[i] - r[l]);
                if i + w < n {
                    v += down[i] * (r[i] - r[i + w]);
                }
                if i >= w {
                    v += down[i - w] * (r[i] - r[i - w]);
                }
                out[i] = v;
            }
        };
        let diagonal: Vec<f64> = (0..n)
            .map(|i| {
                let above = if i >= w { down[i - w] } else { 0.0 };
                weight[i] + eps + right[i] + right[left_of[i]] + down[i] + above
            })
            .collect();
        let rhs: Vec<f64> = weight.iter().zip(&target).map(|(a, t)| a * t).collect();
        conjugate_gradients(apply, &diagonal, &rhs, start)
    };
    let mut r = solve(&is_sample, vec![0.0; n])?;
    for _ in 0..REWEIGHTINGS {
        // Huber's weight: 1 within the threshold, threshold / misfit beyond.
        let weight: Vec<f64> = (0..n)
            .map(|i| {
                let misfit = (r[i] - target[i]).abs();
                is_sample[i] * (HUBER_LOG_DEPTH / misfit.max(HUBER_LOG_DEPTH))
            })
            .collect();
        r = solve(&weight, r)?;
    }
    let metres = log_d
        .iter()
        .zip(&r)
        .map(|(l, c)| (l + c).exp() as f32)
        .collect();
    Ok(DepthMap {
        width: w,
        height: h,
        metres,
    })
}

/// Solves `A x = b` for a symmetric positive definite `A` given as `apply(x, out)`,
/// preconditioned by its diagonal, from x = `start`.
fn conjugate_gradients(
    apply: impl Fn(&[f64], &mut [f64]),
    diagonal: &[f64],
    b: &[f64],
    start: Vec<f64>,
) -> Result<Vec<f64>> {
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let n = b.len();
    let stop = TOLERANCE * dot(b, b).sqrt();
    let mut x = start;
    let mut a_dir = vec![0.0; n];
    apply(&x, &mut a_dir);
    let mut residual: Vec<f64> = b.iter().zip(&a_dir).map(|(b, ax)| b - ax).collect();
    let mut z: Vec<f64> = residual.iter().zip(diagonal).map(|(r, d)| r / d).collect();
    let mut direction = z.clone();
    let mut rz = dot(&residual, &z);
    for _ in 0..MAX_ITERATIONS {
        if dot(&residual, &residual).sqrt() <= stop {
            return Ok(x);
        }
        apply(&direction, &mut a_dir);
        let alpha = rz / dot(&direction, &a_dir);
        for i in 0..n {
            x[i] += alpha * direction[i];
            residual[i] -= alpha * a_dir[i];
            z[i] = residual[i] / diagonal[i];
        }
        let rz_next = dot(&residual, &z);
        let beta = rz_next / rz;
        rz = rz_next;
        for i in 0..n {
            direction[i] = z[i] + beta * direction[i];
        }
    }
    Err(Error::Input {
        name: "sparse".into(),
        message: format!("anchoring did not converge in {MAX_ITERATIONS} iterations"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(width: usize, height: usize, metres: Vec<f32>) -> DepthMap {
        DepthMap {
            width,
            height,
            metres,
        }
    }

    /// A prediction 20% too far everywhere, measured on one row: the whole surface
    /// moves to the measurement, the farther from the row the less, and no sample
    /// leaves the prediction unchanged.
    #[test]
    fn a_flat_scale_error_is_corrected_from_one_row_of_samples() {
        let (w, h) = (256, 128);
        let prediction = map(w, h, vec![3.6; w * h]);
        let mut samples = vec![0.0; w * h];
        samples[64 * w..65 * w].fill(3.0);
        let anchored = anchor(&prediction, &map(w, h, samples)).unwrap();
        let at = |y: usize| anchored.metres[y * w + 7];
        assert!((at(64) - 3.0).abs() < 0.02, "on the samples: {}", at(64));
        // Between the samples and the pole, with nothing beyond it, a correction c
        // falls off as c cosh((90 - x) / 70) / cosh(90 / 70) at x degrees: 0.77 c at 22
        // degrees, 0.51 c at the pole.
        assert!(at(48) < 3.2, "near them: {}", at(48));
        assert!(at(0) < 3.4, "the correction reaches the pole: {}", at(0));
        assert!(
            at(64) < at(48) && at(48) < at(20) && at(20) < at(0),
            "and fades"
        );
        let none = anchor(&prediction, &map(w, h, vec![0.0; w * h])).unwrap();
        assert_eq!(none.metres, prediction.metres);
    }

    /// A correction measured on a near object spreads over it and stops at its depth
    /// edges: the wall behind keeps its (right) depth, and the longitude wraps.
    #[test]
    fn corrections_stop_at_depth_edges_and_wrap_the_longitude() {
        let (w, h) = (256, 128);
        // A near column band at x 248..256 and 0..8 (across the seam), a wall elsewhere.
        let near = |x: usize| !(8..248).contains(&x);
        let prediction = map(
            w,
            h,
            (0..w * h)
                .map(|i| if near(i % w) { 1.0 } else { 4.0 })
                .collect(),
        );
        let mut samples = vec![0.0; w * h];
        for x in 250..256 {
            samples[64 * w + x] = 1.3; // the object is 30% farther than predicted
        }
        let anchored = anchor(&prediction, &map(w, h, samples)).unwrap();
        let at = |x: usize, y: usize| anchored.metres[y * w + x];
        assert!(at(3, 64) > 1.2, "across the seam: {}", at(3, 64));
        let above = at(252, 52); // 17 degrees above the samples
        assert!(above > 1.2 && above < 1.3, "object: {above}");
        assert!((at(9, 64) - 4.0).abs() < 0.01, "wall: {}", at(9, 64));
        assert!((at(246, 64) - 4.0).abs() < 0.01, "wall: {}", at(246, 64));
    }

    /// Eight samples on something the prediction does not show (a frame 1 m away, in a
    /// LiDAR band on a wall drawn 10% too far) do not drag the wall below them: it
    /// stays within 5% of the wall far from them (measured 2.5%; least squares alone
    /// leaves it 13% too near, one reweighting round 6%).
    #[test]
    fn a_few_samples_that_disagree_do_not_drag_the_surface_around_them() {
        let (w, h) = (256, 128);
        let prediction = map(w, h, vec![4.4; w * h]);
        let mut samples = vec![0.0; w * h];
        for y in (56..72).step_by(2) {
            samples[y * w..(y + 1) * w].fill(4.0);
        }
        for y in [68, 70] {
            samples[y * w + 100..y * w + 104].fill(1.0);
        }
        let anchored = anchor(&prediction, &map(w, h, samples)).unwrap();
        let at = |x: usize, y: usize| anchored.metres[y * w + x];
        // Ten rows (14 degrees) below the band's last row, under the frame and far from it.
        let (under, away) = (at(101, 80), at(10, 80));
        assert!((away - 4.0).abs() < 0.1, "away from the frame: {away}");
        assert!(
            (under / away - 1.0).abs() < 0.05,
            "under the frame {under}, away from it {away}"
        );
    }

    /// Maps of two sizes and a prediction that is not finite are errors; a single
    /// column (its own neighbour) still solves.
    #[test]
    fn mismatched_sizes_and_broken_predictions_are_errors() {
        let err = anchor(&map(4, 2, vec![1.0; 8]), &map(2, 1, vec![1.0; 2]))
            .unwrap_err()
            .to_string();
        assert!(err.contains("2x1") && err.contains("4x2"), "{err}");
        let mut broken = vec![2.0; 8];
        broken[5] = f32::NAN;
        let err = anchor(&map(4, 2, broken), &map(4, 2, vec![1.0; 8]))
            .unwrap_err()
            .to_string();
        assert!(err.contains("x=1, y=1"), "{err}");
        let column = anchor(
            &map(1, 4, vec![2.0; 4]),
            &map(1, 4, vec![2.2, 0.0, 0.0, 0.0]),
        )
        .unwrap();
        let m = &column.metres;
        assert!(
            m[0] > 2.0 && m[0] <= 2.2 && m.iter().all(|d| *d >= 2.0),
            "{m:?}"
        );
    }
}
