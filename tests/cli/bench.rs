//! `pano-gpu bench` and `info`: clean output, sizes a model cannot take reported.

use std::process::Command;

use crate::run::{pano_gpu, succeeded};

/// A healthy run prints no "error:" line: GL/EGL, whose probe complains about
/// XDG_RUNTIME_DIR on headless machines, is opened only with `WGPU_BACKEND=gl`.
#[test]
fn a_healthy_run_prints_no_errors() {
    let out = Command::new(env!("CARGO_BIN_EXE_pano-gpu"))
        .arg("info")
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("WAYLAND_DISPLAY")
        .env_remove("WGPU_BACKEND")
        .output()
        .expect("the binary runs");
    succeeded(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.to_lowercase().contains("error"),
        "pano-gpu info printed: {stderr}"
    );
}

/// `bench --json` is JSON, with a size a model cannot take reported in its row.
#[test]
fn bench_json_reports_a_size_a_model_cannot_take() {
    let out = pano_gpu(&[
        "bench", "--model", "dpc", "--res", "64x96", "--runs", "1", "--json",
    ]);
    succeeded(&out);
    let json = String::from_utf8(out.stdout).unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&json).unwrap_or_else(|e| panic!("not JSON ({e}): {json}"));
    let row = &report["models"][0];
    assert_eq!(row["model"], "DPC", "{json}");
    assert_eq!(row["res"], "64x96", "{json}");
    let error = row["error"].as_str().unwrap_or_else(|| panic!("{json}"));
    assert!(error.contains("power of two from 32"), "{json}");
}
