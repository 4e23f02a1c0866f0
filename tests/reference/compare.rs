//! Dumps and the layer-by-layer comparison.

use std::collections::HashMap;
use std::path::PathBuf;

use pano_gpu::{Executable, Gpu, Graph, HostTensor, RunOptions, Weights};

use crate::device::tiers;

/// One reference dump: its tensors plus the case's configuration and module order.
pub struct Dump {
    pub name: String,
    pub tensors: Weights,
    pub config: serde_json::Value,
    /// Module paths in the order PyTorch ran them (the last is "output").
    pub order: Vec<String>,
    pub inputs: Vec<String>,
    /// PyTorch's own float32 rounding per output: max |f32 - f64| (generate.py).
    pub noise: HashMap<String, f32>,
}

impl Dump {
    /// An op-level case from tests/reference/dumps/ops.
    pub fn load(case: &str) -> Dump {
        Dump::load_from(&format!("dumps/ops/{case}"))
    }

    /// A dump by its path under tests/reference, without the extension
    /// (`dumps/slicenet_tiny`, `full/dpc_512x1024`).
    pub fn load_from(relative: &str) -> Dump {
        let case = relative.rsplit('/').next().expect("a name");
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("tests/reference")
            .join(format!("{relative}.safetensors"));
        let tensors = Weights::load(&path)
            .unwrap_or_else(|e| panic!("{e} (regenerate with tests/reference/generate.py)"));
        let json = |key: &str| -> serde_json::Value {
            serde_json::from_str(
                tensors
                    .metadata(key)
                    .unwrap_or_else(|| panic!("{case}: no metadata {key}")),
            )
            .unwrap_or_else(|e| panic!("{case}: metadata {key}: {e}"))
        };
        let strings = |v: serde_json::Value| -> Vec<String> {
            v.as_array()
                .expect("a list")
                .iter()
                .map(|s| s.as_str().expect("a string").to_string())
                .collect()
        };
        let noise = json("noise")
            .as_object()
            .expect("a map")
            .iter()
            .map(|(k, v)| (k.clone(), v.as_f64().expect("a number") as f32))
            .collect();
        Dump {
            name: case.to_string(),
            noise,
            config: json("config"),
            order: strings(json("order")),
            inputs: strings(json("inputs")),
            tensors,
        }
    }

    /// The keys of the case's state dict: neither inputs nor module outputs nor
    /// `num_batches_tracked`, sorted.
    pub fn state_dict_keys(&self) -> Vec<String> {
        let mut keys: Vec<String> = self
            .tensors
            .keys()
            .filter(|k| !k.starts_with("input.") && !self.order.iter().any(|o| o == k))
            .filter(|k| !k.ends_with("num_batches_tracked"))
            .map(str::to_string)
            .collect();
        keys.sort();
        keys
    }

    /// The case's state dict: its weights without the inputs and module outputs.
    pub fn state_dict(&self) -> HashMap<String, HostTensor> {
        self.state_dict_keys()
            .into_iter()
            .map(|k| {
                let t = self.get(&k).clone();
                (k, t)
            })
            .collect()
    }

    pub fn get(&self, key: &str) -> &HostTensor {
        self.tensors.get(key).unwrap_or_else(|e| panic!("{e}"))
    }

    pub fn config_usize(&self, key: &str) -> usize {
        self.config[key]
            .as_u64()
            .unwrap_or_else(|| panic!("{}: config {key}", self.name)) as usize
    }

    pub fn config_usizes(&self, key: &str) -> Vec<usize> {
        self.config[key]
            .as_array()
            .unwrap_or_else(|| panic!("{}: config {key}", self.name))
            .iter()
            .map(|v| v.as_u64().expect("an integer") as usize)
            .collect()
    }
}

/// A layer passes when `max |a-b| <= atol + rtol * max |b| + NOISE_FACTOR * noise`,
/// `noise` being PyTorch's own float32 error on that layer (max |f32 - f64|). Our
/// result is off the exact one by a similar amount as PyTorch's, in other directions:
/// the two differ by up to about twice the noise: where the noise dominates the bound
/// (deep randomised networks: SliceNet tiny, 2.5e-3 relative at the LSTM output) the
/// measured errors reach 2.42 x noise (`PANO_REPORT_ERRORS=1`), so 3. Where the noise
/// is tiny the family bound covers the error (Deep3DLayout tiny: 3.2e-5 relative).
pub const NOISE_FACTOR: f32 = 3.0;

/// Per-family bound on top of the noise term.
#[derive(Clone, Copy, Debug)]
pub struct Tolerance {
    pub atol: f32,
    pub rtol: f32,
}

struct Row {
    path: String,
    shape: Vec<usize>,
    max_abs: f32,
    max_rel: f32,
    noise: f32,
    ok: bool,
}

/// Builds a graph over the dump's input(s) with `build`, taps every module path of
/// the dump the graph computes, and compares them in PyTorch's order. On failure the
/// panic message is a table of the first layer that diverges and its neighbours.
/// Returns the worst relative error and the worst ratio of error to PyTorch's own
/// float32 noise (for the tolerance comments).
/// Both kernel tiers are checked, each on a graph of its own.
pub fn check(
    dump: &Dump,
    tol: Tolerance,
    build: impl Fn(&mut Graph, &[pano_gpu::TensorId]),
) -> (f32, f32) {
    tiers()
        .map(|device| {
            let worst = check_on(device, dump, tol, &build);
            report(
                &format!("{} ({} tier)", dump.name, device.tier().name()),
                worst,
            );
            worst
        })
        .into_iter()
        .fold((0.0, 0.0), |(a, b), (c, d)| (a.max(c), b.max(d)))
}

fn check_on(
    device: &Gpu,
    dump: &Dump,
    tol: Tolerance,
    build: &impl Fn(&mut Graph, &[pano_gpu::TensorId]),
) -> (f32, f32) {
    let name = format!("{} ({} tier)", dump.name, device.tier().name());
    let mut g = Graph::new();
    let names: Vec<String> = dump.inputs.iter().map(|n| format!("input.{n}")).collect();
    let ids: Vec<_> = names
        .iter()
        .map(|n| g.input(n, &dump.get(n).shape).unwrap())
        .collect();
    build(&mut g, &ids);
    let taps: Vec<&str> = dump
        .order
        .iter()
        .map(String::as_str)
        .filter(|p| g.tensor(p).is_some() && dump.tensors.contains(p))
        .collect();
    assert!(
        !taps.is_empty(),
        "{name}: the graph computes none of the dump's modules"
    );
    let exe = Executable::new(device, g).unwrap_or_else(|e| panic!("{name}: {e}"));
    let inputs: Vec<(&str, &HostTensor)> =
        names.iter().map(|n| (n.as_str(), dump.get(n))).collect();
    let options = RunOptions::default().taps(&taps);
    let out = exe
        .run(&inputs, &options)
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    let rows: Vec<Row> = taps
        .iter()
        .map(|&path| {
            let got = &out.taps[path];
            let want = dump.get(path);
            let same_shape = got.data.len() == want.data.len();
            let max_ref = want.data.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            let max_abs = if same_shape {
                got.data.iter().zip(&want.data).fold(0.0f32, |m, (a, b)| {
                    let e = (a - b).abs();
                    if e.is_nan() { f32::INFINITY } else { m.max(e) }
                })
            } else {
                f32::INFINITY
            };
            let noise = dump.noise.get(path).copied().unwrap_or(0.0);
            Row {
                path: path.to_string(),
                shape: want.shape.clone(),
                max_abs,
                max_rel: max_abs / max_ref.max(f32::MIN_POSITIVE),
                noise,
                ok: max_abs <= tol.atol + tol.rtol * max_ref + NOISE_FACTOR * noise,
            }
        })
        .collect();
    if let Some(bad) = rows.iter().position(|r| !r.ok) {
        let mut table = format!(
            "{name}: layer {} diverges from PyTorch (atol {:e}, rtol {:e}, {NOISE_FACTOR} x noise)\n\
             {:<36} {:<18} {:>12} {:>12} {:>12}\n",
            rows[bad].path,
            tol.atol,
            tol.rtol,
            "module",
            "shape",
            "max abs",
            "max rel",
            "f32 noise"
        );
        for r in &rows[bad.saturating_sub(2)..(bad + 3).min(rows.len())] {
            table += &format!(
                "{:<36} {:<18} {:>12.3e} {:>12.3e} {:>12.3e}{}\n",
                r.path,
                format!("{:?}", r.shape),
                r.max_abs,
                r.max_rel,
                r.noise,
                if r.ok { "" } else { "  <-- fails" }
            );
        }
        panic!("{table}");
    }
    let worst_rel = rows.iter().map(|r| r.max_rel).fold(0.0, f32::max);
    let worst_noise = rows
        .iter()
        .filter(|r| r.noise > 0.0)
        .map(|r| r.max_abs / r.noise)
        .fold(0.0, f32::max);
    (worst_rel, worst_noise)
}

/// The errors of every case, printed when PANO_REPORT_ERRORS is set (to justify the
/// tolerances from measured figures).
pub fn report(case: &str, (worst_rel, worst_noise): (f32, f32)) {
    if std::env::var_os("PANO_REPORT_ERRORS").is_some() {
        eprintln!(
            "{case}: worst max|a-b|/max|ref| = {worst_rel:.3e}, worst max|a-b|/noise = {worst_noise:.2}"
        );
    }
}
