//! The convolution kernels: dense and grouped (`conv2d.wgsl` on the cpu tier,
//! `conv2d_tiled.wgsl` and the split reduction's sum on the gpu tier) and depthwise.
//! Apart so that the planners below the graph node name them without importing the
//! node's module.

use super::weights::CO_GROUP;
use crate::gpu::{Shader, Tier};
use crate::kernels::{BROADCAST8, INPUT_BUFFER, TEXELS, VEC4_LOADS, wgsl};

const PARAMS: &str = include_str!("../../../shaders/conv2d_params.wgsl");
const COLUMNS: &str = include_str!("../../../shaders/conv_columns.wgsl");

/// The cpu tier's convolution, one static per channel groups a lane (1, 2 or 4) and
/// source of the weights and the input (buffers, or both texels); and one for blocks
/// of at most 8 channels, whose lanes compute only the first 8 of their group's 32
/// (texels only: where they are buffers, the full group serves).
macro_rules! cpu_conv2d {
    ($static:ident, $name:literal, $groups:literal, $channels:expr, $weights:expr) => {
        pub(crate) static $static: Shader = Shader {
            name: $name,
            tiers: &[Tier::Cpu],
            source: |subgroups| {
                let lane = format!(
                    "const GROUPS_PER_LANE: u32 = {}u;\nconst LANE_CHANNELS: u32 = {}u;",
                    $groups, $channels
                );
                cpu_conv2d(subgroups, &lane, $weights)
            },
        };
    };
}

/// Output channels a lane of [`CONV2D_NARROW_TEXELS`] computes.
pub(crate) const NARROW_CHANNELS: u64 = 8;

cpu_conv2d!(CONV2D, "conv2d", 1, CO_GROUP, WEIGHTS_BUFFER);
cpu_conv2d!(CONV2D_TEXELS, "conv2d_texels", 1, CO_GROUP, WEIGHTS_TEXELS);
cpu_conv2d!(CONV2D_X2, "conv2d_x2", 2, CO_GROUP, WEIGHTS_BUFFER);
cpu_conv2d!(
    CONV2D_X2_TEXELS,
    "conv2d_x2_texels",
    2,
    CO_GROUP,
    WEIGHTS_TEXELS
);
cpu_conv2d!(CONV2D_X4, "conv2d_x4", 4, CO_GROUP, WEIGHTS_BUFFER);
cpu_conv2d!(
    CONV2D_X4_TEXELS,
    "conv2d_x4_texels",
    4,
    CO_GROUP,
    WEIGHTS_TEXELS
);
cpu_conv2d!(
    CONV2D_NARROW_TEXELS,
    "conv2d_narrow_texels",
    1,
    NARROW_CHANNELS,
    WEIGHTS_TEXELS
);

/// The cpu tier's convolution for a block of `groups` channel groups whose channels
/// end `channels_end` into the first group, and the channel groups a lane of it
/// takes: four from three groups on (three in four slots cost less than two pairs,
/// measured), else as many as there are; the weights and the input read as texels
/// where `texels`, and then only 8 channels a lane where the block has no more.
pub(crate) fn cpu_conv2d_shader(
    groups: usize,
    channels_end: u64,
    texels: bool,
) -> (&'static Shader, usize) {
    let per_lane = match groups {
        1 => 1,
        2 => 2,
        _ => 4,
    };
    let narrow = groups == 1 && channels_end <= NARROW_CHANNELS;
    let shader = match (per_lane, texels) {
        (1, true) if narrow => &CONV2D_NARROW_TEXELS,
        (1, false) => &CONV2D,
        (1, true) => &CONV2D_TEXELS,
        (2, false) => &CONV2D_X2,
        (2, true) => &CONV2D_X2_TEXELS,
        (_, false) => &CONV2D_X4,
        (_, true) => &CONV2D_X4_TEXELS,
    };
    (shader, per_lane)
}

const WEIGHTS_BUFFER: &str = include_str!("../../../shaders/conv2d_weights_buffer.wgsl");
const WEIGHTS_TEXELS: &str = include_str!("../../../shaders/conv2d_weights_texels.wgsl");
const INPUT_TEXELS: &str = include_str!("../../../shaders/input_texels.wgsl");

fn cpu_conv2d(subgroups: bool, lane: &str, weights: &str) -> String {
    // Weights as texels come with the input as texels.
    let (texels, input) = if weights == WEIGHTS_TEXELS {
        (TEXELS, INPUT_TEXELS)
    } else {
        ("", INPUT_BUFFER)
    };
    let mut variant = vec![texels, input, VEC4_LOADS, COLUMNS, PARAMS, weights, lane];
    if subgroups {
        variant.extend([
            BROADCAST8,
            include_str!("../../../shaders/conv2d_subgroup.wgsl"),
        ]);
    } else {
        variant.push(include_str!(
            "../../../shaders/conv2d_without_subgroups.wgsl"
        ));
    }
    wgsl(&variant, include_str!("../../../shaders/conv2d.wgsl"))
}

/// The gpu tier's convolution.
pub(crate) static CONV2D_TILED: Shader = Shader {
    name: "conv2d_tiled",
    tiers: &[Tier::Gpu],
    source: |_| {
        wgsl(
            &[INPUT_BUFFER, VEC4_LOADS, COLUMNS, PARAMS, WEIGHTS_BUFFER],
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
            &[INPUT_BUFFER, VEC4_LOADS, COLUMNS, PARAMS, WEIGHTS_BUFFER],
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
            &[INPUT_BUFFER, VEC4_LOADS, COLUMNS, DEPTHWISE_EPILOGUE],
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
