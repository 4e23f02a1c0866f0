//! Every kernel against a plain CPU reference (f64 sums) on random data over awkward
//! shapes: odd sizes, width 1, stride (2,1), each padding mode, channel counts that
//! are not multiples of 4 or of the 64-channel block.
//!
//! Tolerances: the GPU sums in f32 in another order than the f64 reference. Measured
//! on lavapipe, conv and linear errors stay below 2e-6 relative to max|ref| for these
//! reduction lengths (<= 450); 1e-5 leaves margin without hiding an indexing bug, which
//! shows as errors of order 1. Exact ops (pooling, copies, nearest) are compared exactly.

use pano_gpu::{Activation, BatchNorm, Conv2d, Graph, HostTensor, PadMode, ResizeMode};

use crate::common::{assert_close, random, run_graph, run_one};

const CONV_RTOL: f32 = 1e-5;
const CONV_ATOL: f32 = 1e-6;

/// Maps an index into `0..n` per the padding mode, or None for zero padding.
fn pad_index(i: isize, n: usize, mode: PadMode) -> Option<usize> {
    let n = n as isize;
    if (0..n).contains(&i) {
        return Some(i as usize);
    }
    match mode {
        PadMode::Zeros => None,
        PadMode::Circular => Some(i.rem_euclid(n) as usize),
        PadMode::Reflect => {
            let j = i.abs();
            Some(if j >= n { 2 * (n - 1) - j } else { j } as usize)
        }
    }
}

fn activate(x: f64, act: &Activation, c: usize) -> f64 {
    match act {
        Activation::Identity => x,
        Activation::Relu => x.max(0.0),
        Activation::Prelu(a) => {
            let a = f64::from(if a.len() == 1 { a[0] } else { a[c] });
            x.max(0.0) + a * x.min(0.0)
        }
        Activation::Elu { alpha } => {
            if x > 0.0 {
                x
            } else {
                f64::from(*alpha) * (x.exp() - 1.0)
            }
        }
        Activation::Sigmoid => 1.0 / (1.0 + (-x).exp()),
        Activation::Tanh => x.tanh(),
    }
}

#[derive(Clone)]
struct ConvCase {
    shape: [usize; 4],
    cout: usize,
    kernel: [usize; 2],
    stride: [usize; 2],
    padding: [usize; 2],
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
    let oh = (h + 2 * c.padding[0] - kh) / c.stride[0] + 1;
    let ow = (wd + 2 * c.padding[1] - kw) / c.stride[1] + 1;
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
    let got = run_graph(&inputs, |g, ids| {
        let spec = Conv2d {
            weight: &w,
            weight_shape: [c.cout, cin / c.groups, c.kernel[0], c.kernel[1]],
            bias,
            stride: c.stride,
            padding: c.padding,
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
    assert_eq!(got.shape, out_shape, "{name}: shape");
    assert_close(name, &got.data, &want, CONV_ATOL, CONV_RTOL);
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
    let got = run_one(&x, |g, x| {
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
    assert_close(
        "conv + folded batch norm",
        &got.data,
        &want,
        CONV_ATOL,
        CONV_RTOL,
    );
}

#[test]
fn linear_over_rows() {
    let (rows, k, n) = (15, 37, 70);
    let x = HostTensor::new(&[3, 5, k], random(21, rows * k));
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
    let got = run_one(&x, |g, x| {
        g.linear("y", x, &w, Some(&b), Activation::Relu).unwrap()
    });
    assert_eq!(got.shape, vec![3, 5, n]);
    assert_close("linear + ReLU", &got.data, &want, CONV_ATOL, CONV_RTOL);
}

fn maxpool_cpu(x: &HostTensor, k: usize, s: usize, p: usize, mode: [PadMode; 2]) -> Vec<f32> {
    let [n, c, h, w] = [x.shape[0], x.shape[1], x.shape[2], x.shape[3]];
    let (oh, ow) = ((h + 2 * p - k) / s + 1, (w + 2 * p - k) / s + 1);
    let mut out = Vec::new();
    for plane in 0..n * c {
        for oy in 0..oh {
            for ox in 0..ow {
                let mut m = f32::NEG_INFINITY;
                for ky in 0..k {
                    for kx in 0..k {
                        let iy = pad_index((oy * s + ky) as isize - p as isize, h, mode[0]);
                        let ix = pad_index((ox * s + kx) as isize - p as isize, w, mode[1]);
                        if let (Some(iy), Some(ix)) = (iy, ix) {
                            m = m.max(x.data[(plane * h + iy) * w + ix]);
                        }
                    }
                }
                out.push(m);
            }
        }
    }
    out
}

#[test]
fn max_pool_padding_modes() {
    let x = HostTensor::new(&[2, 3, 7, 9], random(31, 2 * 3 * 63));
    for mode in [[PadMode::Zeros; 2], [PadMode::Reflect, PadMode::Circular]] {
        let want = maxpool_cpu(&x, 3, 2, 1, mode);
        let got = run_one(&x, |g, x| {
            g.max_pool2d("y", x, [3, 3], [2, 2], [1, 1], mode).unwrap()
        });
        assert_eq!(got.shape, vec![2, 3, 4, 5]);
        assert_eq!(got.data, want, "max pool {mode:?}");
    }
}

/// PyTorch's F.interpolate source index and weights, per axis.
fn taps(
    out: usize,
    input: usize,
    mode: ResizeMode,
    factor: Option<f64>,
) -> Vec<(usize, usize, f32)> {
    (0..out)
        .map(|d| match mode {
            ResizeMode::Nearest => {
                let scale = factor.map_or(input as f32 / out as f32, |f| (1.0 / f) as f32);
                let i = ((d as f32 * scale).floor() as usize).min(input - 1);
                (i, i, 0.0)
            }
            ResizeMode::Bilinear { align_corners } => {
                let src = if align_corners {
                    let scale = if out > 1 {
                        (input as f32 - 1.0) / (out as f32 - 1.0)
                    } else {
                        0.0
                    };
                    d as f32 * scale
                } else {
                    let scale = factor.map_or(input as f32 / out as f32, |f| (1.0 / f) as f32);
                    ((d as f32 + 0.5) * scale - 0.5).max(0.0)
                };
                let i0 = (src as usize).min(input - 1);
                let i1 = (i0 + 1).min(input - 1);
                (i0, i1, src - i0 as f32)
            }
        })
        .collect()
}

fn resize_cpu(
    x: &HostTensor,
    oh: usize,
    ow: usize,
    mode: ResizeMode,
    factor: Option<[f64; 2]>,
) -> Vec<f32> {
    let [n, c, h, w] = [x.shape[0], x.shape[1], x.shape[2], x.shape[3]];
    let ty = taps(oh, h, mode, factor.map(|f| f[0]));
    let tx = taps(ow, w, mode, factor.map(|f| f[1]));
    let mut out = Vec::new();
    for plane in 0..n * c {
        let at = |y: usize, xx: usize| x.data[(plane * h + y) * w + xx];
        for &(y0, y1, ly) in &ty {
            for &(x0, x1, lx) in &tx {
                let top = (1.0 - lx) * at(y0, x0) + lx * at(y0, x1);
                let bottom = (1.0 - lx) * at(y1, x0) + lx * at(y1, x1);
                out.push((1.0 - ly) * top + ly * bottom);
            }
        }
    }
    out
}

#[test]
fn resize_nearest_and_bilinear() {
    let x = HostTensor::new(&[1, 3, 5, 7], random(41, 105));
    type Case = (&'static str, [usize; 2], Option<[f64; 2]>, ResizeMode);
    let cases: [Case; 5] = [
        (
            "nearest x(2,1)",
            [10, 7],
            Some([2.0, 1.0]),
            ResizeMode::Nearest,
        ),
        ("nearest to 3x11", [3, 11], None, ResizeMode::Nearest),
        (
            "bilinear 9x13",
            [9, 13],
            None,
            ResizeMode::Bilinear {
                align_corners: false,
            },
        ),
        (
            "bilinear align_corners 9x13",
            [9, 13],
            None,
            ResizeMode::Bilinear {
                align_corners: true,
            },
        ),
        (
            "bilinear width only 5x22 (slicing)",
            [5, 22],
            None,
            ResizeMode::Bilinear {
                align_corners: false,
            },
        ),
    ];
    for (name, size, factor, mode) in cases {
        let want = resize_cpu(&x, size[0], size[1], mode, factor);
        let got = run_one(&x, |g, x| g.resize("y", x, size, factor, mode).unwrap());
        assert_eq!(got.shape, vec![1, 3, size[0], size[1]], "{name}");
        // Same formulas in f32: differences are last-bit only.
        assert_close(name, &got.data, &want, 1e-6, 1e-6);
    }
}

#[test]
fn layer_norm_and_softmax_rows() {
    let (rows, len) = (7, 131);
    let mut data = random(51, rows * len);
    // A large offset: the two-pass variance and max-subtracted softmax stay accurate.
    data.iter_mut().for_each(|v| *v = *v * 30.0 + 50.0);
    let x = HostTensor::new(&[rows, len], data);
    let w = random(52, len);
    let b = random(53, len);
    let mut ln = Vec::new();
    let mut sm = Vec::new();
    for r in x.data.chunks(len) {
        let mean = r.iter().map(|&v| f64::from(v)).sum::<f64>() / len as f64;
        let var = r
            .iter()
            .map(|&v| (f64::from(v) - mean).powi(2))
            .sum::<f64>()
            / len as f64;
        for (i, &v) in r.iter().enumerate() {
            ln.push(
                ((f64::from(v) - mean) / (var + 1e-5).sqrt() * f64::from(w[i]) + f64::from(b[i]))
                    as f32,
            );
        }
        let m = r.iter().fold(f64::MIN, |m, &v| m.max(f64::from(v)));
        let s: f64 = r.iter().map(|&v| (f64::from(v) - m).exp()).sum();
        sm.extend(r.iter().map(|&v| ((f64::from(v) - m).exp() / s) as f32));
    }
    let got = run_one(&x, |g, x| {
        g.layer_norm("y", x, Some((&w, &b)), 1e-5).unwrap()
    });
    assert_close("layer norm", &got.data, &ln, 1e-5, 1e-5);
    let got = run_one(&x, |g, x| g.softmax("y", x).unwrap());
    assert_close("softmax", &got.data, &sm, 1e-6, 1e-5);
}

#[test]
fn matmul_batched_and_transposed() {
    let (bt, m, k, n) = (3, 9, 21, 70);
    let a = HostTensor::new(&[bt, m, k], random(61, bt * m * k));
    for transpose_b in [false, true] {
        let bshape = if transpose_b { [bt, n, k] } else { [bt, k, n] };
        let b = HostTensor::new(&bshape, random(62, bt * k * n));
        let mut want = Vec::new();
        for bi in 0..bt {
            for i in 0..m {
                for j in 0..n {
                    let dot: f64 = (0..k)
                        .map(|l| {
                            let bv = if transpose_b {
                                b.data[(bi * n + j) * k + l]
                            } else {
                                b.data[(bi * k + l) * n + j]
                            };
                            f64::from(a.data[(bi * m + i) * k + l]) * f64::from(bv)
                        })
                        .sum();
                    want.push((0.5 * dot) as f32);
                }
            }
        }
        let got = run_graph(&[("a", &a), ("b", &b)], |g, ids| {
            g.matmul("y", ids[0], ids[1], transpose_b, 0.5).unwrap()
        });
        assert_eq!(got.shape, vec![bt, m, n]);
        assert_close("matmul", &got.data, &want, CONV_ATOL, CONV_RTOL);
    }
}

#[test]
fn elementwise_ops() {
    let shape = [2, 3, 5, 7];
    let a = HostTensor::new(&shape, random(71, 210));
    let b = HostTensor::new(&shape, random(72, 210));
    let add = run_graph(&[("a", &a), ("b", &b)], |g, ids| {
        g.add("y", ids[0], ids[1]).unwrap()
    });
    let want: Vec<f32> = a.data.iter().zip(&b.data).map(|(x, y)| x + y).collect();
    assert_eq!(add.data, want);
    let mul = run_graph(&[("a", &a), ("b", &b)], |g, ids| {
        g.mul("y", ids[0], ids[1]).unwrap()
    });
    let want: Vec<f32> = a.data.iter().zip(&b.data).map(|(x, y)| x * y).collect();
    assert_eq!(mul.data, want);
    let scale = [0.5, 2.0, -1.0];
    let shift = [1.0, 0.0, 3.0];
    let aff = run_one(&a, |g, x| g.channel_affine("y", x, &scale, &shift).unwrap());
    let want: Vec<f32> = a
        .data
        .iter()
        .enumerate()
        .map(|(i, &v)| v.mul_add(scale[(i / 35) % 3], shift[(i / 35) % 3]))
        .collect();
    assert_close("channel affine", &aff.data, &want, 1e-7, 0.0);
    for act in [
        Activation::Relu,
        Activation::Elu { alpha: 0.7 },
        Activation::Sigmoid,
        Activation::Tanh,
        Activation::Prelu(vec![0.1]),
    ] {
        let big = HostTensor::new(&shape, a.data.iter().map(|v| v * 100.0).collect());
        let got = run_one(&big, |g, x| g.activation("y", x, act.clone()).unwrap());
        let want: Vec<f32> = big
            .data
            .iter()
            .map(|&v| activate(f64::from(v), &act, 0) as f32)
            .collect();
        // exp-based: a few ulp; finite at |x| = 100 (stable forms).
        assert_close(&format!("{act:?}"), &got.data, &want, 1e-6, 1e-6);
    }
}

#[test]
fn concat_permute_slice() {
    let a = HostTensor::new(&[1, 2, 3, 4], random(81, 24));
    let b = HostTensor::new(&[1, 3, 3, 4], random(82, 36));
    let got = run_graph(&[("a", &a), ("b", &b)], |g, ids| {
        g.concat("y", &[ids[0], ids[1]], 1).unwrap()
    });
    assert_eq!(got.shape, vec![1, 5, 3, 4]);
    assert_eq!(
        got.data,
        [a.data.clone(), b.data.clone()].concat(),
        "channel concat"
    );
    let c = HostTensor::new(&[1, 2, 3, 5], random(83, 30));
    let got = run_graph(&[("a", &a), ("c", &c)], |g, ids| {
        g.concat("y", &[ids[0], ids[1]], 3).unwrap()
    });
    let mut want = Vec::new();
    for r in 0..6 {
        want.extend_from_slice(&a.data[r * 4..r * 4 + 4]);
        want.extend_from_slice(&c.data[r * 5..r * 5 + 5]);
    }
    assert_eq!(got.data, want, "width concat");
    let got = run_one(&a, |g, x| g.permute("y", x, &[0, 3, 1, 2]).unwrap());
    assert_eq!(got.shape, vec![1, 4, 2, 3]);
    let mut want = Vec::new();
    for w in 0..4 {
        for c in 0..2 {
            for h in 0..3 {
                want.push(a.data[(c * 3 + h) * 4 + w]);
            }
        }
    }
    assert_eq!(got.data, want, "permute NCHW -> NWCH");
    let got = run_one(&a, |g, x| g.slice("y", x, 3, 1, 2).unwrap());
    let want: Vec<f32> = a.data.chunks(4).flat_map(|r| r[1..3].to_vec()).collect();
    assert_eq!(got.data, want, "slice of the width");
}
