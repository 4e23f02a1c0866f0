//! The networks. Each is one [`Network`] implementation: its configuration read from
//! weights, its graph built through a [`WeightSource`] (a file, or seeded random
//! weights of the shapes it asks for), and its parts for the benchmark.

/// What every network answers without importing [`Network`]: its constructors, its
/// input size, its compiled graph and the handle of its output on the device. The
/// networks hold their graph in `exe` and their input size in `size`.
macro_rules! network_calls {
    ($net:ty) => {
        impl $net {
            /// Loads weights (safetensors, the authors' key names) and compiles the
            /// network in the configuration they hold, for a level camera
            /// ([`Network::load`](crate::models::Network::load)).
            pub fn load(gpu: &crate::Gpu, path: &std::path::Path) -> crate::Result<Self> {
                <Self as crate::models::Network>::load(gpu, path)
            }

            /// Compiles the network in `config` with the weights of `source`, for a
            /// camera under `tilt` ([`Network::new`](crate::models::Network::new)).
            pub fn new(
                gpu: &crate::Gpu,
                source: &crate::WeightSource,
                config: &<Self as crate::models::Network>::Config,
                tilt: crate::geometry::gravity::Tilt,
            ) -> crate::Result<Self> {
                <Self as crate::models::Network>::new(gpu, source, config, tilt)
            }

            /// The configuration `w` holds
            /// ([`Network::config_of`](crate::models::Network::config_of)).
            pub fn config_of(
                w: &crate::Weights,
            ) -> crate::Result<<Self as crate::models::Network>::Config> {
                <Self as crate::models::Network>::config_of(w)
            }

            /// The input size `[H, W]` the network was compiled for.
            pub fn size(&self) -> [usize; 2] {
                self.size
            }

            /// The compiled graph, e.g. to run it with its output left on the device
            /// ([`crate::RunOptions::outputs_on_device`]).
            pub fn executable(&self) -> &crate::Executable {
                &self.exe
            }

            /// The network's output: the handle of its buffer on the device
            /// ([`crate::Executable::buffer_of`]), which holds the last run's result
            /// when the outputs stay on the device, whatever the camera's tilt.
            pub fn output(&self) -> crate::TensorId {
                self.exe.outputs()[0]
            }
        }
    };
}

pub mod deep3dlayout;
pub mod dpc;
pub mod slicenet;
pub mod tta;

use std::path::Path;

use crate::error::Result;
use crate::geometry::gravity::Tilt;
use crate::gpu::Gpu;
use crate::graph::{Executable, Graph, TensorId};
use crate::weights::{Vars, WeightSource, Weights};

/// The three networks, by the name the CLI, the benchmarks and the `model` entry of a
/// converted checkpoint's metadata give them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Model {
    /// [`SliceNet`](crate::SliceNet): RGB to depth.
    SliceNet,
    /// [`Dpc`](crate::Dpc): RGB and optional sparse depth to depth.
    Dpc,
    /// [`Deep3DLayout`](crate::Deep3DLayout): RGB to a closed room mesh.
    Layout,
}

impl Model {
    /// Every network.
    pub const ALL: [Model; 3] = [Model::SliceNet, Model::Dpc, Model::Layout];

    /// `slicenet`, `dpc` or `layout`.
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.key() == name)
    }

    /// The lower-case name the CLI and checkpoint metadata use: `slicenet`, `dpc` or
    /// `layout` ([`Model::parse`] reads it back).
    pub fn key(self) -> &'static str {
        match self {
            Model::SliceNet => "slicenet",
            Model::Dpc => "dpc",
            Model::Layout => "layout",
        }
    }

    /// The published name, for messages and reports: `SliceNet`, `DPC` or
    /// `Deep3DLayout`.
    pub fn name(self) -> &'static str {
        match self {
            Model::SliceNet => "SliceNet",
            Model::Dpc => "DPC",
            Model::Layout => "Deep3DLayout",
        }
    }
}

/// A graph input of a network.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Input {
    /// The name a run gives it by ([`Executable::run`]): `rgb` or `sparse`.
    pub name: &'static str,
    /// Its shape, e.g. `[1, 3, H, W]`.
    pub shape: Vec<usize>,
    /// A depth map: levelled for a tilted camera by nearest samples (no blending across
    /// edges; sparse samples stay single), not bilinearly.
    pub depth: bool,
}

impl Input {
    /// `rgb` `[1, 3, H, W]` in [0, 1].
    pub fn rgb([h, w]: [usize; 2]) -> Self {
        Self {
            name: "rgb",
            shape: vec![1, 3, h, w],
            depth: false,
        }
    }

    /// `sparse` `[1, 1, H, W]`: depth in metres where there is a sample, else 0.
    pub fn sparse([h, w]: [usize; 2]) -> Self {
        Self {
            name: "sparse",
            shape: vec![1, 1, h, w],
            depth: true,
        }
    }
}

/// What a network's output is, to return it to a tilted camera's frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Output {
    /// An equirectangular depth map `[1, (1,) H, W]`: resampled by nearest samples.
    DepthMap,
    /// Vertices `[n, 3]`: rotated.
    Vertices,
}

/// A part of a network for the benchmark's split: its name and the label prefixes of
/// its nodes.
pub type Part = (&'static str, &'static [&'static str]);

/// One network: what its shapes depend on, and how its graph is built.
pub trait Network {
    /// Everything that fixes the network's tensor shapes: input size, widths, depths.
    type Config: Clone + std::fmt::Debug + PartialEq;

    /// Which of the three networks this is.
    const MODEL: Model;

    /// What its output is (a depth map or mesh vertices), to return it to a tilted
    /// camera's frame.
    const OUTPUT: Output;

    /// The parts a run is split into, in graph order; a node whose label starts with
    /// none of a later part's prefixes belongs to the first.
    const PARTS: [Part; 4];

    /// The configuration `w` holds: from the metadata `pano-gpu convert` writes, else
    /// from the tensors' names and shapes. Weights whose metadata names another model
    /// are refused.
    fn config_of(w: &Weights) -> Result<Self::Config>;

    /// The published network at input size `[H, W]` (benchmarks, random weights).
    fn published(size: [usize; 2]) -> Result<Self::Config>;

    /// The graph's inputs, in the order [`Network::build`] takes them.
    fn inputs(config: &Self::Config) -> Vec<Input>;

    /// Builds the network on `inputs` with the weights of `vs`; returns its output
    /// (node `output`).
    fn build(
        g: &mut Graph,
        vs: &Vars,
        config: &Self::Config,
        inputs: &[TensorId],
    ) -> Result<TensorId>;

    /// The network compiled into `exe` in `config`.
    fn compiled(exe: Executable, config: &Self::Config) -> Self
    where
        Self: Sized;

    /// Compiles the network in `config` with the weights of `source`, for a camera
    /// under `tilt` (levelled inside the graph; `Tilt::default()`: a level camera).
    fn new(gpu: &Gpu, source: &WeightSource, config: &Self::Config, tilt: Tilt) -> Result<Self>
    where
        Self: Sized,
    {
        let exe = Executable::new(gpu, graph::<Self>(source, config, tilt)?)?;
        Ok(Self::compiled(exe, config))
    }

    /// Loads weights (safetensors, the authors' key names; docs/networks/dpc.md's for DPC) and
    /// compiles the network in the configuration they hold, for a level camera.
    fn load(gpu: &Gpu, path: &Path) -> Result<Self>
    where
        Self: Sized,
    {
        let w = Weights::load(path)?;
        Self::new(
            gpu,
            &WeightSource::file(&w),
            &Self::config_of(&w)?,
            Tilt::default(),
        )
    }

    /// The part of a node, from its label.
    fn part_of(label: &str) -> &'static str {
        let owner = Self::PARTS[1..]
            .iter()
            .find(|(_, prefixes)| prefixes.iter().any(|p| label.starts_with(p)));
        owner.unwrap_or(&Self::PARTS[0]).0
    }
}

/// The whole graph of `N` in `config` with the weights of `source`, for a camera
/// under `tilt`: inputs declared and levelled (nodes `gravity:{input}`), the output
/// returned to the camera's frame (node `gravity:output`) and marked; an untilted
/// camera gets neither. Every tensor of a file must be one a layer took: such weights
/// are for another configuration, and running without the tensor would silently give
/// another network.
pub fn graph<N: Network>(source: &WeightSource, config: &N::Config, tilt: Tilt) -> Result<Graph> {
    let mut g = Graph::new();
    let mut inputs = Vec::new();
    for input in N::inputs(config) {
        let mut x = g.input(input.name, &input.shape)?;
        if !tilt.is_level() {
            let label = format!("gravity:{}", input.name);
            x = g.rotate_equirect(&label, x, tilt.levelling(), input.depth)?;
        }
        inputs.push(x);
    }
    let mut output = N::build(&mut g, &source.root(), config, &inputs)?;
    if !tilt.is_level() {
        output = to_camera_frame(&mut g, output, N::OUTPUT, tilt)?;
    }
    g.output(output);
    if let Some(w) = source.weights()
        && let Some(key) = source.unused().first()
    {
        return Err(w.error(format!(
            "{key} {:?} is part of no {} layer",
            w.shape_of(key)?,
            N::MODEL.name()
        )));
    }
    Ok(g)
}

/// A levelled network's `output` seen from the tilted camera.
fn to_camera_frame(g: &mut Graph, output: TensorId, kind: Output, tilt: Tilt) -> Result<TensorId> {
    let rotation = tilt.unlevelling();
    match kind {
        Output::DepthMap => {
            let [h, w] = match *g.shape(output) {
                [.., h, w] => [h, w],
                ref s => unreachable!("a depth map has two axes, got {s:?}"),
            };
            let map = g.reshape("gravity:output_map", output, &[1, 1, h, w])?;
            g.rotate_equirect("gravity:output", map, rotation, true)
        }
        Output::Vertices => {
            // Row vectors: v R is R^T v.
            let r = g.constant("gravity:rotation", &[3, 3], rotation.concat())?;
            g.matmul("gravity:output", output, r, false, 1.0)
        }
    }
}

/// Refuses weights whose metadata (written by `pano-gpu convert`) names another model
/// than `model`; files without that entry pass.
fn check_model(w: &Weights, model: Model) -> Result<()> {
    match w.metadata("model") {
        Some(m) if m != model.key() => {
            let holds = Model::parse(m).map_or(m.to_string(), |m| m.name().to_string());
            Err(w.error(format!(
                "these are weights of {holds}, not {}",
                model.name()
            )))
        }
        _ => Ok(()),
    }
}

/// The input size (H, W) the metadata states (`input_size`, e.g. `512x1024`).
fn stated_size(w: &Weights) -> Result<Option<[usize; 2]>> {
    let Some(s) = w.metadata("input_size") else {
        return Ok(None);
    };
    let parse = || {
        let (h, width) = s.split_once('x')?;
        Some([h.parse().ok()?, width.parse().ok()?])
    };
    parse()
        .map(Some)
        .ok_or_else(|| w.error(format!("metadata input_size {s:?} is not HxW")))
}

/// The first axis of tensor `key`: a layer's output width (an error where it is 0).
fn width_of(w: &Weights, key: &str) -> Result<usize> {
    match w.shape_of(key)?.first() {
        Some(&width) if width > 0 => Ok(width),
        _ => Err(w.error(format!("{key} has no output channels"))),
    }
}

/// Height 2^blocks of a decoder that doubles a 1-row map `blocks` times (an error past
/// any size a graph can take).
fn doubled_height(w: &Weights, blocks: usize) -> Result<usize> {
    match blocks {
        0..=16 => Ok(1 << blocks),
        _ => Err(w.error(format!(
            "{blocks} decoder blocks: more than any input height"
        ))),
    }
}

/// How many `pattern(j)` keys `w` holds for j = 0, 1, ...
fn count_of(w: &Weights, pattern: impl Fn(usize) -> String) -> usize {
    (0..).take_while(|&j| w.contains(&pattern(j))).count()
}
