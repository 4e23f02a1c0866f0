//! pano-gpu: indoor 360° panoramas to depth and room layout, with hand-written WGSL
//! compute kernels on wgpu.
//!
//! Three networks, at the crate root: [`SliceNet`] (RGB to depth), [`Dpc`] (RGB and
//! optional sparse depth to depth) and [`Deep3DLayout`] (RGB to a closed room mesh).
//! Each loads once and predicts many times on a [`Gpu`]: a headless device
//! ([`Gpu::new`], [`GpuOptions`]) or the host application's own
//! ([`Gpu::from_device`]).
//!
//! ```
//! use pano_gpu::io::{DepthMap, RgbImage};
//! use pano_gpu::{Gpu, SliceNet};
//!
//! # fn main() -> pano_gpu::Result<()> {
//! let gpu = Gpu::from_env()?; // or Gpu::new(&GpuOptions::default().adapter("llvmpipe"))
//! let net = SliceNet::load(&gpu, "weights/slicenet_synth_256x512.safetensors".as_ref())?;
//! let rgb = RgbImage::read("examples/synthetic_room.png".as_ref())?;
//! let depth = DepthMap::from_tensor(&net.predict(&rgb.to_tensor(net.size()))?);
//! assert_eq!((depth.width, depth.height), (512, 256));
//! assert!(depth.metres.iter().all(|d| d.is_finite() && *d > 0.0));
//! # Ok(())
//! # }
//! ```
//!
//! The depth can stay on the device for the host's own kernels: run the network's
//! [`Executable`] with its outputs on the device and take the buffer of its output.
//!
//! ```
//! use pano_gpu::{Gpu, HostTensor, RunOptions, SliceNet};
//!
//! # fn main() -> pano_gpu::Result<()> {
//! let gpu = Gpu::from_env()?;
//! let net = SliceNet::load(&gpu, "weights/slicenet_synth_256x512.safetensors".as_ref())?;
//! let [h, w] = net.size();
//! let rgb = HostTensor::new(&[1, 3, h, w], vec![0.5; 3 * h * w]);
//! let exe = net.executable();
//! exe.run(&[("rgb", &rgb)], &RunOptions::default().outputs_on_device(true))?;
//! let depth: &pano_gpu::wgpu::Buffer = exe.buffer_of(net.output()).expect("an output");
//! assert!(depth.size() >= (h * w * 4) as u64);
//! # Ok(())
//! # }
//! ```
//!
//! Underneath is the engine: the kernel library ([`kernels`]: one module per op), and
//! static graphs ([`Graph`]) compiled into an [`Executable`] that plans memory, records
//! a run into one submission and reads back its outputs and any tapped tensor.
//!
//! Features: `cli` (default) builds the `pano-gpu` binary and its dependencies, and
//! implies `synth`, the procedural room generator (`pano_gpu::synth`); `default-features =
//! false` is the library alone.

#![warn(missing_docs)]

pub mod bench;
pub mod checkpoint;
pub mod error;
pub mod geometry;
pub mod gpu;
pub mod graph;
pub mod io;
pub mod kernels;
pub mod layers;
pub mod metrics;
pub mod models;
pub mod sparse;
#[cfg(feature = "synth")]
pub mod synth;
pub mod tensor;
pub mod weights;

pub use error::{Error, Result};
pub use gpu::{Gpu, GpuOptions, Tier, instance_descriptor};
pub use graph::{Executable, Graph, MemoryReport, NodeTime, RunOptions, RunOutput, TensorId};
pub use kernels::conv2d::{BatchNorm, Conv2d};
pub use kernels::lstm::LstmLayer;
pub use kernels::resize::ResizeMode;
pub use kernels::{Activation, Major, PadMode};
pub use models::deep3dlayout::Deep3DLayout;
pub use models::dpc::Dpc;
pub use models::slicenet::SliceNet;
pub use tensor::HostTensor;
pub use weights::{Vars, WeightSource, Weights};
/// The wgpu this crate is built on, for host applications that share their device.
pub use wgpu;
