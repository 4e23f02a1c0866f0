//! The convolution kernels (dense, grouped, depthwise; every padding mode, stride
//! (2,1), folded batch norm, fused epilogues, upsampled rows) and linear layers against
//! a plain CPU reference (f64 sums) on random data over awkward shapes: odd sizes, width
//! 1, channel counts that are not multiples of 4 or of the 32-channel group.
//!
//! Tolerances: the GPU sums in f32 in another order than the f64 reference. Measured
//! on lavapipe (`PANO_REPORT_ERRORS=1`), conv and linear errors stay below 1.1e-6
//! relative to max|ref| for these reduction lengths (<= 864), on both tiers and with
//! the gpu tier's split reductions; 1e-5 leaves margin without hiding an indexing bug,
//! which shows as errors of order 1.

use pano_gpu::{Activation, BatchNorm, Conv2d, Gpu, Graph, HostTensor, Major, PadMode};

use crate::common::{
    activate, assert_close, pad_index, random, run_graph_on, run_graph_with_memory, tiers,
};

pub const CONV_RTOL: f32 = 1e-5;
pub const CONV_ATOL: f32 = 1e-6;

#[derive(Clone)]
struct ConvCase {
    shape: [usize; 4],
    cout: usize,
    kernel: [usize; 2],
    stride: [usize; 2],
    padding: [usize; 2],
    /// Padding after the last row / column where it differs (TensorFlow's SAME).
    padding_end: Option<[usize; 2]>,
    mode: [PadMode; 2],
    groups: usize,
    activation: Activation,
    residual: bool,
    /// Multiply the activated output by a tensor (gated convolutions).
    gate: bool,
    bias: bool,
    /// The input upsampled x2 along H (nearest) first, by `conv2d_upsampled_rows`.
    upsample_rows: bool,
}

impl Default for ConvCase {
    fn default() -> Self {
        Self {
            shape: [1, 5, 9, 11],
            cout: 7,
            kernel: [3, 3],
            stride: [1, 1],
            padding: [1, 1],
            padding_end: None,
            mode: [PadMode::Zeros; 2],
            groups: 1,
            activation: Activation::Identity,
            residual: false,
            gate: false,
            bias: true,
            upsample_rows: false,
        }
    }
}

/// PyTorch's conv2d (+ residual, activation, gate) on the CPU, in f64.
fn conv_cpu(
    c: &ConvCase,
    x: &[f32],
    w: &[f32],
    b: Option<&[f32]>,
    (res, gate): (Option<&[f32]>, Option<&[f32]>),
) -> (Vec<f32>, [usize; 4]) {
    let [n, cin, h, wd] = c.shape;
    let [kh, kw] = c.kernel;
    let end = c.padding_end.unwrap_or(c.padding);
    let oh = (h + c.padding[0] + end[0] - kh) / c.stride[0] + 1;
    let ow = (wd + c.padding[1] + end[1] - kw) / c.stride[1] + 1;
    let (cin_g, cout_g) = (cin / c.groups, c.cout / c.groups);
    let mut out = vec![0.0f32; n * c.cout * oh * ow];
    for b_ in 0..n {
        for co in 0..c.cout {
            let g = co / cout_g;
            for oy in 0..oh {
                for ox in 0..ow {
                    let mut acc = b.map_or(0.0, |b| f64::from(b[co]));
                    for ci in 0..cin_g {
                        for ky in 0..kh {
                            let iy = (oy * c.stride[0] + ky) as isize - c.padding[0] as isize;
                            let Some(iy) = pad_index(iy, h, c.mode[0]) else {
                                continue;
                            };
                            for kx in 0..kw {
                                let ix = (ox * c.stride[1] + kx) as isize - c.padding[1] as isize;
                                let Some(ix) = pad_index(ix, wd, c.mode[1]) else {
                                    continue;
                                };
                                let xv = x[((b_ * cin + g * cin_g + ci) * h + iy) * wd + ix];
                                let wv = w[((co * cin_g + ci) * kh + ky) * kw + kx];
                                acc += f64::from(xv) * f64::from(wv);
                            }
                        }
                    }
                    let o = ((b_ * c.cout + co) * oh + oy) * ow + ox;
                    if let Some(r) = res {
                        acc += f64::from(r[o]);
                    }
                    let y = activate(acc, &c.activation, co);
                    out[o] = gate.map_or(y, |g| y * f64::from(g[o])) as f32;
                }
            }
        }
    }
    (out, [n, c.cout, oh, ow])
}

/// The engine's convolution of `c` against `conv_cpu`; with `upsample_rows`, against
/// the CPU convolution of the input with every row repeated (`c.shape` is the input
/// before upsampling).
fn check_conv(name: &str, c: ConvCase) {
    check_conv_on(name, c, &[tiers()]);
}

/// A long reduction over few output tiles: the gpu tier splits it into parts run side
/// by side (partial sums in the working memory), then adds them through the epilogue.
#[test]
fn conv_split_reduction_on_the_gpu_tier() {
    let slopes = random(5, 70);
    let cases = [
        (
            "3x3 96 -> 70 at 6x10, batch 2, residual, PReLU: 3 parts of 288",
            ConvCase {
                shape: [2, 96, 6, 10],
                cout: 70,
                activation: Activation::Prelu(slopes),
                residual: true,
                ..Default::default()
            },
        ),
        (
            "1x1 600 -> 40 at 4x7 (vec4 inputs), sigmoid times a gate: parts of 304 and 296",
            ConvCase {
                shape: [1, 600, 4, 7],
                cout: 40,
                kernel: [1, 1],
                padding: [0, 0],
                activation: Activation::Sigmoid,
                gate: true,
                ..Default::default()
            },
        ),
    ];
    for (name, case) in cases {
        assert!(check_conv_on(name, case, &[tiers()]), "{name}: not split");
    }
}

/// [`check_conv`] on pairs of devices (the cpu and the gpu tier of one binding limit),
/// whose two outputs must be bit-identical unless the gpu tier split the reduction
/// into parts run side by side (then its working memory holds their partial sums).
/// Returns whether it split it on every pair.
fn check_conv_on(name: &str, c: ConvCase, pairs: &[[&Gpu; 2]]) -> bool {
    let [n, cin, h, wd] = c.shape;
    let x = HostTensor::new(&c.shape, random(1, n * cin * h * wd));
    let (cpu_case, cpu_x) = if c.upsample_rows {
        let up = x
            .data
            .chunks_exact(wd)
            .flat_map(|row| row.iter().chain(row).copied())
            .collect();
        let tall = ConvCase {
            shape: [n, cin, 2 * h, wd],
            ..c.clone()
        };
        (tall, up)
    } else {
        (c.clone(), x.data.clone())
    };
    let w = random(2, c.cout * cin / c.groups * c.kernel[0] * c.kernel[1]);
    let b = random(3, c.cout);
    let bias = c.bias.then_some(b.as_slice());
    let (_, out_shape) = conv_cpu(&cpu_case, &cpu_x, &w, bias, (None, None));
    let res = random(4, out_shape.iter().product());
    let other = (c.residual || c.gate).then_some(res.as_slice());
    let combine = if c.residual {
        (other, None)
    } else {
        (None, other)
    };
    let (want, _) = conv_cpu(&cpu_case, &cpu_x, &w, bias, combine);
    let r = HostTensor::new(&out_shape, res.clone());
    let mut inputs = vec![("x", &x)];
    if other.is_some() {
        inputs.push(("r", &r));
    }
    let mut outputs = Vec::new();
    let mut split = Vec::new();
    for &device in pairs.iter().flatten() {
        let (got, memory) = run_graph_with_memory(device, &inputs, |g, ids| {
            let spec = Conv2d {
                weight: &w,
                weight_shape: [c.cout, cin / c.groups, c.kernel[0], c.kernel[1]],
                bias,
                stride: c.stride,
                padding: c.padding,
                padding_end: c.padding_end,
                pad_mode: c.mode,
                groups: c.groups,
                activation: c.activation.clone(),
                residual: ids.get(1).copied().filter(|_| c.residual),
                gate: ids.get(1).copied().filter(|_| c.gate),
                ..Default::default()
            };
            if c.upsample_rows {
                g.conv2d_upsampled_rows("y", ids[0], &spec).unwrap()
            } else {
                g.conv2d("y", ids[0], &spec).unwrap()
            }
        });
        let name = format!("{name} ({} tier)", device.tier().name());
        assert_eq!(got.shape, out_shape, "{name}: shape");
        assert_close(&name, &got.data, &want, CONV_ATOL, CONV_RTOL);
        outputs.push(got.data);
        split.push(memory.scratch_bytes > 0);
    }
    // Both tiers reduce in the same order (kernel row, input channel, kernel column):
    // the same sums, rounded alike, unless the gpu tier split the reduction.
    for (pair, split) in outputs.chunks(2).zip(split.chunks(2)) {
        assert!(!split[0], "{name}: the cpu tier never splits");
        if !split[1] {
            assert_eq!(pair[0], pair[1], "{name}: the tiers differ");
        }
    }
    split.chunks(2).all(|s| s[1])
}

/// Both tiers through bound windows at a small size: with 64 KiB bindings, input
/// channels are reduced in several windows (split-K, accumulating into the output)
/// and output channels written in slices of one channel group.
#[test]
fn conv_in_binding_windows_on_both_tiers() {
    let capped = tiers().map(|d| d.with_max_binding(64 << 10));
    let devices = [tiers(), [&capped[0], &capped[1]]];
    check_conv_on(
        "3x3 circular over windows, 40 -> 40 channels, residual",
        ConvCase {
            shape: [1, 40, 24, 40],
            cout: 40,
            mode: [PadMode::Zeros, PadMode::Circular],
            activation: Activation::Relu,
            residual: true,
            ..Default::default()
        },
        &devices,
    );
    check_conv_on(
        "1x1 over windows (vec4 inputs), 40 -> 70 channels",
        ConvCase {
            shape: [1, 40, 24, 40],
            cout: 70,
            kernel: [1, 1],
            padding: [0, 0],
            activation: Activation::Relu,
            ..Default::default()
        },
        &devices,
    );
    check_conv_on(
        "upsampled rows over windows",
        ConvCase {
            shape: [1, 24, 20, 48],
            cout: 9,
            mode: [PadMode::Zeros, PadMode::Circular],
            activation: Activation::Elu { alpha: 1.0 },
            upsample_rows: true,
            ..Default::default()
        },
        &devices,
    );
}

#[test]
fn conv_on_upsampled_rows_folds_the_kernel_exactly() {
    // SliceNet's decoder block: 3x3, zeros along H, circular along W; one input row.
    check_conv(
        "upsampled rows 3x3, one row, 40 out channels",
        ConvCase {
            shape: [1, 5, 1, 12],
            cout: 40,
            mode: [PadMode::Zeros, PadMode::Circular],
            activation: Activation::Prelu(random(9, 40)),
            residual: true,
            upsample_rows: true,
            ..Default::default()
        },
    );
    check_conv(
        "upsampled rows 5x3, odd height",
        ConvCase {
            shape: [2, 3, 5, 9],
            cout: 7,
            kernel: [5, 3],
            padding: [2, 1],
            mode: [PadMode::Zeros, PadMode::Zeros],
            activation: Activation::Elu { alpha: 1.0 },
            residual: true,
            upsample_rows: true,
            ..Default::default()
        },
    );
    // Reflection along H does not commute with the folding: refused, not approximated.
    let mut g = Graph::new();
    let x = g.input("x", &[1, 2, 3, 4]).unwrap();
    let w = random(2, 2 * 2 * 9);
    let spec = Conv2d {
        weight: &w,
        weight_shape: [2, 2, 3, 3],
        padding: [1, 1],
        pad_mode: [PadMode::Reflect, PadMode::Circular],
        ..Default::default()
    };
    let err = g
        .conv2d_upsampled_rows("y", x, &spec)
        .unwrap_err()
        .to_string();
    assert!(err.contains("zero padding of half of it"), "{err}");
}

#[test]
fn conv_zero_padding_odd_sizes() {
    check_conv("conv 3x3 zeros", ConvCase::default());
}

#[test]
fn conv_stride_2_1_circular_width_crosses_channel_blocks() {
    check_conv(
        "conv stride (2,1) circular W, 70 out channels",
        ConvCase {
            shape: [1, 6, 8, 5],
            cout: 70,
            stride: [2, 1],
            mode: [PadMode::Zeros, PadMode::Circular],
            activation: Activation::Prelu(random(9, 70)),
            ..Default::default()
        },
    );
}

/// The cpu tier's lanes take one, two or four 32-channel groups (a block of one, two,
/// or three and more), or the first 8 channels of one (blocks of 1-8): counts that
/// leave slots of a lane empty (33: a pair with 31 channels unused; 164: two fours,
/// the second with two groups empty; 1 and 5 of 8), a grouped convolution of four
/// channel groups per group and one of 8 channels per group.
#[test]
fn conv_channel_groups_a_lane() {
    for (cout, groups) in [(33, 1), (164, 1), (200, 2), (1, 1), (8, 1), (5, 1), (16, 2)] {
        check_conv(
            &format!("conv 3x3, {cout} out channels in {groups} group(s)"),
            ConvCase {
                shape: [1, 4, 5, 19],
                cout,
                groups,
                ..Default::default()
            },
        );
    }
}

#[test]
fn conv_reflect_5x5_elu() {
    check_conv(
        "conv 5x5 reflect ELU",
        ConvCase {
            shape: [1, 3, 6, 7],
            cout: 9,
            kernel: [5, 5],
            padding: [2, 2],
            mode: [PadMode::Reflect; 2],
            activation: Activation::Elu { alpha: 1.0 },
            ..Default::default()
        },
    );
}

#[test]
fn conv_width_one_circular() {
    check_conv(
        "conv on width 1, circular W",
        ConvCase {
            shape: [1, 4, 7, 1],
            cout: 5,
            mode: [PadMode::Reflect, PadMode::Circular],
            activation: Activation::Tanh,
            ..Default::default()
        },
    );
}

#[test]
fn conv_grouped_and_asymmetric_kernel() {
    check_conv(
        "conv groups=2, 3x1 kernel, stride (1,2)",
        ConvCase {
            shape: [1, 6, 7, 9],
            cout: 10,
            kernel: [3, 1],
            stride: [1, 2],
            padding: [1, 0],
            groups: 2,
            activation: Activation::Sigmoid,
            bias: false,
            ..Default::default()
        },
    );
}

#[test]
fn conv_1x1_batch_2_residual_relu() {
    check_conv(
        "conv 1x1, batch 2, residual + ReLU",
        ConvCase {
            shape: [2, 13, 5, 6],
            cout: 66,
            kernel: [1, 1],
            padding: [0, 0],
            activation: Activation::Relu,
            residual: true,
            ..Default::default()
        },
    );
    // Planes of a multiple of 4 pixels: the gpu tier loads a lane's 4 pixels as one
    // vec4 (96 pixels: a tile of 64 and one of 32).
    check_conv(
        "conv 1x1, batch 2, 8 x 12, gated sigmoid",
        ConvCase {
            shape: [2, 13, 8, 12],
            cout: 40,
            kernel: [1, 1],
            padding: [0, 0],
            activation: Activation::Sigmoid,
            gate: true,
            ..Default::default()
        },
    );
}

#[test]
fn conv_gated_activation_times_a_tensor() {
    check_conv(
        "conv 1x1 sigmoid, times a gate tensor",
        ConvCase {
            shape: [1, 30, 6, 20],
            cout: 40,
            kernel: [1, 1],
            padding: [0, 0],
            activation: Activation::Sigmoid,
            gate: true,
            ..Default::default()
        },
    );
    check_conv(
        "depthwise 3x3 ELU, times a gate tensor",
        ConvCase {
            shape: [1, 4, 5, 9],
            cout: 4,
            groups: 4,
            mode: [PadMode::Reflect, PadMode::Circular],
            activation: Activation::Elu { alpha: 1.0 },
            gate: true,
            ..Default::default()
        },
    );
}

#[test]
fn conv_7x7_stride_2_stem() {
    check_conv(
        "conv 7x7 stride 2 pad 3 circular W (stem)",
        ConvCase {
            shape: [1, 3, 17, 30],
            cout: 64,
            kernel: [7, 7],
            stride: [2, 2],
            padding: [3, 3],
            mode: [PadMode::Zeros, PadMode::Circular],
            ..Default::default()
        },
    );
}

/// EfficientNet-Lite's convolutions: TensorFlow's SAME padding at stride 2 pads one
/// more after than before (3x3: 0 and 1; 5x5: 1 and 2), here circular along W, with
/// ReLU6; dense (the stem) and depthwise, on even and odd sizes.
#[test]
fn conv_tensorflow_same_padding() {
    let modes = [PadMode::Zeros, PadMode::Circular];
    check_conv(
        "stem 3x3 stride 2, padding 0 before and 1 after, circular W, ReLU6",
        ConvCase {
            shape: [1, 3, 10, 20],
            cout: 9,
            stride: [2, 2],
            padding: [0, 0],
            padding_end: Some([1, 1]),
            mode: modes,
            activation: Activation::Relu6,
            ..Default::default()
        },
    );
    for (k, shape) in [(3, [1, 6, 8, 16]), (5, [2, 5, 12, 38]), (5, [1, 3, 7, 9])] {
        // ceil(n / 2) outputs: padding (k - 1 - n % 2) split with the odd one after.
        let end = |n: usize| k - 1 - n % 2 - (k - 1 - n % 2) / 2;
        let before = |n: usize| (k - 1 - n % 2) / 2;
        check_conv(
            &format!("depthwise {k}x{k} stride 2 SAME on {shape:?}, circular W, ReLU6"),
            ConvCase {
                shape,
                cout: shape[1],
                kernel: [k, k],
                stride: [2, 2],
                padding: [before(shape[2]), before(shape[3])],
                padding_end: Some([end(shape[2]), end(shape[3])]),
                mode: modes,
                groups: shape[1],
                activation: Activation::Relu6,
                bias: false,
                ..Default::default()
            },
        );
    }
}

#[test]
fn depthwise_conv_spherical_padding() {
    check_conv(
        "depthwise 7x7 stride 2, reflect H, circular W, shared PReLU",
        ConvCase {
            shape: [2, 5, 9, 12],
            cout: 5,
            kernel: [7, 7],
            stride: [2, 2],
            padding: [3, 3],
            mode: [PadMode::Reflect, PadMode::Circular],
            groups: 5,
            activation: Activation::Prelu(vec![0.25]),
            residual: false,
            ..Default::default()
        },
    );
    // Rows wide enough for interior segments (8 outputs per lane) and a tail.
    check_conv(
        "depthwise 3x3 stride 1, 43 wide, reflect H, circular W",
        ConvCase {
            shape: [1, 3, 6, 43],
            cout: 3,
            groups: 3,
            mode: [PadMode::Reflect, PadMode::Circular],
            ..Default::default()
        },
    );
    check_conv(
        "depthwise 7x7 stride 2, 61 wide, zeros",
        ConvCase {
            shape: [1, 2, 9, 61],
            cout: 2,
            kernel: [7, 7],
            stride: [2, 2],
            padding: [3, 3],
            groups: 2,
            activation: Activation::Sigmoid,
            ..Default::default()
        },
    );
    check_conv(
        "depthwise 3x3 with residual",
        ConvCase {
            shape: [1, 3, 4, 1],
            cout: 3,
            groups: 3,
            residual: true,
            ..Default::default()
        },
    );
}

/// The cpu tier's depthwise strips at sizes where a lane walks 32 (3x3) or 8 (7x7)
/// output rows down its ring: an odd width, so that rows start at all four vec4
/// alignments; the 3x3 register path at strides (1, 1) and (2, 1), beside border strips
/// through the padding; the general ring at 7x7 stride 2.
#[test]
fn depthwise_conv_in_cpu_tier_strips() {
    check_conv(
        "depthwise 3x3, 64 channels of 64 x 253, reflect H, circular W, ELU",
        ConvCase {
            shape: [1, 64, 64, 253],
            cout: 64,
            groups: 64,
            mode: [PadMode::Reflect, PadMode::Circular],
            activation: Activation::Elu { alpha: 1.0 },
            ..Default::default()
        },
    );
    check_conv(
        "depthwise 3x3 stride (2, 1), 64 channels of 130 x 250, zeros, residual",
        ConvCase {
            shape: [1, 64, 130, 250],
            cout: 64,
            groups: 64,
            stride: [2, 1],
            residual: true,
            ..Default::default()
        },
    );
    check_conv(
        "depthwise 7x7 stride 2, 32 channels of 128 x 257, reflect H, circular W, gated",
        ConvCase {
            shape: [1, 32, 128, 257],
            cout: 32,
            kernel: [7, 7],
            stride: [2, 2],
            padding: [3, 3],
            mode: [PadMode::Reflect, PadMode::Circular],
            groups: 32,
            activation: Activation::Sigmoid,
            gate: true,
            ..Default::default()
        },
    );
}

/// The gpu tier's depthwise tiles (64 columns x 8, 4 or 2 rows staged in workgroup
/// memory): several tiles each way with ragged last ones, stride (2, 1), a 7x7
/// stride-2 kernel (4-row tiles), one too wide for any tile (the shared kernel on the
/// gpu tier too), and tiles over bound windows of channel planes.
#[test]
fn depthwise_conv_in_gpu_tier_tiles() {
    check_conv(
        "depthwise 3x3, 150 x 21 (3 x 3 tiles), reflect H, circular W, gated",
        ConvCase {
            shape: [1, 3, 21, 150],
            cout: 3,
            groups: 3,
            mode: [PadMode::Reflect, PadMode::Circular],
            activation: Activation::Sigmoid,
            gate: true,
            ..Default::default()
        },
    );
    check_conv(
        "depthwise 3x3 stride (2, 1), 70 wide, zeros, residual, ELU",
        ConvCase {
            shape: [2, 4, 19, 70],
            cout: 4,
            groups: 4,
            stride: [2, 1],
            activation: Activation::Elu { alpha: 1.0 },
            residual: true,
            ..Default::default()
        },
    );
    check_conv(
        "depthwise 7x7 stride 2, 140 x 30, reflect H, circular W, per-channel PReLU",
        ConvCase {
            shape: [1, 4, 30, 140],
            cout: 4,
            kernel: [7, 7],
            stride: [2, 2],
            padding: [3, 3],
            mode: [PadMode::Reflect, PadMode::Circular],
            groups: 4,
            activation: Activation::Prelu(random(6, 4)),
            ..Default::default()
        },
    );
    check_conv(
        "depthwise 13x13 stride 2 (no tile fits), 40 x 30, zeros",
        ConvCase {
            shape: [1, 2, 30, 40],
            cout: 2,
            kernel: [13, 13],
            stride: [2, 2],
            padding: [6, 6],
            groups: 2,
            ..Default::default()
        },
    );
    let capped = tiers().map(|d| d.with_max_binding(64 << 10));
    check_conv_on(
        "depthwise 3x3 over windows of planes, 12 channels of 40 x 100, circular W",
        ConvCase {
            shape: [1, 12, 40, 100],
            cout: 12,
            groups: 12,
            mode: [PadMode::Zeros, PadMode::Circular],
            activation: Activation::Relu,
            residual: true,
            ..Default::default()
        },
        &[[&capped[0], &capped[1]]],
    );
}

#[test]
fn batch_norm_is_folded_exactly() {
    let (cin, cout) = (4, 6);
    let x = HostTensor::new(&[1, cin, 5, 7], random(11, cin * 35));
    let w = random(12, cout * cin * 9);
    let gamma = random(13, cout);
    let beta = random(14, cout);
    let mean = random(15, cout);
    let var: Vec<f32> = random(16, cout).iter().map(|v| v.abs() + 0.1).collect();
    let case = ConvCase {
        shape: [1, cin, 5, 7],
        cout,
        bias: false,
        ..Default::default()
    };
    let (conv, _) = conv_cpu(&case, &x.data, &w, None, (None, None));
    let plane = 35;
    let want: Vec<f32> = conv
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            let c = i / plane;
            let g = f64::from(gamma[c]) / (f64::from(var[c]) + 1e-5).sqrt();
            ((f64::from(v) - f64::from(mean[c])) * g + f64::from(beta[c])) as f32
        })
        .collect();
    for device in tiers() {
        let got = run_graph_on(device, &[("x", &x)], |g, ids| {
            let x = ids[0];
            let bn = BatchNorm {
                weight: &gamma,
                bias: &beta,
                running_mean: &mean,
                running_var: &var,
                eps: 1e-5,
            };
            let spec = Conv2d {
                weight: &w,
                weight_shape: [cout, cin, 3, 3],
                stride: [1, 1],
                padding: [1, 1],
                batch_norm: Some(bn),
                ..Default::default()
            };
            g.conv2d("y", x, &spec).unwrap()
        });
        // var + 0.1 >= 0.1 amplifies by at most ~3x: the same relative bound holds.
        let name = format!("conv + folded batch norm ({} tier)", device.tier().name());
        assert_close(&name, &got.data, &want, CONV_ATOL, CONV_RTOL);
    }
}

#[test]
fn linear_over_rows() {
    // 15 rows: every input read one pixel at a time; 100: in vec4s on the gpu tier,
    // a tile and a partial one. 70 outputs: two channel-group pairs, one partial.
    for (batch, rows_each) in [(3, 5), (2, 50)] {
        linear_case(batch, rows_each);
    }
}

fn linear_case(batch: usize, rows_each: usize) {
    let (rows, k, n) = (batch * rows_each, 37, 70);
    let x = HostTensor::new(&[batch, rows_each, k], random(21, rows * k));
    let w = random(22, n * k);
    let b = random(23, n);
    let want: Vec<f32> = (0..rows * n)
        .map(|i| {
            let (r, o) = (i / n, i % n);
            let dot: f64 = (0..k)
                .map(|j| f64::from(x.data[r * k + j]) * f64::from(w[o * k + j]))
                .sum();
            (dot + f64::from(b[o])).max(0.0) as f32
        })
        .collect();
    for device in tiers() {
        let got = run_graph_on(device, &[("x", &x)], |g, ids| {
            g.linear("y", ids[0], &w, Some(&b), Activation::Relu)
                .unwrap()
        });
        assert_eq!(got.shape, vec![batch, rows_each, n]);
        let name = format!("linear + ReLU, {rows} rows ({} tier)", device.tier().name());
        assert_close(&name, &got.data, &want, CONV_ATOL, CONV_RTOL);
        // Features-major out, then back in (a transformer's feed-forward pair): the
        // same bits, transposed, and the same bits again through a second layer.
        let w2 = random(24, 5 * n);
        let chained = |majors: [[Major; 2]; 2]| {
            run_graph_on(device, &[("x", &x)], |g, ids| {
                let flat = g.reshape("flat", ids[0], &[rows, k]).unwrap();
                let h = g
                    .linear_major("h", flat, majors[0], &w, Some(&b), Activation::Relu)
                    .unwrap();
                g.linear_major("y", h, majors[1], &w2, None, Activation::Identity)
                    .unwrap()
            })
        };
        let by_rows = chained([[Major::Rows; 2]; 2]);
        let by_features = chained([
            [Major::Rows, Major::Features],
            [Major::Features, Major::Rows],
        ]);
        assert_eq!(by_features.shape, vec![rows, 5]);
        assert_eq!(
            by_rows.data, by_features.data,
            "{name}: through features-major"
        );
        let features = run_graph_on(device, &[("x", &x)], |g, ids| {
            let majors = [Major::Rows, Major::Features];
            g.linear_major("y", ids[0], majors, &w, Some(&b), Activation::Relu)
                .unwrap()
        });
        assert_eq!(features.shape, vec![n, rows]);
        let by_row: Vec<f32> = (0..rows * n)
            .map(|o| features.data[(o % n) * rows + o / n])
            .collect();
        assert_eq!(by_row, got.data, "{name}: features-major output");
    }
}
