//! The one device an integration-test binary shares (lavapipe in CI), once per kernel
//! tier.

use std::sync::OnceLock;

use pano_gpu::{Gpu, Tier};

pub fn gpu() -> &'static Gpu {
    static GPU: OnceLock<Gpu> = OnceLock::new();
    GPU.get_or_init(|| Gpu::from_env().expect("a GPU adapter (lavapipe in CI)"))
}

/// The shared device once per kernel tier: the cpu tier's kernels, then the gpu
/// tier's (on lavapipe too, forced, for their results; not their speed).
pub fn tiers() -> [&'static Gpu; 2] {
    static TIERS: OnceLock<[Gpu; 2]> = OnceLock::new();
    let [cpu, gpu_tier] = TIERS.get_or_init(|| {
        Tier::ALL.map(|tier| gpu().with_tier(tier).expect("lavapipe runs either tier"))
    });
    [cpu, gpu_tier]
}
