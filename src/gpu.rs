//! The GPU context: a headless device chosen from the environment, or a host
//! application's own device, checked up front against what the kernels need.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};

/// The instance pano-gpu opens its devices from: the primary backends (Vulkan, Metal,
/// DX12), or those `WGPU_BACKEND` names (`gl` only when asked: probing EGL logs errors
/// on headless machines, and no kernel needs GL).
pub fn instance_descriptor() -> wgpu::InstanceDescriptor {
    wgpu::InstanceDescriptor {
        backends: wgpu::Backends::PRIMARY,
        ..wgpu::InstanceDescriptor::new_without_display_handle()
    }
    .with_env()
}

/// What every kernel needs from a device. Checked for host devices too.
fn required_limits() -> wgpu::Limits {
    wgpu::Limits {
        max_storage_buffers_per_shader_stage: 5,
        max_compute_workgroup_size_x: 64,
        max_compute_invocations_per_workgroup: 64,
        max_compute_workgroups_per_dimension: 65535,
        max_storage_buffer_binding_size: 16 << 20,
        ..wgpu::Limits::downlevel_defaults()
    }
}

/// Which implementation of the heavy kernels a device runs. What is fast on a CPU
/// driver (llvmpipe) and on a GPU are opposite designs: the cpu tier keeps many outputs
/// per lane in registers and no workgroup memory (llvmpipe's barriers are coroutine
/// switches); the gpu tier stages tiles through workgroup memory with a few outputs
/// per thread, within a GPU's register file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Tier {
    /// For CPU drivers: many outputs per lane in registers, no workgroup memory.
    Cpu,
    /// For GPUs: tiles staged through workgroup memory, a few outputs per thread
    /// (workgroups of up to 128 threads and 8 KiB of workgroup memory).
    Gpu,
}

impl Tier {
    /// Every tier, the cpu tier first.
    pub const ALL: [Tier; 2] = [Tier::Cpu, Tier::Gpu];

    /// `cpu` or `gpu`.
    pub fn name(self) -> &'static str {
        match self {
            Tier::Cpu => "cpu",
            Tier::Gpu => "gpu",
        }
    }

    /// The tier of a [`Tier::name`] (`cpu` or `gpu`, exactly); `None` for any other.
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }

    /// CPU adapters (llvmpipe, WARP) get the cpu tier; discrete, integrated, virtual
    /// and other GPUs the gpu tier.
    pub fn for_adapter(info: &wgpu::AdapterInfo) -> Self {
        match info.device_type {
            wgpu::DeviceType::Cpu => Tier::Cpu,
            _ => Tier::Gpu,
        }
    }

    /// What the tier's kernels need beyond [`required_limits`], if `limits` lack it.
    fn missing(self, limits: &wgpu::Limits) -> Option<String> {
        let needs = [
            (
                "max_compute_invocations_per_workgroup",
                limits.max_compute_invocations_per_workgroup,
                GPU_TIER_THREADS,
            ),
            (
                "max_compute_workgroup_size_x",
                limits.max_compute_workgroup_size_x,
                GPU_TIER_THREADS,
            ),
            (
                "max_compute_workgroup_storage_size",
                limits.max_compute_workgroup_storage_size,
                GPU_TIER_WORKGROUP_BYTES,
            ),
        ];
        match self {
            Tier::Cpu => None,
            Tier::Gpu => needs
                .iter()
                .find(|(_, have, need)| have < need)
                .map(|(name, have, need)| format!("{name} is {have}, the gpu tier needs {need}")),
        }
    }
}

/// What the gpu tier's kernels may use: threads per workgroup and workgroup memory
/// (conv2d_tiled and depthwise_conv2d_tiled use 128 and 8 KiB, lstm_step_tiled 128 and
/// 2 KiB).
const GPU_TIER_THREADS: u32 = 128;
const GPU_TIER_WORKGROUP_BYTES: u32 = 8192;

/// A device, its queue and the compiled kernels, shared by every model built on it.
pub struct Gpu {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    tier: Tier,
    /// Largest byte range the kernels bind at once: the device's limit, or less.
    max_binding: u64,
    /// Compiled pipelines by shader name.
    pipelines: Mutex<HashMap<&'static str, Arc<wgpu::ComputePipeline>>>,
    health: DeviceHealth,
}

/// What a failed wgpu call is reported with: the adapter, and why the device was
/// lost once it is (known for devices pano-gpu opened; a host application's device
/// keeps its own device-lost callback).
#[derive(Clone)]
pub(crate) struct DeviceHealth {
    adapter: String,
    lost: Arc<Mutex<Option<String>>>,
}

impl DeviceHealth {
    /// An error if the device is known to be lost.
    pub(crate) fn check(&self) -> Result<()> {
        match self.lost.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
            Some(reason) => Err(Error::DeviceLost {
                adapter: self.adapter.clone(),
                reason: reason.clone(),
            }),
            None => Ok(()),
        }
    }

    /// `error` of a block of wgpu calls, with the adapter; running out of memory also
    /// names the `bytes` the block allocated for `what`.
    pub(crate) fn error(&self, error: wgpu::Error, what: &'static str, bytes: u64) -> Error {
        if let Err(lost) = self.check() {
            return lost;
        }
        match error {
            wgpu::Error::OutOfMemory { .. } => Error::OutOfMemory {
                adapter: self.adapter.clone(),
                what,
                bytes,
            },
            other => Error::Gpu(format!("{}: {other}", self.adapter)),
        }
    }
}

/// Which adapter a headless [`Gpu`] opens and which kernels it runs: what a host
/// application sets in code, where the CLI reads the environment
/// ([`GpuOptions::from_env`]).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
#[non_exhaustive]
pub struct GpuOptions {
    /// The first adapter whose name contains this (case-insensitive, e.g. `llvmpipe`
    /// or `rtx`); `None`: the default adapter, CPU adapters included.
    pub adapter: Option<String>,
    /// The kernel tier; `None`: the adapter's ([`Tier::for_adapter`]; the cpu tier
    /// where a GPU lacks the gpu tier's limits).
    pub tier: Option<Tier>,
    /// The `n`th discrete GPU (from 0) in PCI bus order, as `nvidia-smi` numbers them
    /// and as schedulers hand them out (`CUDA_VISIBLE_DEVICES`, Ray's
    /// `ray.get_gpu_ids()`), which Vulkan ignores. Used where `adapter` is `None`.
    pub gpu: Option<usize>,
}

impl GpuOptions {
    /// `WGPU_ADAPTER_NAME` and `PANO_GPU_TIER` (`cpu` or `gpu`), where set.
    pub fn from_env() -> Result<Self> {
        let tier = match std::env::var("PANO_GPU_TIER") {
            Ok(name) => Some(
                Tier::parse(&name)
                    .ok_or_else(|| Error::Gpu(format!("PANO_GPU_TIER={name:?}: use cpu or gpu")))?,
            ),
            Err(_) => None,
        };
        Ok(Self {
            adapter: std::env::var("WGPU_ADAPTER_NAME").ok(),
            tier,
            gpu: std::env::var("CUDA_VISIBLE_DEVICES")
                .ok()
                .map(|ids| Self::first_gpu_id(&ids))
                .transpose()?
                .flatten(),
        })
    }

    /// The first of a scheduler's GPU ids (`CUDA_VISIBLE_DEVICES`: `2,3` gives 2; none
    /// for an empty list, which schedulers give a task without GPUs).
    pub fn first_gpu_id(ids: &str) -> Result<Option<usize>> {
        let Some(first) = ids.split(',').map(str::trim).find(|id| !id.is_empty()) else {
            return Ok(None);
        };
        first.parse().map(Some).map_err(|_| {
            Error::NoAdapter(format!(
                " for GPU id {first:?} (CUDA_VISIBLE_DEVICES={ids:?}): pano-gpu maps numeric ids \
                 to discrete GPUs; name the adapter instead (WGPU_ADAPTER_NAME)"
            ))
        })
    }

    /// These options on the `n`th discrete GPU ([`GpuOptions::gpu`]).
    pub fn gpu(mut self, n: usize) -> Self {
        self.gpu = Some(n);
        self
    }

    /// These options with the adapter whose name contains `name`.
    pub fn adapter(mut self, name: impl Into<String>) -> Self {
        self.adapter = Some(name.into());
        self
    }

    /// These options with the kernels of `tier`.
    pub fn tier(mut self, tier: Tier) -> Self {
        self.tier = Some(tier);
        self
    }
}

/// Keeps Mesa's Vulkan device-select layer from printing "error: XDG_RUNTIME_DIR is
/// invalid or not set" on machines without a desktop session (headless servers, CI):
/// the layer connects to the desktop's Wayland display to order the GPUs, which
/// pano-gpu does not need, as it picks its adapter itself. Without a session, and
/// unless `MESA_VK_DEVICE_SELECT` or `NODEVICE_SELECT` is set, it sets
/// `NODEVICE_SELECT=1`. Call it before the first wgpu instance is made.
///
/// # Safety
///
/// It writes the process environment ([`std::env::set_var`]): call it where no other
/// thread may read or write the environment, e.g. first thing in `main`.
pub unsafe fn quiet_headless_vulkan() {
    let set = |k: &str| std::env::var_os(k).is_some();
    if !set("XDG_RUNTIME_DIR") && !set("NODEVICE_SELECT") && !set("MESA_VK_DEVICE_SELECT") {
        // SAFETY: the caller's.
        unsafe { std::env::set_var("NODEVICE_SELECT", "1") };
    }
}

impl Gpu {
    /// A headless device on the adapter `options` name, with the adapter's real
    /// limits. `WGPU_BACKEND` (e.g. `vulkan`, `gl`) picks the backends (default: the
    /// primary ones, [`instance_descriptor`]).
    pub fn new(options: &GpuOptions) -> Result<Self> {
        pollster::block_on(Self::open(options))
    }

    /// [`Gpu::new`] with the options of the environment ([`GpuOptions::from_env`]), as
    /// the CLI and the tests open their device.
    pub fn from_env() -> Result<Self> {
        Self::new(&GpuOptions::from_env()?)
    }

    async fn open(options: &GpuOptions) -> Result<Self> {
        let descriptor = instance_descriptor();
        let backends = descriptor.backends;
        let instance = wgpu::Instance::new(descriptor);
        let adapters = instance.enumerate_adapters(backends).await;
        let names: Vec<String> = adapters
            .iter()
            .map(|a| format!("{} ({:?})", a.get_info().name, a.get_info().backend))
            .collect();
        let adapter = match &options.adapter {
            Some(wanted) => {
                let wanted_lc = wanted.to_lowercase();
                adapters
                    .into_iter()
                    .find(|a| a.get_info().name.to_lowercase().contains(&wanted_lc))
                    .ok_or_else(|| {
                        Error::NoAdapter(format!(
                            " whose name contains {wanted:?} (WGPU_ADAPTER_NAME for the CLI); adapters: [{}]",
                            names.join(", ")
                        ))
                    })?
            }
            None if options.gpu.is_some() => {
                let n = options.gpu.expect("matched");
                let mut discrete: Vec<wgpu::Adapter> = Vec::new();
                for a in adapters {
                    let info = a.get_info();
                    // One adapter per device where several backends show it.
                    let seen = discrete.iter().any(|d| {
                        let d = d.get_info();
                        (d.vendor, d.device, &d.device_pci_bus_id)
                            == (info.vendor, info.device, &info.device_pci_bus_id)
                    });
                    if info.device_type == wgpu::DeviceType::DiscreteGpu && !seen {
                        discrete.push(a);
                    }
                }
                discrete.sort_by_key(|a| a.get_info().device_pci_bus_id);
                let count = discrete.len();
                let adapter = discrete.into_iter().nth(n).ok_or_else(|| {
                    Error::NoAdapter(format!(
                        ": GPU {n} asked for, {count} discrete GPUs found; adapters: [{}]",
                        names.join(", ")
                    ))
                })?;
                log::info!("GPU {n}: {}", adapter.get_info().name);
                adapter
            }
            None => instance
                .request_adapter(&wgpu::RequestAdapterOptions {
                    power_preference: wgpu::PowerPreference::from_env()
                        .unwrap_or(wgpu::PowerPreference::HighPerformance),
                    force_fallback_adapter: false,
                    compatible_surface: None,
                    // The real limits, not WebGPU's fingerprinting buckets.
                    apply_limit_buckets: false,
                })
                .await
                .map_err(|e| {
                    Error::NoAdapter(format!(
                        " ({e}); install a Vulkan driver, e.g. Mesa lavapipe \
                         (apt-get install mesa-vulkan-drivers libvulkan1)"
                    ))
                })?,
        };
        let limits = adapter.limits();
        check_limits(&limits)?;
        let wanted =
            wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::SUBGROUP | wgpu::Features::SHADER_F16;
        let features = adapter.features() & wanted;
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("pano-gpu"),
                required_features: features,
                required_limits: limits,
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })
            .await?;
        let gpu = Self::wrap(device, queue, adapter.get_info(), options.tier)?;
        let lost = gpu.health.lost.clone();
        gpu.device.set_device_lost_callback(move |reason, message| {
            *lost.lock().unwrap_or_else(|e| e.into_inner()) =
                Some(format!("{reason:?}: {message}"));
        });
        Ok(gpu)
    }

    /// Builds on a host application's device and queue, with the kernels of
    /// `options.tier` (the environment is not read). Its limits are checked now, so a
    /// device that is too small fails here with the limit named, not mid-run; an
    /// `options.adapter` that is not part of `info`'s name is an error.
    pub fn from_device(
        device: wgpu::Device,
        queue: wgpu::Queue,
        info: wgpu::AdapterInfo,
        options: &GpuOptions,
    ) -> Result<Self> {
        if let Some(wanted) = &options.adapter
            && !info.name.to_lowercase().contains(&wanted.to_lowercase())
        {
            return Err(Error::NoAdapter(format!(
                ": the host's device is on {}, not an adapter named {wanted:?}",
                info.name
            )));
        }
        check_limits(&device.limits())?;
        Self::wrap(device, queue, info, options.tier)
    }

    /// The kernel tier: `tier` where given, else the adapter's ([`Tier::for_adapter`];
    /// the cpu tier where a GPU lacks the gpu tier's limits).
    fn wrap(
        device: wgpu::Device,
        queue: wgpu::Queue,
        info: wgpu::AdapterInfo,
        tier: Option<Tier>,
    ) -> Result<Self> {
        let health = DeviceHealth {
            adapter: format!("{} ({:?})", info.name, info.backend),
            lost: Arc::default(),
        };
        let gpu = Self {
            tier: Tier::for_adapter(&info),
            max_binding: device.limits().max_storage_buffer_binding_size,
            device,
            queue,
            info,
            pipelines: Mutex::new(HashMap::new()),
            health,
        };
        if let Some(tier) = tier {
            return gpu.with_tier(tier);
        }
        match gpu.tier.missing(&gpu.limits()) {
            Some(missing) => {
                log::warn!(
                    "{}: {missing}; running the cpu tier's kernels",
                    gpu.health.adapter
                );
                gpu.with_tier(Tier::Cpu)
            }
            None => Ok(gpu),
        }
    }

    /// The same device running the kernels of `tier` (its own pipelines); an error
    /// naming the limit where the device cannot run them.
    pub fn with_tier(&self, tier: Tier) -> Result<Self> {
        if let Some(missing) = tier.missing(&self.limits()) {
            return Err(Error::Gpu(format!("{}: {missing}", self.health.adapter)));
        }
        Ok(self.derived(tier, self.max_binding))
    }

    /// The same device binding at most `bytes` at once (at least 4 KiB), so that
    /// smaller tensors than the device's limit go through bound windows: the
    /// windowed paths of every kernel, tested at small sizes.
    pub fn with_max_binding(&self, bytes: u64) -> Self {
        self.derived(self.tier, bytes.clamp(4096, self.max_binding))
    }

    fn derived(&self, tier: Tier, max_binding: u64) -> Self {
        Self {
            device: self.device.clone(),
            queue: self.queue.clone(),
            info: self.info.clone(),
            tier,
            max_binding,
            pipelines: Mutex::new(HashMap::new()),
            health: self.health.clone(),
        }
    }

    /// Which kernels this device runs.
    pub fn tier(&self) -> Tier {
        self.tier
    }

    pub(crate) fn health(&self) -> &DeviceHealth {
        &self.health
    }

    /// The wgpu device, for a host's own buffers and kernels.
    pub fn device(&self) -> &wgpu::Device {
        &self.device
    }

    /// The queue runs are submitted to.
    pub fn queue(&self) -> &wgpu::Queue {
        &self.queue
    }

    /// The adapter the device is on (name, backend, device type, driver).
    pub fn info(&self) -> &wgpu::AdapterInfo {
        &self.info
    }

    /// The device's limits (for a headless device: the adapter's own).
    pub fn limits(&self) -> wgpu::Limits {
        self.device.limits()
    }

    /// Whether per-node GPU times can be measured.
    pub fn has_timestamps(&self) -> bool {
        self.device
            .features()
            .contains(wgpu::Features::TIMESTAMP_QUERY)
    }

    /// Whether kernels may share loads through subgroup operations: the device has
    /// them and its subgroups are at least 8 lanes wide.
    pub fn subgroups(&self) -> bool {
        self.device.features().contains(wgpu::Features::SUBGROUP)
            && self.info.subgroup_min_size >= 8
    }

    /// Whether kernels may unpack halves held two a float (`unpack2x16float`; the cpu
    /// tier's LSTM, where its weights are halves): taken as the device having
    /// `SHADER_F16` enabled, which a headless device does where the adapter has it
    /// (wgpu allows the unpacking on llvmpipe only then; a host's own device needs it
    /// enabled for this path).
    pub fn halves(&self) -> bool {
        self.device.features().contains(wgpu::Features::SHADER_F16)
    }

    /// Largest byte range one storage binding may cover on this device.
    pub(crate) fn max_binding(&self) -> u64 {
        self.max_binding
    }

    pub(crate) fn binding_alignment(&self) -> u64 {
        u64::from(self.device.limits().min_storage_buffer_offset_alignment)
    }

    /// The compiled pipeline of a shader, built on first use.
    pub(crate) fn pipeline(&self, shader: &'static Shader) -> Arc<wgpu::ComputePipeline> {
        let mut cache = self.pipelines.lock().unwrap_or_else(|e| e.into_inner());
        cache
            .entry(shader.name)
            .or_insert_with(|| Arc::new(shader.create_pipeline(&self.device, self.subgroups())))
            .clone()
    }

    /// A human-readable description of the adapter and the limits that matter here.
    pub fn describe(&self) -> String {
        let l = self.limits();
        let i = &self.info;
        format!(
            "adapter: {} ({:?}, {:?})\ndriver: {} {}\nkernel tier: {}\n\
             max_buffer_size: {} MiB\nmax_storage_buffer_binding_size: {} MiB\n\
             min_storage_buffer_offset_alignment: {} B\nmax_storage_buffers_per_shader_stage: {}\n\
             max_compute_workgroups_per_dimension: {}\nmax_compute_invocations_per_workgroup: {}\n\
             max_compute_workgroup_storage_size: {} KiB\ntimestamp queries: {}\n\
             subgroups: {} (sizes {}-{})\nhalves unpacked (f16): {}",
            i.name,
            i.backend,
            i.device_type,
            i.driver,
            i.driver_info,
            self.tier.name(),
            l.max_buffer_size >> 20,
            l.max_storage_buffer_binding_size >> 20,
            l.min_storage_buffer_offset_alignment,
            l.max_storage_buffers_per_shader_stage,
            l.max_compute_workgroups_per_dimension,
            l.max_compute_invocations_per_workgroup,
            l.max_compute_workgroup_storage_size >> 10,
            if self.has_timestamps() { "yes" } else { "no" },
            if self.subgroups() { "used" } else { "not used" },
            i.subgroup_min_size,
            i.subgroup_max_size,
            if self.halves() { "yes" } else { "no" },
        )
    }
}

/// Names the first limit below what the kernels need.
fn check_limits(have: &wgpu::Limits) -> Result<()> {
    let need = required_limits();
    let checks: [(&str, u64, u64); 5] = [
        (
            "max_storage_buffers_per_shader_stage",
            have.max_storage_buffers_per_shader_stage.into(),
            need.max_storage_buffers_per_shader_stage.into(),
        ),
        (
            "max_compute_workgroup_size_x",
            have.max_compute_workgroup_size_x.into(),
            need.max_compute_workgroup_size_x.into(),
        ),
        (
            "max_compute_invocations_per_workgroup",
            have.max_compute_invocations_per_workgroup.into(),
            need.max_compute_invocations_per_workgroup.into(),
        ),
        (
            "max_compute_workgroups_per_dimension",
            have.max_compute_workgroups_per_dimension.into(),
            need.max_compute_workgroups_per_dimension.into(),
        ),
        (
            "max_storage_buffer_binding_size",
            have.max_storage_buffer_binding_size,
            need.max_storage_buffer_binding_size,
        ),
    ];
    for (name, have, need) in checks {
        if have < need {
            return Err(Error::DeviceTooLimited(format!(
                "{name} is {have}, pano-gpu needs at least {need}"
            )));
        }
    }
    Ok(())
}

/// One WGSL compute shader (entry point `main`): its name, and its full text for a
/// device that may share loads through subgroups or may not.
#[derive(Debug)]
pub struct Shader {
    /// The shader's name: its pipeline's label and key in a [`Gpu`]'s cache.
    pub name: &'static str,
    /// The tiers that dispatch it.
    pub tiers: &'static [Tier],
    /// Assembles the WGSL text (preludes included), with subgroup operations where
    /// `subgroups` is true ([`Gpu::subgroups`]).
    pub source: fn(subgroups: bool) -> String,
}

impl Shader {
    fn create_pipeline(&self, device: &wgpu::Device, subgroups: bool) -> wgpu::ComputePipeline {
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(self.name),
            source: wgpu::ShaderSource::Wgsl((self.source)(subgroups).into()),
        });
        device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(self.name),
            layout: None,
            module: &module,
            entry_point: Some("main"),
            compilation_options: Default::default(),
            cache: None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_adapters_get_the_cpu_tier_and_gpus_the_gpu_tier() {
        use wgpu::DeviceType::*;
        for (device_type, tier) in [
            (Cpu, Tier::Cpu),
            (DiscreteGpu, Tier::Gpu),
            (IntegratedGpu, Tier::Gpu),
            (VirtualGpu, Tier::Gpu),
            (Other, Tier::Gpu),
        ] {
            let info = wgpu::AdapterInfo::new(device_type, wgpu::Backend::Vulkan);
            assert_eq!(Tier::for_adapter(&info), tier, "{device_type:?}");
        }
    }

    #[test]
    fn the_gpu_tier_names_the_limit_a_device_lacks() {
        let small = wgpu::Limits {
            max_compute_workgroup_storage_size: 4096,
            ..wgpu::Limits::default()
        };
        let why = Tier::Gpu.missing(&small).expect("4 KiB is too little");
        assert!(
            why.contains("max_compute_workgroup_storage_size is 4096"),
            "{why}"
        );
        assert_eq!(Tier::Gpu.missing(&wgpu::Limits::default()), None);
        assert_eq!(Tier::Cpu.missing(&small), None);
    }

    #[test]
    fn schedulers_gpu_ids_map_to_the_first_numeric_one() {
        assert_eq!(GpuOptions::first_gpu_id("2,3").unwrap(), Some(2));
        assert_eq!(GpuOptions::first_gpu_id(" 1 ").unwrap(), Some(1));
        assert_eq!(GpuOptions::first_gpu_id("").unwrap(), None);
        let err = GpuOptions::first_gpu_id("GPU-5a1b")
            .unwrap_err()
            .to_string();
        assert!(err.contains("WGPU_ADAPTER_NAME"), "{err}");
    }
}
