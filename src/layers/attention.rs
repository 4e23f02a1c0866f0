//! `nn.MultiheadAttention` (self-attention, batch 1) and the pre-norm transformer
//! encoder layer of docs/pytorch-semantics.md, shared by DPC and Deep3DLayout.

use super::linear_major;
use crate::error::{Error, Result};
use crate::graph::{Graph, TensorId};
use crate::kernels::{Activation, Major};
use crate::weights::{Init, Vars};

/// Self-attention of `x` `[L, E]` with `heads` heads, module `vs`: `in_proj_weight`
/// `(3E, E)`, `in_proj_bias`, `out_proj.{weight,bias}`.
pub fn self_attention(g: &mut Graph, vs: &Vars, x: TensorId, heads: usize) -> Result<TensorId> {
    let prefix = vs.path();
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
    let in_w = vs.get("in_proj_weight", &[3 * e, e])?;
    let in_b = vs.get_with("in_proj_bias", &[3 * e], Init::FanIn(e))?;
    // Features-major from the input projection on, so that no transpose runs between
    // the products: each head's q, k and v are dh whole rows of qkv, [heads, dh, L].
    let qkv = g.linear_major(
        &vs.step("in_proj"),
        x,
        [Major::Rows, Major::Features],
        &in_w.data,
        Some(&in_b.data),
        Activation::Identity,
    )?;
    let split = |g: &mut Graph, i: usize, name: &str| -> Result<TensorId> {
        let rows = g.slice(&vs.step(name), qkv, 0, i * e, e)?;
        g.reshape(
            &vs.step(&format!("{name}_by_head")),
            rows,
            &[heads, dh, len],
        )
    };
    let q = split(g, 0, "q")?;
    let k = split(g, 1, "k")?;
    let v = split(g, 2, "v")?;
    // The scores Q K^T unscaled, [heads, L, L]: the softmax scales them by 1/sqrt(dh)
    // as it reads them, and writes them transposed, as the product with V reads them.
    let scores = g.product(&vs.step("scores"), q, k, false, Major::Rows)?;
    let scale = 1.0 / (dh as f32).sqrt();
    let probs = g.scaled_softmax_transposed(&vs.step("softmax"), scores, scale)?;
    let ctx = g.product(&vs.step("context"), probs, v, true, Major::Features)?;
    let merged = g.reshape(&vs.step("context_merged"), ctx, &[e, len])?;
    let out_proj = vs.pp("out_proj");
    let out = linear_major(
        g,
        &out_proj,
        out_proj.path(),
        merged,
        [Major::Features, Major::Rows],
        e,
        Activation::Identity,
    )?;
    g.reshape(prefix, out, &[len, e])
}

/// `x = x + MHA(LN1(x)); x = x + Linear2(ReLU(Linear1(LN2(x))))` over `x` `[L, E]`,
/// feed-forward width `ff`; module `vs` with `norm1`, `self_attn`, `norm2`, `linear1`,
/// `linear2`.
pub fn prenorm_encoder_layer(
    g: &mut Graph,
    vs: &Vars,
    x: TensorId,
    heads: usize,
    ff: usize,
) -> Result<TensorId> {
    let e = *g.shape(x).last().expect("shapes are non-empty");
    let norm = |g: &mut Graph, name: &str, x: TensorId| -> Result<TensorId> {
        let n = vs.pp(name);
        let weight = n.get_with("weight", &[e], Init::Ones)?;
        let bias = n.get("bias", &[e])?;
        g.layer_norm(n.path(), x, Some((&weight.data, &bias.data)), 1e-5)
    };
    let n1 = norm(g, "norm1", x)?;
    let attn = self_attention(g, &vs.pp("self_attn"), n1, heads)?;
    let x1 = g.add(&vs.step("attention_residual"), x, attn)?;
    let n2 = norm(g, "norm2", x1)?;
    let (l1, l2) = (vs.pp("linear1"), vs.pp("linear2"));
    // linear1 with its ReLU, features-major into linear2 (no transpose between).
    let to_features = [Major::Rows, Major::Features];
    let relu = l1.step("relu");
    let r = linear_major(g, &l1, &relu, n2, to_features, ff, Activation::Relu)?;
    let to_rows = [Major::Features, Major::Rows];
    let f = linear_major(g, &l2, l2.path(), r, to_rows, e, Activation::Identity)?;
    g.add(vs.path(), x1, f)
}

/// The sinusoidal position encoding `[len, d]` of docs/pytorch-semantics.md, computed with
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
