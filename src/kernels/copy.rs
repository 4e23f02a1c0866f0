//! `shaders/copy.wgsl`: strided 4-D copies (permute, concat, slice); contiguous
//! pieces become plain buffer copies, which have no binding-size limit.

use bytemuck::{Pod, Zeroable};

use super::{Buf, Kernel, Limits, Pass, dispatch, spread};
use crate::error::{Error, Result};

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

pub(crate) fn plan(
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
            Kernel::Copy,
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
