//! The convolution kernels: dense and grouped (`conv2d.wgsl` on the cpu tier,
//! `conv2d_tiled.wgsl` and the split reduction's sum on the gpu tier) and depthwise.
//! Apart so that the planners below the graph node name them without importing the
//! node's module.

use crate::gpu::{Shader, Tier};
use crate::kernels::{BROADCAST8, VEC4_LOADS, wgsl};

const PARAMS: &str = include_str!("../../../shaders/conv2d_params.wgsl");

/// The cpu tier's convolution.
pub(crate) static CONV2D: Shader = Shader {
    name: "conv2d",
    tiers: &[Tier::Cpu],
    source: |subgroups| {
        let variant: &[&str] = if subgroups {
            &[
                VEC4_LOADS,
                PARAMS,
                BROADCAST8,
                include_str!("../../../shaders/conv2d_subgroup.wgsl"),
            ]
        } else {
            &[
                VEC4_LOADS,
                PARAMS,
                include_str!("../../../shaders/conv2d_without_subgroups.wgsl"),
            ]
        };
        wgsl(variant, include_str!("../../../shaders/conv2d.wgsl"))
    },
};

/// The gpu tier's convolution.
pub(crate) static CONV2D_TILED: Shader = Shader {
    name: "conv2d_tiled",
    tiers: &[Tier::Gpu],
    source: |_| {
        wgsl(
            &[VEC4_LOADS, PARAMS],
            include_str!("../../../shaders/conv2d_tiled.wgsl"),
        )
    },
};

/// The gpu tier's sum of a split reduction's partial sums, through the epilogue.
pub(crate) static CONV2D_SPLIT_SUM: Shader = Shader {
    name: "conv2d_split_sum",
    tiers: &[Tier::Gpu],
    source: |_| {
        wgsl(
            &[VEC4_LOADS, PARAMS],
            include_str!("../../../shaders/conv2d_split_sum.wgsl"),
        )
    },
};

/// The depthwise convolution of kernels the tiers' own do not take: the cpu tier's
/// beyond 8x8 (or 29 input columns for 8 outputs), the gpu tier's where the input of
/// even a 2-row tile would not fit its workgroup memory (square kernels from 13 at
/// stride 2, from 23 at stride 1).
pub(crate) static DEPTHWISE_CONV2D: Shader = Shader {
    name: "depthwise_conv2d",
    tiers: &Tier::ALL,
    source: |_| {
        wgsl(
            &[VEC4_LOADS, DEPTHWISE_EPILOGUE],
            include_str!("../../../shaders/depthwise_conv2d.wgsl"),
        )
    },
};

/// The depthwise kernels' bias, activation and residual, and stores.
const DEPTHWISE_EPILOGUE: &str = include_str!("../../../shaders/depthwise_epilogue.wgsl");

/// The tiled depthwise kernels' Params and bindings.
const DEPTHWISE_TILES: &str = include_str!("../../../shaders/depthwise_tiles.wgsl");

/// The cpu tier's depthwise convolution: strips of 8 columns down which each lane
/// keeps the input rows it reads.
pub(crate) static DEPTHWISE_CONV2D_STRIPS: Shader = Shader {
    name: "depthwise_conv2d_strips",
    tiers: &[Tier::Cpu],
    source: |_| {
        wgsl(
            &[DEPTHWISE_TILES, DEPTHWISE_EPILOGUE],
            include_str!("../../../shaders/depthwise_conv2d_strips.wgsl"),
        )
    },
};

/// The gpu tier's depthwise convolution: input tiles staged in workgroup memory.
pub(crate) static DEPTHWISE_CONV2D_TILED: Shader = Shader {
    name: "depthwise_conv2d_tiled",
    tiers: &[Tier::Gpu],
    source: |_| {
        wgsl(
            &[DEPTHWISE_TILES, DEPTHWISE_EPILOGUE],
            include_str!("../../../shaders/depthwise_conv2d_tiled.wgsl"),
        )
    },
};
