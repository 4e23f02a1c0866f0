//! The driver's own ceilings for `bench --kernels` (`shaders/ceiling.wgsl`): a copy's
//! bytes per second and an FMA chain's FLOP per second, measured beside the kernels so
//! that each kernel's row reads as a share of its roofline on that driver, that day.

use bytemuck::{Pod, Zeroable};

use super::wgsl;
use crate::error::{Error, Result};
use crate::gpu::{Shader, Tier};
use crate::graph::passes::{Limits, Pass, dispatch, items_per_window, spread};
use crate::graph::{Graph, NodeIo, Op, TensorId};

pub(crate) static CEILING: Shader = Shader {
    name: "ceiling",
    tiers: &Tier::ALL,
    source: |_| wgsl(&[], include_str!("../../shaders/ceiling.wgsl")),
};

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
struct CeilingParams {
    vec4s: u32,
    iterations: u32,
    lanes: u32,
    _pad: u32,
}

/// Which ceiling a probe measures.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Ceiling {
    Copy,
    /// FMA chains of this many steps per lane (at least one).
    Fma {
        iterations: u32,
    },
}

impl Op for Ceiling {
    fn plan(&self, limits: &Limits, node: &str, io: &NodeIo) -> Result<Vec<Pass>> {
        let len = io.output_len as u64;
        items_per_window(limits, len, node, "a ceiling probe must fit one binding")?;
        let vec4s = len / 4;
        // Four vec4s a lane (shaders/ceiling.wgsl).
        let workgroups = vec4s.div_ceil(4 * 64);
        let [wx, wy] = spread(workgroups, node)?;
        let iterations = match *self {
            Ceiling::Copy => 0,
            Ceiling::Fma { iterations } => iterations,
        };
        let params = CeilingParams {
            vec4s: vec4s as u32,
            iterations,
            lanes: wx * wy * 64,
            _pad: 0,
        };
        let bindings = vec![
            limits.window(io.input, 0, len).0,
            limits.window(io.output, 0, len).0,
        ];
        Ok(vec![dispatch(&CEILING, &params, bindings, [wx, wy, 1])])
    }
}

impl Graph {
    /// A probe of `ceiling` over `x` (a whole number of vec4s within one binding): a
    /// tensor of its shape.
    pub(crate) fn ceiling(
        &mut self,
        label: &str,
        x: TensorId,
        ceiling: Ceiling,
    ) -> Result<TensorId> {
        let shape = self.shape(x).to_vec();
        let len: usize = shape.iter().product();
        if len % 4 != 0 {
            return Err(Error::shape(label, "a ceiling probe takes whole vec4s"));
        }
        let flops = match ceiling {
            Ceiling::Copy => 0,
            Ceiling::Fma { iterations } => len as u64 * 4 * 2 * u64::from(iterations),
        };
        self.add_node(label, ceiling, vec![x], shape, flops)
    }
}
