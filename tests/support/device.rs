//! The one device an integration-test binary shares (lavapipe in CI).

use std::sync::OnceLock;

use pano_gpu::Gpu;

pub fn gpu() -> &'static Gpu {
    static GPU: OnceLock<Gpu> = OnceLock::new();
    GPU.get_or_init(|| Gpu::from_env().expect("a GPU adapter (lavapipe in CI)"))
}
