//! Every gpu-tier shader on a real GPU compiler without a GPU: Mesa's RADV driver on its
//! null device (`RADV_FORCE_FAMILY`, no AMD hardware) compiles each pipeline variant
//! with AMD's production compiler and reports its registers
//! (`VK_KHR_pipeline_executable_properties`). The gpu tier must spill no register
//! (vector or scalar) and use at most 128 VGPRs on RDNA2 (navi21) and GCN5 (vega10);
//! the table of both tiers is printed (the cpu tier's for information: it is shaped
//! for llvmpipe).
//!
//! RADV reads `RADV_FORCE_FAMILY` when its instance is made, so each family is compiled
//! in a child process of this binary (`PANO_SHADER_STATS_FAMILY`), which prints one
//! line of statistics per module.

use std::collections::BTreeMap;
use std::ffi::CStr;
use std::process::{Command, Stdio};

use ash::vk;
use pano_gpu::Tier;

const FAMILIES: [&str; 2] = ["navi21", "vega10"];
const MAX_VGPRS: u64 = 128;

/// One compiled module's statistics by name (`VGPRs`, `Spilled VGPRs`, `LDS size`, ...).
type Stats = BTreeMap<String, u64>;

#[test]
fn gpu_tier_shaders_fit_amds_register_file() {
    if let Ok(family) = std::env::var("PANO_SHADER_STATS_FAMILY") {
        compile_all(&family);
        return;
    }
    let Some(icd) = radv_icd() else {
        // Machines without Mesa's RADV (macOS, Windows, other drivers) cannot run it;
        // CI installs it with lavapipe (mesa-vulkan-drivers).
        eprintln!("skipped: RADV is not installed (apt-get install mesa-vulkan-drivers)");
        return;
    };
    // Both families at once: AMD's compiler takes minutes over the cpu tier's
    // convolutions (thousands of spilled registers), one core each.
    let children = FAMILIES.map(|family| {
        Command::new(std::env::current_exe().unwrap())
            .args([
                "--exact",
                "gpu_tier_shaders_fit_amds_register_file",
                "--nocapture",
            ])
            .env("PANO_SHADER_STATS_FAMILY", family)
            .env("RADV_FORCE_FAMILY", family)
            .env("VK_ICD_FILENAMES", &icd)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    });
    let mut failures = Vec::new();
    for (family, child) in FAMILIES.into_iter().zip(children) {
        let out = child.wait_with_output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{family}: {stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let target = stdout.lines().find_map(|l| l.strip_prefix("target "));
        println!("{family} ({}):", target.unwrap_or("no target reported"));
        println!(
            "{:<32} {:>5} {:>6} {:>5} {:>6} {:>7} {:>6} {:>5}",
            "module (tiers)", "VGPRs", "spills", "SGPRs", "spills", "scratch", "LDS", "waves"
        );
        let mut seen = 0;
        for line in stdout.lines().filter_map(|l| l.strip_prefix("stats ")) {
            let (name, json) = line.split_once(' ').unwrap();
            let (tiers, stats): (String, Stats) = serde_json::from_str(json).unwrap();
            assert!(
                ["VGPRs", "Spilled VGPRs", "SGPRs", "Spilled SGPRs"]
                    .iter()
                    .all(|k| stats.contains_key(*k)),
                "{family} {name}: the driver reported no register statistics: {stats:?}"
            );
            let get = |k: &str| stats.get(k).copied().unwrap_or(0);
            println!(
                "{:<32} {:>5} {:>6} {:>5} {:>6} {:>7} {:>6} {:>5}",
                format!("{name} ({tiers})"),
                get("VGPRs"),
                get("Spilled VGPRs"),
                get("SGPRs"),
                get("Spilled SGPRs"),
                get("Scratch size"),
                get("LDS size"),
                get("Subgroups per SIMD")
            );
            let spills = get("Spilled VGPRs") + get("Spilled SGPRs");
            if tiers.contains("gpu") && (spills > 0 || get("VGPRs") > MAX_VGPRS) {
                failures.push(format!("{family} {name}: {stats:?}"));
            }
            seen += 1;
        }
        let expected = Tier::ALL
            .iter()
            .flat_map(|&t| pano_gpu::kernels::variants(t))
            .map(|(n, _)| n)
            .collect::<std::collections::BTreeSet<_>>()
            .len();
        assert_eq!(
            seen, expected,
            "{family}: every module of both tiers compiled"
        );
    }
    assert!(
        failures.is_empty(),
        "gpu-tier modules over budget (no spilled VGPR or SGPR, <= {MAX_VGPRS} VGPRs): {failures:#?}"
    );
}

/// RADV's ICD file for this machine's architecture, so that the loader offers the
/// null device and nothing else.
fn radv_icd() -> Option<String> {
    let files: Vec<std::path::PathBuf> = std::fs::read_dir("/usr/share/vulkan/icd.d")
        .ok()?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("radeon_icd"))
        })
        .collect();
    let arch = std::env::consts::ARCH;
    let file = files
        .iter()
        .find(|p| p.to_string_lossy().contains(arch))
        .or(files.first())?;
    Some(file.display().to_string())
}

/// Every module of both tiers (each variant once), compiled on `family`'s null
/// device; prints `stats NAME [TIERS, {statistic: value}]` per module.
fn compile_all(family: &str) {
    let mut modules: BTreeMap<String, (Vec<&str>, String)> = BTreeMap::new();
    for tier in Tier::ALL {
        for (name, source) in pano_gpu::kernels::variants(tier) {
            modules
                .entry(name)
                .or_insert((Vec::new(), source))
                .0
                .push(tier.name());
        }
    }
    let radv = Radv::open(family);
    let t = &radv.target;
    println!(
        "target SPIR-V {}.{}, robustBufferAccess2 {}, workgroup memory zeroed by the driver {}",
        t.spirv_version.0,
        t.spirv_version.1,
        t.robust_buffer_access2,
        t.zero_initialize_workgroup_memory
    );
    for (name, (tiers, source)) in &modules {
        let stats = radv.compile(name, source);
        let line = serde_json::to_string(&(tiers.join("+"), stats)).unwrap();
        println!("stats {name} {line}");
    }
}

/// The SPIR-V of a WGSL module as wgpu 30's Vulkan backend writes it for this device
/// (`wgpu-hal`'s `Adapter::open`: its SPIR-V version for the device's Vulkan version,
/// indices restricted, buffer accesses left to `robustBufferAccess2` where the device has
/// it, workgroup memory zeroed by the driver), and its bindings (group, binding,
/// uniform).
fn spirv(name: &str, source: &str, target: &Target) -> (Vec<u32>, Vec<(u32, u32, bool)>) {
    let module = naga::front::wgsl::parse_str(source).unwrap_or_else(|e| panic!("{name}: {e}"));
    let info = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::all(),
    )
    .subgroup_stages(naga::valid::ShaderStages::COMPUTE)
    .subgroup_operations(naga::valid::SubgroupOperationSet::all())
    .validate(&module)
    .unwrap_or_else(|e| panic!("{name}: {e:?}"));
    let buffer = if target.robust_buffer_access2 {
        naga::proc::BoundsCheckPolicy::Unchecked
    } else {
        naga::proc::BoundsCheckPolicy::Restrict
    };
    let options = naga::back::spv::Options {
        lang_version: target.spirv_version,
        bounds_check_policies: naga::proc::BoundsCheckPolicies {
            index: naga::proc::BoundsCheckPolicy::Restrict,
            buffer,
            image_load: buffer,
            binding_array: naga::proc::BoundsCheckPolicy::Unchecked,
        },
        zero_initialize_workgroup_memory: if target.zero_initialize_workgroup_memory {
            naga::back::spv::ZeroInitializeWorkgroupMemoryMode::Native
        } else {
            naga::back::spv::ZeroInitializeWorkgroupMemoryMode::Polyfill
        },
        ..Default::default()
    };
    let pipeline = naga::back::spv::PipelineOptions {
        shader_stage: naga::ShaderStage::Compute,
        entry_point: "main".into(),
    };
    let words = naga::back::spv::write_vec(&module, &info, &options, Some(&pipeline))
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    let bindings = module
        .global_variables
        .iter()
        .filter_map(|(_, v)| {
            let b = v.binding.as_ref()?;
            Some((b.group, b.binding, v.space == naga::AddressSpace::Uniform))
        })
        .collect();
    (words, bindings)
}

/// A Vulkan device on RADV's null winsys with pipeline statistics.
struct Radv {
    _entry: ash::Entry,
    instance: ash::Instance,
    device: ash::Device,
    executables: ash::khr::pipeline_executable_properties::Device,
    target: Target,
}

/// What of the device decides how wgpu writes SPIR-V for it (`spirv`), enabled on the
/// device as wgpu enables it. Driver-zeroed workgroup memory is taken from Vulkan 1.3
/// (RADV's version), not from the 1.2 extension that wgpu also accepts.
struct Target {
    spirv_version: (u8, u8),
    robust_buffer_access2: bool,
    zero_initialize_workgroup_memory: bool,
}

impl Radv {
    fn open(family: &str) -> Self {
        // SAFETY: plain Vulkan calls on objects made here, in order, on one thread.
        unsafe {
            let entry = ash::Entry::load().expect("the Vulkan loader (libvulkan1)");
            let app = vk::ApplicationInfo::default().api_version(vk::API_VERSION_1_3);
            let instance = entry
                .create_instance(
                    &vk::InstanceCreateInfo::default().application_info(&app),
                    None,
                )
                .expect("a Vulkan instance");
            let (physical, api) = instance
                .enumerate_physical_devices()
                .unwrap()
                .into_iter()
                .map(|p| (p, instance.get_physical_device_properties(p)))
                .find(|(_, props)| {
                    let name = CStr::from_ptr(props.device_name.as_ptr()).to_string_lossy();
                    name.to_lowercase().contains(family)
                })
                .map(|(p, props)| (p, props.api_version))
                .unwrap_or_else(|| panic!("no RADV null device for {family}"));
            let has_extension = |wanted: &CStr| {
                instance
                    .enumerate_device_extension_properties(physical)
                    .unwrap()
                    .iter()
                    .any(|e| CStr::from_ptr(e.extension_name.as_ptr()) == wanted)
            };
            // wgpu's SPIR-V version for the device's Vulkan version.
            let spirv_version = match (vk::api_version_major(api), vk::api_version_minor(api)) {
                (1, 0) => (1, 0),
                (1, 1) => (1, 3),
                (1, 2) => (1, 5),
                _ => (1, 6),
            };
            let mut robustness2 = vk::PhysicalDeviceRobustness2FeaturesEXT::default();
            let mut vulkan13 = vk::PhysicalDeviceVulkan13Features::default();
            let mut supported = vk::PhysicalDeviceFeatures2::default()
                .push_next(&mut robustness2)
                .push_next(&mut vulkan13);
            instance.get_physical_device_features2(physical, &mut supported);
            let robust_buffer_access = supported.features.robust_buffer_access == vk::TRUE;
            let target = Target {
                spirv_version,
                robust_buffer_access2: has_extension(ash::ext::robustness2::NAME)
                    && robustness2.robust_buffer_access2 == vk::TRUE
                    && robust_buffer_access,
                zero_initialize_workgroup_memory: spirv_version >= (1, 6)
                    && vulkan13.shader_zero_initialize_workgroup_memory == vk::TRUE,
            };
            let queue = [vk::DeviceQueueCreateInfo::default()
                .queue_family_index(0)
                .queue_priorities(&[1.0])];
            let mut extensions = vec![ash::khr::pipeline_executable_properties::NAME.as_ptr()];
            if target.robust_buffer_access2 {
                extensions.push(ash::ext::robustness2::NAME.as_ptr());
            }
            let mut executable_info =
                vk::PhysicalDevicePipelineExecutablePropertiesFeaturesKHR::default()
                    .pipeline_executable_info(true);
            let mut robust = vk::PhysicalDeviceRobustness2FeaturesEXT::default()
                .robust_buffer_access2(target.robust_buffer_access2);
            let mut zeroed = vk::PhysicalDeviceVulkan13Features::default()
                .shader_zero_initialize_workgroup_memory(target.zero_initialize_workgroup_memory);
            // wgpu enables robustBufferAccess wherever the device has it.
            let core =
                vk::PhysicalDeviceFeatures::default().robust_buffer_access(robust_buffer_access);
            let mut info = vk::DeviceCreateInfo::default()
                .queue_create_infos(&queue)
                .enabled_extension_names(&extensions)
                .enabled_features(&core)
                .push_next(&mut executable_info);
            if target.robust_buffer_access2 {
                info = info.push_next(&mut robust);
            }
            if target.zero_initialize_workgroup_memory {
                info = info.push_next(&mut zeroed);
            }
            let device = instance
                .create_device(physical, &info, None)
                .expect("a device on the null winsys");
            let executables =
                ash::khr::pipeline_executable_properties::Device::new(&instance, &device);
            Self {
                _entry: entry,
                instance,
                device,
                executables,
                target,
            }
        }
    }

    /// The compiled module's statistics.
    fn compile(&self, name: &str, source: &str) -> Stats {
        let (words, bindings) = spirv(name, source, &self.target);
        // SAFETY: as in `open`; every object made here is destroyed here.
        unsafe {
            let d = &self.device;
            let module = d
                .create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&words), None)
                .unwrap();
            let layout_bindings: Vec<vk::DescriptorSetLayoutBinding> = bindings
                .iter()
                .map(|&(_, binding, uniform)| {
                    vk::DescriptorSetLayoutBinding::default()
                        .binding(binding)
                        .descriptor_type(if uniform {
                            vk::DescriptorType::UNIFORM_BUFFER
                        } else {
                            vk::DescriptorType::STORAGE_BUFFER
                        })
                        .descriptor_count(1)
                        .stage_flags(vk::ShaderStageFlags::COMPUTE)
                })
                .collect();
            assert!(bindings.iter().all(|b| b.0 == 0), "{name}: one bind group");
            let set = d
                .create_descriptor_set_layout(
                    &vk::DescriptorSetLayoutCreateInfo::default().bindings(&layout_bindings),
                    None,
                )
                .unwrap();
            let layout = d
                .create_pipeline_layout(
                    &vk::PipelineLayoutCreateInfo::default().set_layouts(&[set]),
                    None,
                )
                .unwrap();
            let stage = vk::PipelineShaderStageCreateInfo::default()
                .stage(vk::ShaderStageFlags::COMPUTE)
                .module(module)
                .name(c"main");
            let info = vk::ComputePipelineCreateInfo::default()
                .stage(stage)
                .layout(layout)
                .flags(vk::PipelineCreateFlags::CAPTURE_STATISTICS_KHR);
            let pipeline = d
                .create_compute_pipelines(vk::PipelineCache::null(), &[info], None)
                .unwrap_or_else(|(_, e)| panic!("{name}: {e}"))[0];
            let executable = vk::PipelineExecutableInfoKHR::default()
                .pipeline(pipeline)
                .executable_index(0);
            let mut stats = Stats::new();
            for s in self
                .executables
                .get_pipeline_executable_statistics(&executable)
                .unwrap()
            {
                let key = CStr::from_ptr(s.name.as_ptr())
                    .to_string_lossy()
                    .into_owned();
                let value = match s.format {
                    vk::PipelineExecutableStatisticFormatKHR::UINT64 => s.value.u64,
                    vk::PipelineExecutableStatisticFormatKHR::INT64 => s.value.i64.max(0) as u64,
                    vk::PipelineExecutableStatisticFormatKHR::BOOL32 => u64::from(s.value.b32),
                    _ => s.value.f64 as u64,
                };
                stats.insert(key, value);
            }
            d.destroy_pipeline(pipeline, None);
            d.destroy_pipeline_layout(layout, None);
            d.destroy_descriptor_set_layout(set, None);
            d.destroy_shader_module(module, None);
            stats
        }
    }
}

impl Drop for Radv {
    fn drop(&mut self) {
        // SAFETY: nothing made on the device outlives it.
        unsafe {
            self.device.destroy_device(None);
            self.instance.destroy_instance(None);
        }
    }
}
