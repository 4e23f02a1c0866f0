//! pano-gpu: indoor 360° panoramas to depth and room layout, with hand-written WGSL
//! compute kernels on wgpu.
//!
//! The engine: [`Gpu`] (a headless device or the host application's own), the kernel
//! library ([`kernels`]: one module per op), and static graphs ([`Graph`]) compiled into an [`Executable`]
//! that plans memory, records a run into one submission and reads back named taps.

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
pub mod synth;
pub mod tensor;
pub mod weights;

pub use error::{Error, Result};
pub use gpu::{Gpu, Tier, instance_descriptor};
pub use graph::{Executable, Graph, MemoryReport, NodeTime, RunOptions, RunOutput, TensorId};
pub use kernels::conv2d::{BatchNorm, Conv2d};
pub use kernels::lstm::LstmLayer;
pub use kernels::resize::ResizeMode;
pub use kernels::{Activation, PadMode};
pub use tensor::HostTensor;
pub use weights::{Vars, WeightSource, Weights};
/// The wgpu this crate is built on, for host applications that share their device.
pub use wgpu;
