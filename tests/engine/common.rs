//! Shared device, seeded random data and the comparison used by every test.

use pano_gpu::{
    Activation, Executable, Gpu, Graph, HostTensor, MemoryReport, PadMode, RunOptions, TensorId,
};
use rand::{Rng, SeedableRng, rngs::StdRng};

#[path = "../support/device.rs"]
mod device;
pub use device::{gpu, tiers};

pub fn random(seed: u64, n: usize) -> Vec<f32> {
    let mut rng = StdRng::seed_from_u64(seed);
    (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
}

/// Builds a graph over the named inputs with `build`, runs it and returns its output.
pub fn run_graph(
    inputs: &[(&str, &HostTensor)],
    build: impl FnOnce(&mut Graph, &[TensorId]) -> TensorId,
) -> HostTensor {
    run_graph_on(gpu(), inputs, build)
}

/// [`run_graph`] on `device`.
pub fn run_graph_on(
    device: &Gpu,
    inputs: &[(&str, &HostTensor)],
    build: impl FnOnce(&mut Graph, &[TensorId]) -> TensorId,
) -> HostTensor {
    run_graph_with_memory(device, inputs, build).0
}

/// [`run_graph_on`], also returning the memory the compiled graph holds.
pub fn run_graph_with_memory(
    device: &Gpu,
    inputs: &[(&str, &HostTensor)],
    build: impl FnOnce(&mut Graph, &[TensorId]) -> TensorId,
) -> (HostTensor, MemoryReport) {
    let mut g = Graph::new();
    let ids: Vec<TensorId> = inputs
        .iter()
        .map(|(n, t)| g.input(n, &t.shape).unwrap())
        .collect();
    let y = build(&mut g, &ids);
    g.output(y);
    let exe = Executable::new(device, g).expect("graph compiles");
    let mut out = exe
        .run(inputs, &RunOptions::default())
        .expect("graph runs")
        .outputs;
    assert_eq!(out.len(), 1);
    (out.drain().next().expect("one output").1, exe.memory())
}

/// [`run_graph`] with one input.
pub fn run_one(x: &HostTensor, build: impl FnOnce(&mut Graph, TensorId) -> TensorId) -> HostTensor {
    run_graph(&[("x", x)], |g, ids| build(g, ids[0]))
}

/// `max |a - b| <= atol + rtol * max |b|`, with the errors in the message (and, with
/// `PANO_REPORT_ERRORS` set, on stderr for the tolerance comments).
#[track_caller]
pub fn assert_close(what: &str, got: &[f32], want: &[f32], atol: f32, rtol: f32) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let max_ref = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let (mut worst, mut at) = (0.0f32, 0);
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let e = (g - w).abs();
        if e > worst || e.is_nan() {
            worst = e;
            at = i;
            if e.is_nan() {
                break;
            }
        }
    }
    let bound = atol + rtol * max_ref;
    if std::env::var_os("PANO_REPORT_ERRORS").is_some() {
        eprintln!("{what}: max|a-b|/max|ref| = {:.3e}", worst / max_ref);
    }
    assert!(
        worst <= bound,
        "{what}: max |a-b| = {worst:e} at {at} (got {}, want {}), bound {bound:e}, max |ref| {max_ref}",
        got[at],
        want[at]
    );
}

/// Maps an index into `0..n` per the padding mode, or None for zero padding.
pub fn pad_index(i: isize, n: usize, mode: PadMode) -> Option<usize> {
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

pub fn activate(x: f64, act: &Activation, c: usize) -> f64 {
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
        Activation::Relu6 => x.clamp(0.0, 6.0),
    }
}
