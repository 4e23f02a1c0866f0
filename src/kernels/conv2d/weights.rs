//! The weights and per-channel values as the kernels read them: PyTorch's filters
//! re-laid in groups of [`CO_GROUP`] output channels, folded for rows upsampled into
//! the convolution, and the channel buffer of bias and slopes. Apart because they are
//! laid out once when the graph is built; planning only indexes into them.

/// Output channels per dispatch (`acc` in the shader); the weight layout's group size.
pub(crate) const CO_GROUP: usize = 32;

/// Re-lays PyTorch weights `(Cout, Cin/groups, kH, kW)` as
/// `[group][co_group][ci][tap][CO_GROUP]` (zero-filled past Cout): the channels of one
/// dispatch are contiguous, and so is any range of input channels of them, which is
/// what one pass's window holds.
pub(crate) fn group_weights(
    w: &[f32],
    cout: usize,
    cin_g: usize,
    taps: usize,
    groups: usize,
) -> Vec<f32> {
    let cout_g = cout / groups;
    let co_groups = cout_g.div_ceil(CO_GROUP);
    let len = groups * co_groups * cin_g * taps * CO_GROUP;
    let mut out = vec![0.0; len];
    for co in 0..cout {
        let (g, c) = (co / cout_g, co % cout_g);
        let (grp, lane) = (c / CO_GROUP, c % CO_GROUP);
        for ci in 0..cin_g {
            for tap in 0..taps {
                let dst = (((g * co_groups + grp) * cin_g + ci) * taps + tap) * CO_GROUP + lane;
                out[dst] = w[(co * cin_g + ci) * taps + tap];
            }
        }
    }
    out
}

/// Nearest x2 upsampling along H followed by a convolution that keeps the height
/// (odd kH, zero padding kH/2, stride 1): output row `2i + phase` reads input rows
/// `i - pad ..` only, `(kH + 1) / 2` of them, so each phase runs the kernel with its
/// rows summed onto the input rows they land on (for kH = 3: 2 of every 3
/// multiply-adds) and the upsampled map is never written. Returns the phase's top
/// padding and the folded row each kernel row joins.
pub(crate) fn upsampled_rows_phase(kh: usize, phase: usize) -> (usize, Vec<usize>) {
    let pad = (kh / 2) as isize;
    // The input row, relative to i, that kernel row ky reads.
    let row = |ky: usize| (phase as isize + ky as isize - pad).div_euclid(2);
    let top = row(0);
    let folded = (0..kh).map(|ky| (row(ky) - top) as usize).collect();
    ((-top) as usize, folded)
}

/// PyTorch weights `(Cout, Cin_g, kH, kW)` folded for both phases of
/// [`upsampled_rows_phase`]: `(Cout, Cin_g, (kH + 1) / 2, kW)` each.
pub(crate) fn fold_upsampled_rows(w: &[f32], [cout, cin_g, kh, kw]: [usize; 4]) -> [Vec<f32>; 2] {
    let kh_run = kh.div_ceil(2);
    [0, 1].map(|phase| {
        let (_, folded) = upsampled_rows_phase(kh, phase);
        let mut sum = vec![0.0f64; cout * cin_g * kh_run * kw];
        for (filter, out) in w
            .chunks_exact(kh * kw)
            .zip(sum.chunks_exact_mut(kh_run * kw))
        {
            for (ky, &r) in folded.iter().enumerate() {
                for kx in 0..kw {
                    out[r * kw + kx] += f64::from(filter[ky * kw + kx]);
                }
            }
        }
        sum.into_iter().map(|v| v as f32).collect()
    })
}

/// The channel buffer: bias (zeros when absent), then PReLU slopes if any.
pub(crate) fn channel_values(bias: Option<&[f32]>, cout: usize, slopes: &[f32]) -> Vec<f32> {
    let mut v = bias.map_or_else(|| vec![0.0; cout], <[f32]>::to_vec);
    v.extend_from_slice(slopes);
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn group_layout_places_each_weight_once() {
        let (cout, cin, taps) = (40, 3, 2);
        let w: Vec<f32> = (0..cout * cin * taps).map(|i| i as f32 + 1.0).collect();
        let b = group_weights(&w, cout, cin, taps, 1);
        assert_eq!(b.len(), 2 * cin * taps * CO_GROUP);
        // co 33 (group 1, lane 1), ci 2, tap 1
        let want = w[(33 * cin + 2) * taps + 1];
        assert_eq!(b[((cin + 2) * taps + 1) * CO_GROUP + 1], want);
        assert_eq!(b.iter().filter(|&&v| v != 0.0).count(), w.len());
    }
}
