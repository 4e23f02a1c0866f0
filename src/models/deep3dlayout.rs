//! Deep3DLayout (Pintore et al., SIGGRAPH Asia 2021; docs/networks/deep3dlayout.md):
//! ResNet-18 and gravity-aligned features (GAF), then two refinement stages that deform
//! an icosphere: vertex pooling of the GAF maps, a pre-norm transformer over the
//! vertices, a bottleneck, six graph convolutions and a vertex offset; between the
//! stages the mesh and its features are subdivided once. Built from weights with the
//! authors' state-dict names.

use crate::error::{Error, Result};
use crate::geometry::icosphere::ico_sphere;
use crate::geometry::mesh::TriangleMesh;
use crate::graph::{Executable, Graph, RunOptions, TensorId};
use crate::kernels::Activation;
use crate::layers::conv::{Conv, LR_PAD};
use crate::layers::encoder::Encoder;
use crate::layers::graph_conv::graph_conv;
use crate::layers::resnet::ResNetConfig;
use crate::layers::{attention, linear};
use crate::models::{Input, Network, Output, Part, check_model, stated_size, width_of};
use crate::tensor::HostTensor;
use crate::weights::{Vars, Weights};

/// The published icosphere level (642 vertices, then 2562).
pub const LEVEL: usize = 3;
/// The finest level built: the second stage attends over the once more subdivided
/// mesh, whose scores grow as its vertex count squared (level 4: 4 x 10242^2 floats).
pub const MAX_LEVEL: usize = 4;
const ENCODER: &str = "feature_extractor.encoder";
const TRANSFORMER: &str = "projection.mhsa.encoder.transen.layers.0";
const HEADS: usize = 4;
const GRAPH_CONVS: usize = 6;

/// What fixes Deep3DLayout's shapes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LayoutConfig {
    /// (H, W): the weights fix none; the published 512x1024.
    pub size: [usize; 2],
    /// The icosphere's level (the output mesh is one level finer).
    pub level: usize,
    /// The encoder under `feature_extractor.encoder` (published: ResNet-18).
    pub encoder: Encoder,
    /// The graph convolutions' width (published: 128).
    pub hidden: usize,
    /// The transformers' feed-forward width (published: 2048).
    pub ff: usize,
}

/// Deep3DLayout compiled for one input size: load once, predict many.
pub struct Deep3DLayout {
    exe: Executable,
    size: [usize; 2],
    faces: Vec<[u32; 3]>,
}

impl Network for Deep3DLayout {
    type Config = LayoutConfig;
    const MODEL: crate::models::Model = crate::models::Model::Layout;
    const OUTPUT: Output = Output::Vertices;
    const PARTS: [Part; 4] = [
        ("encoder", &[]),
        ("gaf", &["slicing_module"]),
        ("stage0", &["p2m.stages.0", "p2m:icosphere"]),
        ("stage1", &["p2m", "output"]),
    ];

    fn compiled(exe: Executable, config: &LayoutConfig) -> Self {
        Self {
            exe,
            size: config.size,
            faces: output_faces(config.level),
        }
    }

    /// The size and level are the metadata's, else the published ones.
    fn config_of(w: &Weights) -> Result<LayoutConfig> {
        check_model(w, Self::MODEL)?;
        let level = match w.metadata("icosphere_level") {
            Some(l) => l
                .parse()
                .map_err(|_| w.error(format!("metadata icosphere_level {l:?} is not a number")))?,
            None => LEVEL,
        };
        Ok(LayoutConfig {
            size: stated_size(w)?.unwrap_or(Self::SIZE),
            level,
            encoder: Encoder::of(w, ENCODER)?,
            hidden: width_of(w, "p2m.stages.0.bottleneck.weight")?,
            ff: width_of(w, &format!("p2m.stages.0.{TRANSFORMER}.linear1.weight"))?,
        })
    }

    fn published(size: [usize; 2]) -> Result<LayoutConfig> {
        Ok(LayoutConfig {
            size,
            level: LEVEL,
            encoder: Encoder::ResNet(ResNetConfig::RESNET18),
            hidden: 128,
            ff: 2048,
        })
    }

    fn inputs(config: &LayoutConfig) -> Vec<Input> {
        vec![Input::rgb(config.size)]
    }

    /// Deep3DLayout on `rgb` `[1, 3, H, W]`: the stage-1 vertices `[n, 3]` (the stage-0
    /// ones are node `p2m.stages.0`), camera at the origin, Z up, PyTorch3D order.
    fn build(
        g: &mut Graph,
        vs: &Vars,
        config: &LayoutConfig,
        inputs: &[TensorId],
    ) -> Result<TensorId> {
        let level = config.level;
        if level > MAX_LEVEL {
            return Err(Error::shape(
                "p2m:icosphere",
                format!("icosphere level {level}: levels 0 to {MAX_LEVEL} are supported"),
            ));
        }
        let maps = gravity_aligned_features(g, vs, config, inputs[0])?;
        let sphere = ico_sphere(level);
        let coords: Vec<f32> = sphere.verts.concat();
        let verts = g.constant("p2m:icosphere", &[sphere.verts.len(), 3], coords)?;
        let stages = vs.pp("p2m").pp("stages");
        let (moved, features) = stage(g, &stages.pp(0), config, &maps, (verts, &sphere), None)?;
        let (fine, table) = sphere.subdivide();
        let verts1 = g.gather_rows("p2m:subdivided_vertices", moved, None, &table)?;
        let features1 = g.gather_rows("p2m:subdivided_features", features, None, &table)?;
        let stage1 = stages.pp(1);
        let out = stage(g, &stage1, config, &maps, (verts1, &fine), Some(features1))?.0;
        g.reshape("output", out, &[fine.verts.len(), 3])
    }
}

/// Normalised RGB `[1, 3, H, W]` in [0, 1] to the four GAF maps G0..G3: per encoder
/// level of c channels, three Conv2d 3x3 stride (2,1) + bias + ELU blocks,
/// c -> c/2 -> c/4 -> c (`slicing_module.slc_lst.{i}.layer.{j}.layers.0.1.*`).
fn gravity_aligned_features(
    g: &mut Graph,
    vs: &Vars,
    config: &LayoutConfig,
    rgb: TensorId,
) -> Result<[TensorId; 4]> {
    let x = config.encoder.normalize(g, rgb)?;
    let levels = config.encoder.features(g, &vs.pp(ENCODER), x)?;
    let mut maps = levels;
    for (i, level) in levels.into_iter().enumerate() {
        let module = vs.pp("slicing_module").pp("slc_lst").pp(i);
        let c = g.shape(level)[1];
        let mut y = level;
        for (j, out) in [c / 2, c / 4, c].into_iter().enumerate() {
            let block = module.pp("layer").pp(j);
            y = Conv::new(out, 3, LR_PAD)
                .stride([2, 1])
                .with_bias()
                .activation(Activation::Elu { alpha: 1.0 })
                .build(g, &block.pp("layers.0.1"), block.path(), y)?;
        }
        // The level's module output is its last block's.
        let shape = g.shape(y).to_vec();
        maps[i] = g.reshape(module.path(), y, &shape)?;
    }
    Ok(maps)
}

/// One refinement stage (module `vs`, `p2m.stages.{s}`) on vertices `verts` `[n, 3]`
/// of `mesh`'s topology; returns the moved vertices (node `{path}`) and the last
/// features.
fn stage(
    g: &mut Graph,
    vs: &Vars,
    config: &LayoutConfig,
    maps: &[TensorId; 4],
    (verts, mesh): (TensorId, &TriangleMesh),
    previous: Option<TensorId>,
) -> Result<(TensorId, TensorId)> {
    let n = mesh.verts.len();
    let mut pooled = Vec::new();
    for (i, &map) in maps.iter().enumerate() {
        pooled.push(g.grid_sample(&vs.step(&format!("pool{i}")), map, verts, true)?);
    }
    let features = g.concat(&vs.step("pooled"), &pooled, 1)?;
    let d = g.shape(features)[1];
    let pe = g.constant(
        &vs.step("position_encoding"),
        &[n, d],
        attention::sinusoidal_encoding(n, d),
    )?;
    let x = g.add(&vs.step("encoded"), features, pe)?;
    let x = attention::prenorm_encoder_layer(g, &vs.pp(TRANSFORMER), x, HEADS, config.ff)?;
    // Fused with its ReLU, so not the bottleneck module's own output.
    let relu = vs.step("bottleneck_relu");
    let b = linear(
        g,
        &vs.pp("bottleneck"),
        &relu,
        x,
        config.hidden,
        Activation::Relu,
    )?;
    let mut parts = vec![b, verts];
    parts.extend(previous);
    let mut h = g.concat(&vs.step("gconv_input0"), &parts, 1)?;
    let neighbours = mesh.neighbours();
    let mut f = h;
    for k in 0..GRAPH_CONVS {
        let conv = vs.pp("gconvs").pp(k);
        let y = graph_conv(g, &conv, h, &neighbours, config.hidden)?;
        f = g.activation(&conv.step("relu"), y, Activation::Relu)?;
        h = g.concat(&vs.step(&format!("gconv_input{}", k + 1)), &[f, verts], 1)?;
    }
    let offset = vs.pp("vert_offset");
    let offset = linear(g, &offset, offset.path(), h, 3, Activation::Identity)?;
    let moved = g.add(vs.path(), verts, offset)?;
    Ok((moved, f))
}

/// The faces of the output mesh (stage 1) for `level`.
pub fn output_faces(level: usize) -> Vec<[u32; 3]> {
    ico_sphere(level).subdivide().0.faces
}

network_calls!(Deep3DLayout);

impl Deep3DLayout {
    /// The published input size.
    pub const SIZE: [usize; 2] = [512, 1024];

    /// The room mesh of `rgb` `[1, 3, H, W]` in [0, 1]: the stage-1 vertices (network
    /// frame under a level camera, else the camera's: at the origin, Z up) and the
    /// faces, PyTorch3D order.
    pub fn predict(&self, rgb: &HostTensor) -> Result<TriangleMesh> {
        let run = self.exe.run(&[("rgb", rgb)], &RunOptions::default())?;
        let v = run.into_single_output().data;
        Ok(TriangleMesh {
            verts: v.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(),
            faces: self.faces.clone(),
        })
    }
}
