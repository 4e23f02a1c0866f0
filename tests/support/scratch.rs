//! Scratch folders for tests that write files.

/// A test's scratch folder in the system's temporary folder, removed when dropped: at
/// the test's end, and also when it fails (not when the process is killed).
pub(crate) fn scratch_dir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("pano-gpu-test-{name}-"))
        .tempdir()
        .expect("a scratch folder in the temporary folder")
}
