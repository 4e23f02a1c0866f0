//! Tensors larger than one storage binding (lavapipe: 128 MiB): a convolution whose
//! input and output are 138 MB each, then a max-pool over that output, against the
//! CPU. The kernels see them through several bound windows.

use pano_gpu::{Activation, Conv2d, Executable, Graph, HostTensor, PadMode, RunOptions};

use crate::common::{assert_close, gpu, random};

#[test]
fn conv_and_pool_beyond_one_binding() {
    let [c, h, w] = [5usize, 2304, 3000];
    let plane = h * w;
    let bytes = (c * plane * 4) as u64;
    let limit = gpu().limits().max_storage_buffer_binding_size;
    if bytes <= limit {
        eprintln!(
            "note: this adapter binds {limit} bytes at once; the test does not need windows here"
        );
    }
    let x = HostTensor::new(&[1, c, h, w], random(201, c * plane));
    let weight = random(202, c * c * 9);
    let bias = random(203, c);
    let mut g = Graph::new();
    let xi = g.input("x", &x.shape).unwrap();
    let conv = Conv2d {
        weight: &weight,
        weight_shape: [c, c, 3, 3],
        bias: Some(&bias),
        stride: [1, 1],
        padding: [1, 1],
        padding_end: None,
        pad_mode: [PadMode::Zeros, PadMode::Circular],
        activation: Activation::Relu,
        ..Default::default()
    };
    let y = g.conv2d("conv", xi, &conv).unwrap();
    let pooled = g
        .max_pool2d("pool", y, [3, 3], [2, 2], [1, 1], [PadMode::Zeros; 2])
        .unwrap();
    g.output(y);
    g.output(pooled);
    let exe = Executable::new(gpu(), g).unwrap();
    let out = exe.run(&[("x", &x)], &RunOptions::default()).unwrap();

    // CPU reference, row by row.
    let mut want = vec![0.0f32; c * plane];
    for co in 0..c {
        for oy in 0..h {
            for ox in 0..w {
                let mut acc = f64::from(bias[co]);
                for ci in 0..c {
                    for ky in 0..3 {
                        let Some(iy) = (oy + ky).checked_sub(1).filter(|&iy| iy < h) else {
                            continue;
                        };
                        for kx in 0..3 {
                            let ix = (ox + w + kx - 1) % w;
                            acc += f64::from(x.data[ci * plane + iy * w + ix])
                                * f64::from(weight[((co * c + ci) * 3 + ky) * 3 + kx]);
                        }
                    }
                }
                want[co * plane + oy * w + ox] = acc.max(0.0) as f32;
            }
        }
    }
    // 45-term sums: the same bound as the small convolution tests.
    assert_close(
        "conv beyond one binding",
        &out.outputs["conv"].data,
        &want,
        1e-6,
        1e-5,
    );

    let (ph, pw) = (h / 2, w / 2);
    let got = &out.outputs["pool"].data;
    for co in 0..c {
        for py in 0..ph {
            for px in 0..pw {
                let mut m = f32::NEG_INFINITY;
                for ky in 0..3 {
                    for kx in 0..3 {
                        let (iy, ix) =
                            ((2 * py + ky).wrapping_sub(1), (2 * px + kx).wrapping_sub(1));
                        if iy < h && ix < w {
                            m = m.max(out.outputs["conv"].data[co * plane + iy * w + ix]);
                        }
                    }
                }
                assert_eq!(got[(co * ph + py) * pw + px], m, "pool at {co},{py},{px}");
            }
        }
    }
}

#[test]
fn transpose_beyond_one_binding() {
    // 151 MB in and out: no single-axis split of a transpose keeps both sides within
    // a 128 MiB binding, so the copy must be tiled.
    let [rows, cols] = [4608usize, 8192];
    let x = HostTensor::new(&[rows, cols], random(301, rows * cols));
    let mut g = Graph::new();
    let xi = g.input("x", &x.shape).unwrap();
    let t = g.permute("t", xi, &[1, 0]).unwrap();
    g.output(t);
    let exe = Executable::new(gpu(), g).unwrap();
    let out = exe.run(&[("x", &x)], &RunOptions::default()).unwrap();
    let y = &out.outputs["t"];
    assert_eq!(y.shape, [cols, rows]);
    for c in 0..cols {
        for r in 0..rows {
            let (got, want) = (y.data[c * rows + r], x.data[r * cols + c]);
            assert!(got == want, "t[{c}, {r}] = {got}, expected {want}");
        }
    }
}
