//! `shaders/copy.wgsl`: strided 4-D copies (permute, concat, slice); contiguous
//! pieces become plain buffer copies, which have no binding-size limit.

use bytemuck::{Pod, Zeroable};

use super::{Buf, Kernel, Limits, Pass, dispatch, items_per_window, spread};
use crate::error::Result;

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
    /// Elements of the whole tensor (the binding covers it).
    pub len: u64,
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
    let len: u64 = shape.iter().map(|&d| d as u64).product();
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
    items_per_window(
        limits,
        src.len,
        node,
        "a strided copy's source must fit one binding",
    )?;
    items_per_window(
        limits,
        dst.len,
        node,
        "a strided copy's destination must fit one binding",
    )?;
    let (src_bind, src_base) = limits.window(src.buf, 0, src.len);
    let (dst_bind, dst_base) = limits.window(dst.buf, 0, dst.len);
    let groups = len.div_ceil(64);
    let [wx, wy] = spread(groups, node)?;
    let u = |v: [u64; 4]| v.map(|x| x as u32);
    let params = CopyParams {
        shape: shape.map(|d| d as u32),
        src_stride: u(src.stride),
        dst_stride: u(dst.stride),
        src_base: src_base + src.offset as u32,
        dst_base: dst_base + dst.offset as u32,
        len: len as u32,
        _pad: 0,
    };
    Ok(vec![dispatch(
        Kernel::Copy,
        &params,
        vec![src_bind, dst_bind],
        [wx, wy, 1],
    )])
}
