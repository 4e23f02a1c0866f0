//! `pano-gpu bench`, `info` and `shaders`: clean output, sizes a model cannot take
//! reported, the kernel tier named and its modules written.

use std::process::Command;

use crate::run::{pano_gpu, succeeded};
use crate::scratch::scratch_dir;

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
    // lavapipe is a CPU adapter: the cpu tier, named in the report.
    assert_eq!(report["tier"], "cpu", "{json}");
    let row = &report["models"][0];
    assert_eq!(row["model"], "DPC", "{json}");
    assert_eq!(row["res"], "64x96", "{json}");
    let error = row["error"].as_str().unwrap_or_else(|| panic!("{json}"));
    assert!(error.contains("power of two from 32"), "{json}");
}

/// `bench --half-weights` draws the weights as halves, says so, and the cpu tier's LSTM
/// then holds its recurrent weights two halves a float where the device unpacks
/// halves (`info` says): fewer weight bytes than floats.
#[test]
fn bench_half_weights_pack_the_lstm() {
    let cpu_tier = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_pano-gpu"))
            .args(args)
            .env("PANO_GPU_TIER", "cpu")
            .output()
            .expect("the binary runs");
        succeeded(&out);
        String::from_utf8(out.stdout).unwrap()
    };
    let unpacks = cpu_tier(&["info"]).contains("halves unpacked (f16): yes");
    let weight_bytes = |extra: &[&str]| {
        let mut args = vec![
            "bench", "--model", "slicenet", "--res", "64x128", "--runs", "1", "--json",
        ];
        args.extend(extra);
        let json = cpu_tier(&args);
        let report: serde_json::Value =
            serde_json::from_str(&json).unwrap_or_else(|e| panic!("not JSON ({e}): {json}"));
        let bytes = report["models"][0]["weight_bytes"].as_u64();
        (
            report["weights"].clone(),
            bytes.unwrap_or_else(|| panic!("{json}")),
        )
    };
    let (floats, float_bytes) = weight_bytes(&[]);
    let (halves, half_bytes) = weight_bytes(&["--half-weights"]);
    assert_eq!(
        (floats.as_str(), halves.as_str()),
        (Some("floats"), Some("halves"))
    );
    // SliceNet-ResNet50's two LSTM layers, H = 512: 8 MiB of W_hh each as floats.
    let saved = if unpacks { 2 * (4 << 20) } else { 0 };
    assert_eq!(
        float_bytes - half_bytes,
        saved,
        "{float_bytes} {half_bytes}"
    );
}

/// `info` names the kernel tier, which `PANO_GPU_TIER` overrides; a value that is no
/// tier is refused, named. `shaders` writes each tier's modules, and keeps files.
#[test]
fn tiers_are_named_and_their_shaders_written() {
    let info = |tier: Option<&str>| {
        let mut command = Command::new(env!("CARGO_BIN_EXE_pano-gpu"));
        command.arg("info").env("RUST_BACKTRACE", "0");
        if let Some(tier) = tier {
            command.env("PANO_GPU_TIER", tier);
        }
        command.output().unwrap()
    };
    let out = info(None);
    succeeded(&out);
    // lavapipe is a CPU adapter.
    assert!(String::from_utf8_lossy(&out.stdout).contains("kernel tier: cpu"));
    let out = info(Some("gpu"));
    succeeded(&out);
    assert!(String::from_utf8_lossy(&out.stdout).contains("kernel tier: gpu"));
    let out = info(Some("fast"));
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("PANO_GPU_TIER=\"fast\": use cpu or gpu"),
        "{stderr}"
    );

    let scratch = scratch_dir("shaders");
    let dir = scratch.path();
    for (tier, own, other) in [
        ("gpu", "conv2d_tiled", "conv2d"),
        ("cpu", "conv2d", "conv2d_tiled"),
    ] {
        let out_dir = dir.join(tier);
        succeeded(&pano_gpu(&[
            "shaders",
            "--tier",
            tier,
            "-o",
            out_dir.to_str().unwrap(),
        ]));
        let conv = std::fs::read_to_string(out_dir.join(format!("{own}.wgsl"))).unwrap();
        assert!(
            conv.contains("fn main"),
            "{tier}: {own}.wgsl is a whole module"
        );
        assert!(
            !out_dir.join(format!("{other}.wgsl")).exists(),
            "{tier}: not {other}"
        );
        // The cpu tier's LSTM step has a variant for subgroups; the gpu tier's has none.
        let lstm = [("cpu", "lstm_step.subgroups"), ("gpu", "lstm_step_tiled")];
        for (lstm_tier, module) in lstm {
            assert_eq!(
                out_dir.join(format!("{module}.wgsl")).exists(),
                lstm_tier == tier,
                "{tier}: {module}"
            );
        }
        let again = pano_gpu(&["shaders", "--tier", tier, "-o", out_dir.to_str().unwrap()]);
        assert!(!again.status.success(), "{tier}: existing files are kept");
    }
}

/// `bench --kernels --only` runs the ceilings and the rows it names: each row's bytes
/// and its share of the roofline beside the ceilings; text that names no row is an
/// error that says so.
#[test]
fn bench_kernels_reports_rooflines_of_the_rows_asked_for() {
    let out = pano_gpu(&[
        "bench",
        "--kernels",
        "--only",
        "depthwise 3x3",
        "--runs",
        "1",
        "--json",
    ]);
    succeeded(&out);
    let json = String::from_utf8(out.stdout).unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&json).unwrap_or_else(|e| panic!("not JSON ({e}): {json}"));
    let copy = report["copy_ceiling_gbps"].as_f64().unwrap();
    let fma = report["fma_ceiling_gflops"].as_f64().unwrap();
    assert!(copy > 0.0 && fma > 0.0, "{json}");
    let rows = report["kernels"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["name"].as_str().unwrap()).collect();
    assert_eq!(names.len(), 3, "the two ceilings and one row: {names:?}");
    assert!(names[0].starts_with("ceiling: copy") && names[1].starts_with("ceiling: FMA"));
    assert_eq!(names[2], "depthwise 3x3 64 channels at 256x512");
    // 64 channels of 256x512 read and written once, and the weights.
    let mb = rows[2]["mb"].as_f64().unwrap();
    assert!((67.1..67.2).contains(&mb), "{json}");
    // Each ceiling is its own roofline; the row sits under it.
    assert_eq!(rows[0]["roofline_share"].as_f64(), Some(1.0), "{json}");
    let share = rows[2]["roofline_share"].as_f64().unwrap();
    assert!(share > 0.0 && share.is_finite(), "{json}");

    let out = pano_gpu(&[
        "bench",
        "--kernels",
        "--only",
        "no such kernel",
        "--runs",
        "1",
    ]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--only \"no such kernel\": no kernel benchmark's name contains it"),
        "{stderr}"
    );
}
