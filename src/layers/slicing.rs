//! Asymmetric slicing: stride-(2, 1) convolutions that compress a level along H, then
//! widening of the result to a sequence of columns (SliceNet, DPC's compression,
//! Deep3DLayout's gravity-aligned features).

use crate::error::{Error, Result};
use crate::graph::{Graph, TensorId};
use crate::kernels::Activation;
use crate::kernels::resize::ResizeMode;
use crate::layers::conv::{Conv, LR_PAD};
use crate::weights::Vars;

/// SliceNet's block, module `vs`: Conv2d 3x3 (+bias) at `layers.0.1`, BatchNorm2d at
/// `layers.1`, per-channel PReLU at `layers.2`, to `out` channels, stride `stride`,
/// on `x` upsampled x2 along H (nearest) if `upsample_rows`.
pub fn conv_bn_prelu(
    g: &mut Graph,
    vs: &Vars,
    x: TensorId,
    out: usize,
    stride: [usize; 2],
    upsample_rows: bool,
) -> Result<TensorId> {
    let layers = vs.pp("layers");
    let slopes = layers.pp(2).get("weight", &[out])?.into_owned().data;
    let mut conv = Conv::new(out, 3, LR_PAD)
        .stride(stride)
        .with_bias()
        .batch_norm(layers.pp(1))
        .activation(Activation::Prelu(slopes));
    conv.upsample_rows = upsample_rows;
    conv.build(g, &layers.pp("0.1"), vs.path(), x)
}

/// Widening the HorizonNet way: circular pad of one column, bilinear resize of the
/// width to `out_w + 2 * factor`, crop `factor` columns from each side.
pub fn widen(g: &mut Graph, label: &str, x: TensorId, out_w: usize) -> Result<TensorId> {
    let (h, w) = match *g.shape(x) {
        [_, _, h, w] => (h, w),
        ref s => return Err(Error::shape(label, format!("widens NCHW maps, got {s:?}"))),
    };
    if out_w % w != 0 {
        return Err(Error::shape(
            label,
            format!("width {w} does not divide the output width {out_w}"),
        ));
    }
    let factor = out_w / w;
    let padded = g.wrap_columns(&format!("{label}:wrapped"), x, 1)?;
    let wide = g.resize(
        &format!("{label}:resized"),
        padded,
        [h, out_w + 2 * factor],
        None,
        ResizeMode::Bilinear {
            align_corners: false,
        },
    )?;
    g.slice(label, wide, 3, factor, out_w)
}

/// Widened levels `[1, C, h, W]` flattened and stacked into a sequence of `W` columns
/// of features: `[W, sum C * h]` (nodes `{label}:concat`, `{label}:features`,
/// `{label}:by_column`; each level's view `{level}:flat`).
pub fn columns(g: &mut Graph, label: &str, levels: &[(String, TensorId)]) -> Result<TensorId> {
    let mut flat = Vec::new();
    let mut width = 0;
    for (name, y) in levels {
        let s = g.shape(*y).to_vec();
        width = s[3];
        flat.push(g.reshape(&format!("{name}:flat"), *y, &[1, s[1] * s[2], width])?);
    }
    let seq = g.concat(&format!("{label}:concat"), &flat, 1)?;
    let features = g.shape(seq)[1];
    let seq = g.reshape(&format!("{label}:features"), seq, &[features, width])?;
    g.permute(&format!("{label}:by_column"), seq, &[1, 0])
}
