//! The command line end to end, one module per command: on real panoramas
//! (../shared/assets, beside the clone: the tests of `on_shared_data`, skipped where it
//! is missing) with the tiny dumps' weights, the files each command writes hold
//! what the library computes, and bad input is refused with the problem named, nothing
//! overwritten.

use std::path::{Path, PathBuf};

/// The reference dumps, for their tiny networks' weights (the comparison half of the
/// module is the reference tests').
#[allow(dead_code)]
#[path = "../reference/compare.rs"]
mod compare;
#[path = "../support/device.rs"]
mod device;
#[path = "../support/run.rs"]
mod run;
#[path = "../support/scratch.rs"]
mod scratch;

/// The folders beside the clone that the tests of [`on_shared_data`] read: real
/// panoramas and depth maps.
const SHARED: [&str; 1] = ["../shared/assets"];

/// The first of [`SHARED`] missing beside this clone, if one is.
fn missing_shared() -> Option<PathBuf> {
    SHARED
        .iter()
        .map(|dir| Path::new(env!("CARGO_MANIFEST_DIR")).join(dir))
        .find(|dir| !dir.is_dir())
}

/// Returns from the test, saying so on stderr past the harness's capture, where a
/// folder of [`SHARED`] is missing (a clone on its own). CI checks that they are
/// there before it runs the tests, so none is skipped there.
macro_rules! require_shared {
    () => {
        if let Some(dir) = crate::missing_shared() {
            use std::io::Write;
            let _ = writeln!(
                std::io::stderr(),
                "skipped {}: {} is missing",
                module_path!(),
                dir.display()
            );
            return;
        }
    };
}

mod bench;
mod eval;
/// The commands on the real panoramas and validation data of ../shared; each test
/// starts with `require_shared!()`.
mod on_shared_data;
mod synth;

/// A file of ../shared/assets (see [`require_shared`]).
pub(crate) fn asset(name: &str) -> PathBuf {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/assets")
        .join(name);
    assert!(
        path.exists(),
        "{} is missing: the tests use ../shared/assets",
        path.display()
    );
    path
}

/// The weights of a tiny dump (e.g. `slicenet_tiny`) as a safetensors file (a dump itself
/// also holds its inputs and module outputs, which no layer takes).
pub(crate) fn tiny_weights_of(case: &str) -> PathBuf {
    weights_file(&compare::Dump::load_from(&format!("dumps/{case}")))
}

pub(crate) fn tiny_weights() -> PathBuf {
    tiny_weights_of("slicenet_tiny")
}

/// A dump's state dict as the safetensors file a user would pass with `--weights`, in
/// Cargo's scratch folder for tests (target/tmp, so the weights are not left in the
/// system's temporary folder), written once per test process (tests asking at once wait
/// for the first) and so never older than the dump.
fn weights_file(dump: &compare::Dump) -> PathBuf {
    static WRITTEN: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());
    let mut written = WRITTEN.lock().unwrap_or_else(|e| e.into_inner());
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("pano-gpu-test-weights");
    let path = dir.join(format!("{}.safetensors", dump.name));
    if !written.contains(&dump.name) {
        std::fs::create_dir_all(&dir).unwrap();
        let state = dump.state_dict();
        let views = state.iter().map(|(k, t)| {
            let bytes: &[u8] = bytemuck::cast_slice(&t.data);
            (
                k.clone(),
                safetensors::tensor::TensorView::new(
                    safetensors::Dtype::F32,
                    t.shape.clone(),
                    bytes,
                )
                .unwrap(),
            )
        });
        let bytes = safetensors::serialize(views, None).unwrap();
        pano_gpu::io::write_file(&path, &bytes).unwrap();
        written.push(dump.name.clone());
    }
    path
}
