//! `shaders/copy.wgsl`: strided 4-D copies (permute, concat, slice); contiguous
//! pieces become plain buffer copies, which have no binding-size limit. And
//! `shaders/to_texels.wgsl`: a tensor copied into the node's texel scratch.

use bytemuck::{Pod, Zeroable};

use super::{TEXELS, wgsl};
use crate::error::{Error, Result};
use crate::gpu::{Shader, Tier};
use crate::graph::passes::{
    Binding, Buf, Limits, Pass, TEXELS_PER_ROW, TexelScratch, dispatch, spread, texel_rows,
};
use crate::graph::{Graph, NodeIo, Op, TensorId};

pub(crate) static COPY: Shader = Shader {
    name: "copy",
    tiers: &Tier::ALL,
    source: |_| wgsl(&[], include_str!("../../shaders/copy.wgsl")),
};

pub(crate) static TO_TEXELS: Shader = Shader {
    name: "to_texels",
    tiers: &[Tier::Cpu],
    source: |_| wgsl(&[TEXELS], include_str!("../../shaders/to_texels.wgsl")),
};

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
struct ToTexelsParams {
    src_base: u32,
    first: u32,
    len: u32,
    _pad: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct CopyParams {
    shape: [u32; 4],
    src_stride: [u32; 4],
    dst_stride: [u32; 4],
    src_base: u32,
    dst_base: u32,
    len: u32,
    _pad: u32,
}

/// A strided view: element `i` (4-D index) lives at `offset + dot(i, stride)`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Strided {
    pub buf: Buf,
    pub offset: u64,
    pub stride: [u64; 4],
}

/// Row-major strides of a 4-D shape.
pub(crate) fn contiguous_strides(shape: [usize; 4]) -> [u64; 4] {
    let mut s = [1u64; 4];
    for k in (0..3).rev() {
        s[k] = s[k + 1] * shape[k + 1] as u64;
    }
    s
}

impl Graph {
    /// `x.permute(perm)` made contiguous (up to 4 axes).
    pub fn permute(&mut self, label: &str, x: TensorId, perm: &[usize]) -> Result<TensorId> {
        let shape = self.shape(x).to_vec();
        let rank = shape.len();
        let mut seen = vec![false; rank];
        if rank > 4
            || perm.len() != rank
            || perm
                .iter()
                .any(|&p| p >= rank || std::mem::replace(&mut seen[p], true))
        {
            return Err(Error::shape(
                label,
                format!("{perm:?} is not a permutation of {rank} axes"),
            ));
        }
        let out_shape: Vec<usize> = perm.iter().map(|&p| shape[p]).collect();
        let src_strides = contiguous_strides(pad4(&shape));
        let off = 4 - rank;
        // Output axis i reads input axis perm[i].
        let mut stride = [0u64; 4];
        for (i, &p) in perm.iter().enumerate() {
            stride[off + i] = src_strides[off + p];
        }
        let copy_shape = pad4(&out_shape);
        let src = Strided {
            buf: Buf::Tensor(x.0),
            offset: 0,
            stride,
        };
        let out = TensorId(self.tensors.len());
        let dst = Strided {
            buf: Buf::Tensor(out.0),
            offset: 0,
            stride: contiguous_strides(copy_shape),
        };
        self.add_node(
            label,
            Copies(vec![(copy_shape, src, dst)]),
            vec![x],
            out_shape,
            0,
        )
    }

    /// `x` `[N, C, H, W]` padded circularly by `p` columns on each side (its last `p`
    /// columns prepended, its first `p` appended): `[N, C, H, W + 2p]`.
    pub fn wrap_columns(&mut self, label: &str, x: TensorId, p: usize) -> Result<TensorId> {
        let [n, c, h, w] = self.nchw(label, x)?;
        if p > w {
            return Err(Error::shape(
                label,
                format!("circular padding of {p} needs a larger width than {w}"),
            ));
        }
        let out = TensorId(self.tensors.len());
        let (src_strides, dst_strides) = (
            contiguous_strides([n, c, h, w]),
            contiguous_strides([n, c, h, w + 2 * p]),
        );
        // (columns, first source column, first destination column)
        let copies = [(p, w - p, 0), (w, 0, p), (p, 0, p + w)]
            .into_iter()
            .map(|(cols, from, to)| {
                let src = Strided {
                    buf: Buf::Tensor(x.0),
                    offset: from as u64,
                    stride: src_strides,
                };
                let dst = Strided {
                    buf: Buf::Tensor(out.0),
                    offset: to as u64,
                    stride: dst_strides,
                };
                ([n, c, h, cols], src, dst)
            })
            .collect();
        self.add_node(label, Copies(copies), vec![x], vec![n, c, h, w + 2 * p], 0)
    }

    /// `torch.cat(xs, axis)`.
    pub fn concat(&mut self, label: &str, xs: &[TensorId], axis: usize) -> Result<TensorId> {
        let Some(&first) = xs.first() else {
            return Err(Error::shape(label, "concat of nothing"));
        };
        let base = self.shape(first).to_vec();
        let rank = base.len();
        if axis >= rank || rank > 4 {
            return Err(Error::shape(
                label,
                format!("axis {axis} of a rank-{rank} tensor"),
            ));
        }
        let mut out_shape = base.clone();
        out_shape[axis] = 0;
        for &x in xs {
            let s = self.shape(x);
            if s.len() != rank || (0..rank).any(|k| k != axis && s[k] != base[k]) {
                return Err(Error::shape(
                    label,
                    format!("cannot concatenate {:?} with {base:?} along {axis}", s),
                ));
            }
            out_shape[axis] += s[axis];
        }
        let out = TensorId(self.tensors.len());
        let dst_strides = contiguous_strides(pad4(&out_shape));
        let ax = 4 - rank + axis;
        let mut copies = Vec::new();
        let mut at = 0u64;
        for &x in xs {
            let s = pad4(self.shape(x));
            let src = Strided {
                buf: Buf::Tensor(x.0),
                offset: 0,
                stride: contiguous_strides(s),
            };
            let dst = Strided {
                buf: Buf::Tensor(out.0),
                offset: at * dst_strides[ax],
                stride: dst_strides,
            };
            copies.push((s, src, dst));
            at += s[ax] as u64;
        }
        self.add_node(label, Copies(copies), xs.to_vec(), out_shape, 0)
    }

    /// `x.narrow(axis, start, len)` made contiguous.
    pub fn slice(
        &mut self,
        label: &str,
        x: TensorId,
        axis: usize,
        start: usize,
        len: usize,
    ) -> Result<TensorId> {
        let shape = self.shape(x).to_vec();
        let rank = shape.len();
        if axis >= rank || rank > 4 || len == 0 || start + len > shape[axis] {
            return Err(Error::shape(
                label,
                format!("slice {start}..{} of axis {axis} of {shape:?}", start + len),
            ));
        }
        let mut out_shape = shape.clone();
        out_shape[axis] = len;
        let src_strides = contiguous_strides(pad4(&shape));
        let ax = 4 - rank + axis;
        let copy_shape = pad4(&out_shape);
        let src = Strided {
            buf: Buf::Tensor(x.0),
            offset: start as u64 * src_strides[ax],
            stride: src_strides,
        };
        let out = TensorId(self.tensors.len());
        let dst = Strided {
            buf: Buf::Tensor(out.0),
            offset: 0,
            stride: contiguous_strides(copy_shape),
        };
        self.add_node(
            label,
            Copies(vec![(copy_shape, src, dst)]),
            vec![x],
            out_shape,
            0,
        )
    }
}

/// Left-pads a shape of rank <= 4 with ones.
fn pad4(shape: &[usize]) -> [usize; 4] {
    let mut s = [1; 4];
    s[4 - shape.len()..].copy_from_slice(shape);
    s
}

/// Strided copies of a node's inputs into its output: boxes of `shape`, each read
/// from `src` and written to `dst` (permute, concat, slice).
#[derive(Clone, Debug)]
pub(crate) struct Copies(pub Vec<([usize; 4], Strided, Strided)>);

impl Op for Copies {
    fn plan(&self, limits: &Limits, node: &str, _io: &NodeIo) -> Result<Vec<Pass>> {
        let mut passes = Vec::new();
        for &(shape, src, dst) in &self.0 {
            passes.extend(plan_box(limits, node, shape, src, dst)?);
        }
        Ok(passes)
    }
}

fn plan_box(
    limits: &Limits,
    node: &str,
    shape: [usize; 4],
    src: Strided,
    dst: Strided,
) -> Result<Vec<Pass>> {
    let contiguous = contiguous_strides(shape);
    // The last k axes are contiguous in both: copy blocks of them with copy_buffer_to_buffer.
    let inner = (0..4)
        .rev()
        .take_while(|&k| src.stride[k] == contiguous[k] && dst.stride[k] == contiguous[k])
        .last();
    if let Some(k) = inner {
        let block: u64 = shape[k..].iter().map(|&d| d as u64).product();
        let outer: u64 = shape[..k].iter().map(|&d| d as u64).product();
        if block >= 1024 || outer == 1 {
            let mut passes = Vec::new();
            for o in 0..outer {
                // Decompose the outer index over axes 0..k.
                let (mut rest, mut s_off, mut d_off) = (o, src.offset, dst.offset);
                for ax in (0..k).rev() {
                    let i = rest % shape[ax] as u64;
                    rest /= shape[ax] as u64;
                    s_off += i * src.stride[ax];
                    d_off += i * dst.stride[ax];
                }
                passes.push(Pass::Copy {
                    src: src.buf,
                    src_offset: s_off * 4,
                    dst: dst.buf,
                    dst_offset: d_off * 4,
                    size: block * 4,
                });
            }
            return Ok(passes);
        }
    }
    // A box of the index space whose source and destination spans each fit one
    // binding window is one dispatch; a larger one is halved along the axis that
    // spreads the offending side most (a transpose too large for one binding becomes
    // tiles).
    let window = limits.window_elems();
    let mut passes = Vec::new();
    let mut boxes = vec![([0u64; 4], shape.map(|d| d as u64))];
    while let Some((origin, extent)) = boxes.pop() {
        if extent.contains(&0) {
            continue;
        }
        let (src_span, dst_span) = (span(extent, src.stride), span(extent, dst.stride));
        if src_span > window || dst_span > window {
            let stride = if src_span > window {
                src.stride
            } else {
                dst.stride
            };
            let Some(axis) = (0..4)
                .filter(|&k| extent[k] > 1)
                .max_by_key(|&k| (extent[k] - 1) * stride[k])
            else {
                return Err(Error::TooLarge {
                    tensor: node.to_string(),
                    bytes: src_span.max(dst_span) * 4,
                    limit: limits.max_binding,
                    why: "a strided copy's element cannot be bound",
                });
            };
            let half = extent[axis] / 2;
            let (mut lower, mut upper) = (extent, origin);
            lower[axis] = half;
            upper[axis] += half;
            let mut rest = extent;
            rest[axis] -= half;
            boxes.push((origin, lower));
            boxes.push((upper, rest));
            continue;
        }
        let at = |v: Strided| v.offset + (0..4).map(|k| origin[k] * v.stride[k]).sum::<u64>();
        let (src_bind, src_base) = limits.window(src.buf, at(src), src_span);
        let (dst_bind, dst_base) = limits.window(dst.buf, at(dst), dst_span);
        let len: u64 = extent.iter().product();
        let [wx, wy] = spread(len.div_ceil(64), node)?;
        let u = |v: [u64; 4]| v.map(|x| x as u32);
        let params = CopyParams {
            shape: u(extent),
            src_stride: u(src.stride),
            dst_stride: u(dst.stride),
            src_base,
            dst_base,
            len: len as u32,
            _pad: 0,
        };
        passes.push(dispatch(
            &COPY,
            &params,
            vec![src_bind, dst_bind],
            [wx, wy, 1],
        ));
    }
    Ok(passes)
}

/// Elements from the first to the last that a box of `extent` reaches with `stride`.
fn span(extent: [u64; 4], stride: [u64; 4]) -> u64 {
    1 + (0..4).map(|k| (extent[k] - 1) * stride[k]).sum::<u64>()
}

/// Copies `elems` floats (a multiple of 4) of the tensor `src` from element `start`
/// into the node's texel scratch `role` ([`Buf::ScratchTexels`]), one dispatch per
/// binding window; returns the passes and the texels' binding, or `None` where the
/// device's textures cannot hold them (the caller then reads the tensor as a buffer).
pub(crate) fn to_texels(
    limits: &Limits,
    node: &str,
    src: Buf,
    (start, elems): (u64, u64),
    role: TexelScratch,
) -> Result<Option<(Vec<Pass>, Binding)>> {
    debug_assert!(elems % 4 == 0, "whole texels");
    let rows = texel_rows(elems);
    if rows > limits.max_texture_rows {
        return Ok(None);
    }
    let texels = Binding {
        buf: Buf::ScratchTexels(role),
        offset: 0,
        size: rows * TEXELS_PER_ROW * 16,
    };
    let per_window = limits.window_elems() / 4 * 4;
    let mut passes = Vec::new();
    for first in (0..elems).step_by(per_window as usize) {
        let len = per_window.min(elems - first);
        let (bind, src_base) = limits.window(src, start + first, len);
        let params = ToTexelsParams {
            src_base,
            first: (first / 4) as u32,
            len: (len / 4) as u32,
            _pad: 0,
        };
        let [wx, wy] = spread((len / 4).div_ceil(64), node)?;
        passes.push(dispatch(
            &TO_TEXELS,
            &params,
            vec![bind, texels],
            [wx, wy, 1],
        ));
    }
    Ok(Some((passes, texels)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tensor larger than one binding window is copied window by window, each to
    /// the texels that follow the last; one the textures cannot hold is left a buffer.
    #[test]
    fn to_texels_covers_the_tensor_window_by_window() {
        // Windows of 1024 floats: 256 texels.
        let limits = Limits {
            max_binding: 256 + 4096,
            alignment: 256,
            max_texture_rows: 1,
            tier: Tier::Cpu,
            halves: false,
        };
        let role = TexelScratch::Weights;
        let (passes, texels) = to_texels(&limits, "t", Buf::Tensor(0), (1000, 2600), role)
            .unwrap()
            .expect("2600 floats fit one row of texels");
        let windows: Vec<(u64, u32, u32, u32)> = passes
            .iter()
            .map(|pass| match pass {
                Pass::Dispatch {
                    params, bindings, ..
                } => {
                    let p: ToTexelsParams = bytemuck::pod_read_unaligned(params);
                    (bindings[0].offset, p.src_base, p.first, p.len)
                }
                Pass::Copy { .. } => panic!("texels are stored by a kernel"),
            })
            .collect();
        // From element 1000: bytes 4000, 8096 and 12192, in bindings at 256-byte offsets.
        let want = [
            (3840, 40, 0, 256),
            (7936, 40, 256, 256),
            (12032, 40, 512, 138),
        ];
        assert_eq!(windows, want);
        let bytes = TEXELS_PER_ROW * 16;
        assert_eq!((texels.buf, texels.size), (Buf::ScratchTexels(role), bytes));
        let two_rows = (0, 4 * TEXELS_PER_ROW + 4);
        let too_large = to_texels(&limits, "t", Buf::Tensor(0), two_rows, role).unwrap();
        assert!(too_large.is_none());
    }
}
