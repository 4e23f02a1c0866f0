//! `nn.MultiheadAttention` (self-attention, batch 1) and the pre-norm transformer
//! encoder layer of pytorch-semantics.md, shared by DPC and Deep3DLayout.

use super::linear;
use crate::error::{Error, Result};
use crate::graph::{Graph, TensorId};
use crate::kernels::Activation;
use crate::weights::Weights;

/// Self-attention of `x` `[L, E]` with `heads` heads; weights `{prefix}.in_proj_weight`
/// `(3E, E)`, `{prefix}.in_proj_bias`, `{prefix}.out_proj.{weight,bias}`.
pub fn self_attention(
    g: &mut Graph,
    w: &Weights,
    prefix: &str,
    x: TensorId,
    heads: usize,
) -> Result<TensorId> {
    let [len, e] = match *g.shape(x) {
        [l, e] => [l, e],
        ref s => {
            return Err(Error::shape(
                prefix,
                format!("attention takes [L, E], got {s:?}"),
            ));
        }
    };
    if heads == 0 || e % heads != 0 {
        return Err(Error::shape(
            prefix,
            format!("{e} features do not split into {heads} heads"),
        ));
    }
    let dh = e / heads;
    let in_w = w.get_shaped(&format!("{prefix}.in_proj_weight"), &[3 * e, e])?;
    let in_b = w.get_shaped(&format!("{prefix}.in_proj_bias"), &[3 * e])?;
    let qkv = g.linear(
        &format!("{prefix}:in_proj"),
        x,
        &in_w.data,
        Some(&in_b.data),
        Activation::Identity,
    )?;
    // [L, E] slices -> [heads, L, dh]
    let split = |g: &mut Graph, i: usize, name: &str| -> Result<TensorId> {
        let part = g.slice(&format!("{prefix}:{name}"), qkv, 1, i * e, e)?;
        let view = g.reshape(&format!("{prefix}:{name}_heads"), part, &[len, heads, dh])?;
        g.permute(&format!("{prefix}:{name}_by_head"), view, &[1, 0, 2])
    };
    let q = split(g, 0, "q")?;
    let k = split(g, 1, "k")?;
    let v = split(g, 2, "v")?;
    let scores = g.matmul(
        &format!("{prefix}:scores"),
        q,
        k,
        true,
        1.0 / (dh as f32).sqrt(),
    )?;
    let probs = g.softmax(&format!("{prefix}:softmax"), scores)?;
    let ctx = g.matmul(&format!("{prefix}:context"), probs, v, false, 1.0)?;
    let by_token = g.permute(&format!("{prefix}:context_by_token"), ctx, &[1, 0, 2])?;
    let merged = g.reshape(&format!("{prefix}:context_merged"), by_token, &[len, e])?;
    let out = linear(
        g,
        w,
        &format!("{prefix}.out_proj"),
        merged,
        Activation::Identity,
    )?;
    g.reshape(prefix, out, &[len, e])
}

/// `x = x + MHA(LN1(x)); x = x + Linear2(ReLU(Linear1(LN2(x))))` over `x` `[L, E]`;
/// weights `{prefix}.{norm1,self_attn,norm2,linear1,linear2}.*`.
pub fn prenorm_encoder_layer(
    g: &mut Graph,
    w: &Weights,
    prefix: &str,
    x: TensorId,
    heads: usize,
) -> Result<TensorId> {
    let e = *g.shape(x).last().expect("shapes are non-empty");
    let norm = |g: &mut Graph, name: &str, x: TensorId| -> Result<TensorId> {
        let p = format!("{prefix}.{name}");
        let weight = w.get_shaped(&format!("{p}.weight"), &[e])?;
        let bias = w.get_shaped(&format!("{p}.bias"), &[e])?;
        g.layer_norm(&p, x, Some((&weight.data, &bias.data)), 1e-5)
    };
    let n1 = norm(g, "norm1", x)?;
    let attn = self_attention(g, w, &format!("{prefix}.self_attn"), n1, heads)?;
    let x1 = g.add(&format!("{prefix}:attention_residual"), x, attn)?;
    let n2 = norm(g, "norm2", x1)?;
    let h = linear(g, w, &format!("{prefix}.linear1"), n2, Activation::Identity)?;
    let r = g.activation(&format!("{prefix}:relu"), h, Activation::Relu)?;
    let f = linear(g, w, &format!("{prefix}.linear2"), r, Activation::Identity)?;
    g.add(prefix, x1, f)
}

/// The sinusoidal position encoding `[len, d]` of pytorch-semantics.md, computed with
/// PyTorch's float32 operations in the same order (the arguments reach thousands of
/// radians, where one rounding of the argument already moves sin by 1e-4).
pub fn sinusoidal_encoding(len: usize, d: usize) -> Vec<f32> {
    let scale = (-(10000f64).ln() / d as f64) as f32;
    let div: Vec<f32> = (0..d.div_ceil(2))
        .map(|i| f64::from((2 * i) as f32 * scale).exp() as f32)
        .collect();
    let mut pe = vec![0.0; len * d];
    for pos in 0..len {
        for (i, &dv) in div.iter().enumerate() {
            let arg = f64::from(pos as f32 * dv);
            pe[pos * d + 2 * i] = arg.sin() as f32;
            if 2 * i + 1 < d {
                pe[pos * d + 2 * i + 1] = arg.cos() as f32;
            }
        }
    }
    pe
}
