//! The other kernels against a plain CPU reference (f64 sums) on random data over
//! awkward shapes: pooling, resizing, row reductions, matrix products, the LSTM,
//! elementwise ops, copies. Exact ops (pooling, copies, nearest) are compared exactly; sums to the
//! convolutions' tolerance (`conv.rs`).

use pano_gpu::geometry::mesh::SparseRows;
use pano_gpu::{Activation, HostTensor, LstmLayer, Major, PadMode, ResizeMode};

use crate::common::{
    activate, assert_close, pad_index, random, run_graph, run_graph_on, run_one, tiers,
};
use crate::conv::{CONV_ATOL, CONV_RTOL};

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
    // (shape, kernel, stride, pad): runs of 8 outputs all at the borders, then rows
    // (odd widths: not on vec4s) with interior runs at stride 2 and 1, to the widest
    // kernel the cpu tier's interior path takes at each stride.
    let cases = [
        ([2, 3, 7, 9], 3, 2, 1),
        ([1, 2, 9, 70], 3, 2, 1),
        ([1, 2, 11, 91], 7, 2, 3),
        ([1, 2, 6, 37], 3, 1, 1),
        ([1, 1, 7, 45], 5, 1, 2),
    ];
    for (i, (shape, k, s, p)) in cases.into_iter().enumerate() {
        let x = HostTensor::new(&shape, random(31 + i as u64, shape.iter().product()));
        for mode in [[PadMode::Zeros; 2], [PadMode::Reflect, PadMode::Circular]] {
            let want = maxpool_cpu(&x, k, s, p, mode);
            for device in tiers() {
                let got = run_graph_on(device, &[("x", &x)], |g, ids| {
                    g.max_pool2d("y", ids[0], [k, k], [s, s], [p, p], mode)
                        .unwrap()
                });
                let out = |n: usize| (n + 2 * p - k) / s + 1;
                assert_eq!(
                    got.shape,
                    vec![shape[0], shape[1], out(shape[2]), out(shape[3])]
                );
                assert_eq!(got.data, want, "max pool {shape:?} k{k} s{s} {mode:?}");
            }
        }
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
    // Rows the kernel holds in registers (odd: runs of four straddle rows) and rows
    // past 4096 elements, read once per pass.
    for (rows, len) in [(7, 131), (6, 131), (3, 4099), (4, 4099)] {
        layer_norm_and_softmax(rows, len);
    }
}

fn layer_norm_and_softmax(rows: usize, len: usize) {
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
    // Scaling as the row is read rounds as a scaling node's output: the same bits as
    // softmax after a channel affine map of the scale (attention's scores).
    let scale = 1.0 / 240f32.sqrt();
    let fused = run_one(&x, |g, x| g.scaled_softmax("y", x, scale).unwrap());
    let unfused = run_one(&x, |g, x| {
        let view = g.reshape("view", x, &[1, 1, rows, len]).unwrap();
        let scaled = g.channel_affine("scaled", view, &[scale], &[0.0]).unwrap();
        let rows_view = g.reshape("rows", scaled, &[rows, len]).unwrap();
        g.softmax("y", rows_view).unwrap()
    });
    assert_eq!(
        fused.data, unfused.data,
        "scaled softmax against scale then softmax"
    );
    assert_ne!(fused.data, got.data, "the scale must change the softmax");
    // Written transposed per item of rows (attention's probabilities, as the product
    // with V reads them): the same bits, moved.
    let items = if rows % 2 == 0 { 2 } else { 1 };
    let per_item = rows / items;
    let batched = HostTensor::new(&[items, per_item, len], x.data.clone());
    let transposed = run_one(&batched, |g, x| {
        g.scaled_softmax_transposed("y", x, scale).unwrap()
    });
    assert_eq!(transposed.shape, vec![items, len, per_item]);
    let moved = transpose_items(&fused, items, per_item, len);
    assert_eq!(
        transposed.data, moved.data,
        "transposed softmax against softmax"
    );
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
        // The cpu tier reads b's items from texels, the gpu tier from a buffer: the
        // same sums in the same order.
        let mut outputs = Vec::new();
        for device in tiers() {
            let got = run_graph_on(device, &[("a", &a), ("b", &b)], |g, ids| {
                g.matmul("y", ids[0], ids[1], transpose_b, 0.5).unwrap()
            });
            assert_eq!(got.shape, vec![bt, m, n]);
            let name = format!("matmul ({} tier)", device.tier().name());
            assert_close(&name, &got.data, &want, CONV_ATOL, CONV_RTOL);
            // Given A transposed and written features-major (attention's chain of
            // products): the same bits, transposed.
            let a_t = transpose_items(&a, bt, m, k);
            let features = run_graph_on(device, &[("a_t", &a_t), ("b", &b)], |g, ids| {
                g.product("y", ids[0], ids[1], transpose_b, Major::Features)
                    .unwrap()
            });
            assert_eq!(features.shape, vec![bt, n, m]);
            let unscaled = run_graph_on(device, &[("a", &a), ("b", &b)], |g, ids| {
                g.matmul("y", ids[0], ids[1], transpose_b, 1.0).unwrap()
            });
            let unscaled_t = transpose_items(&unscaled, bt, m, n);
            assert_eq!(features.data, unscaled_t.data, "{name}: features-major");
            outputs.push(got.data);
        }
        assert!(outputs.windows(2).all(|w| w[0] == w[1]), "tiers differ");
    }
}

/// `x` `[items, rows, cols]` (its data) transposed per item: `[items, cols, rows]`.
fn transpose_items(x: &HostTensor, items: usize, rows: usize, cols: usize) -> HostTensor {
    let data = (0..items * rows * cols)
        .map(|o| {
            let (item, rest) = (o / (rows * cols), o % (rows * cols));
            x.data[(item * rows + rest % rows) * cols + rest / rows]
        })
        .collect();
    HostTensor::new(&[items, cols, rows], data)
}

/// One direction of `nn.LSTM` (h0 = c0 = 0) in f64, gates i, f, g, o.
fn lstm_direction_cpu(
    x: &[f32],
    input: usize,
    hidden: usize,
    [w_ih, w_hh, b_ih, b_hh]: [&[f32]; 4],
    reverse: bool,
) -> Vec<Vec<f64>> {
    let steps = x.len() / input;
    let sigmoid = |v: f64| 1.0 / (1.0 + (-v).exp());
    let (mut h, mut c) = (vec![0.0f64; hidden], vec![0.0f64; hidden]);
    let mut out = vec![Vec::new(); steps];
    for s in 0..steps {
        let t = if reverse { steps - 1 - s } else { s };
        let gate = |r: usize| {
            let from_x: f64 = (0..input)
                .map(|k| f64::from(w_ih[r * input + k]) * f64::from(x[t * input + k]))
                .sum();
            let from_h: f64 = (0..hidden)
                .map(|k| f64::from(w_hh[r * hidden + k]) * h[k])
                .sum();
            from_x + from_h + f64::from(b_ih[r]) + f64::from(b_hh[r])
        };
        let gates: Vec<f64> = (0..4 * hidden).map(gate).collect();
        for j in 0..hidden {
            let [i, f, g, o] = [0, 1, 2, 3].map(|q| gates[q * hidden + j]);
            c[j] = sigmoid(f) * c[j] + sigmoid(i) * g.tanh();
            h[j] = sigmoid(o) * c[j].tanh();
        }
        out[t] = h.clone();
    }
    out
}

/// Hidden 20: 5 vec4s per row of W_hh (the cpu tier pads rows to 8, the gpu tier's 16
/// lanes per unit mostly idle) and units past H in both tiers' last workgroup.
#[test]
fn lstm_bidirectional_on_both_tiers() {
    // Weights that are all halves (as the shipped files hold them) take the cpu tier's
    // packed path, the others its float texels.
    for halves in [false, true] {
        lstm_bidirectional_case(halves);
    }
}

fn lstm_bidirectional_case(halves: bool) {
    let (steps, input, hidden) = (7, 6, 20);
    // Halves, every third weight zero: pairs whose second is zero pack to the bits of
    // a denormal float, which must survive the texel fetch.
    let round = |v: Vec<f32>| -> Vec<f32> {
        if halves {
            let half = |(i, x): (usize, f32)| {
                if i % 3 == 1 {
                    0.0
                } else {
                    half::f16::from_f32(x).to_f32()
                }
            };
            v.into_iter().enumerate().map(half).collect()
        } else {
            v
        }
    };
    let x = HostTensor::new(&[steps, input], random(81, steps * input));
    let params: Vec<[Vec<f32>; 4]> = (0..2)
        .map(|d| {
            let seed = 82 + 4 * d;
            [
                round(random(seed, 4 * hidden * input)),
                round(random(seed + 1, 4 * hidden * hidden)),
                round(random(seed + 2, 4 * hidden)),
                round(random(seed + 3, 4 * hidden)),
            ]
        })
        .collect();
    let dirs: Vec<Vec<Vec<f64>>> = (0..2)
        .map(|d| {
            let p = &params[d];
            lstm_direction_cpu(&x.data, input, hidden, [&p[0], &p[1], &p[2], &p[3]], d == 1)
        })
        .collect();
    let want: Vec<f32> = (0..steps)
        .flat_map(|t| {
            dirs.iter()
                .flat_map(move |d| d[t].iter().map(|&v| v as f32))
        })
        .collect();
    let layer = LstmLayer {
        hidden,
        weight_ih: [&params[0][0], &params[1][0]],
        weight_hh: [&params[0][1], &params[1][1]],
        bias_ih: [&params[0][2], &params[1][2]],
        bias_hh: [&params[0][3], &params[1][3]],
    };
    for device in tiers() {
        let got = run_graph_on(device, &[("x", &x)], |g, ids| {
            g.lstm_bidirectional("y", ids[0], &layer).unwrap()
        });
        assert_eq!(got.shape, vec![steps, 2 * hidden]);
        let name = format!("lstm, halves {halves} ({} tier)", device.tier().name());
        assert_close(&name, &got.data, &want, CONV_ATOL, CONV_RTOL);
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

/// Sparse row sums, a lane per float (3 columns) and per vec4 (8 columns, the graph
/// convolutions' path), on both tiers: `base + sum of weight * src row`.
#[test]
fn gather_rows_by_floats_and_vec4s() {
    let table = SparseRows {
        offsets: vec![0, 2, 2, 5],
        sources: vec![1, 3, 0, 0, 2],
        weights: vec![0.5, -1.0, 2.0, 0.25, 1.5],
    };
    for cols in [3, 8] {
        let src = HostTensor::new(&[4, cols], random(91, 4 * cols));
        let base = HostTensor::new(&[3, cols], random(92, 3 * cols));
        let want: Vec<f32> = (0..3 * cols)
            .map(|e| {
                let (i, c) = (e / cols, e % cols);
                let k = table.offsets[i] as usize..table.offsets[i + 1] as usize;
                let sum: f64 = k
                    .map(|k| {
                        let row = table.sources[k] as usize;
                        f64::from(table.weights[k]) * f64::from(src.data[row * cols + c])
                    })
                    .sum();
                (f64::from(base.data[e]) + sum) as f32
            })
            .collect();
        for device in tiers() {
            let got = run_graph_on(device, &[("src", &src), ("base", &base)], |g, ids| {
                g.gather_rows("y", ids[0], Some(ids[1]), &table).unwrap()
            });
            let name = format!(
                "gather_rows, {cols} columns ({} tier)",
                device.tier().name()
            );
            assert_close(&name, &got.data, &want, 1e-6, 1e-6);
        }
    }
}
