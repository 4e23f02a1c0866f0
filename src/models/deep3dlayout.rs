//! Deep3DLayout (Pintore et al., SIGGRAPH Asia 2021; ../shared/design/deep3dlayout.md):
//! ResNet-18 and gravity-aligned features (GAF), then two refinement stages that deform
//! an icosphere: vertex pooling of the GAF maps, a pre-norm transformer over the
//! vertices, a bottleneck, six graph convolutions and a vertex offset; between the
//! stages the mesh and its features are subdivided once. Built from weights with the
//! authors' state-dict names.

use crate::error::{Error, Result};
use crate::geometry::icosphere::{Mesh, ico_sphere};
use crate::graph::{Graph, TensorId};
use crate::kernels::Activation;
use crate::layers::{self, attention};
use crate::models::random::RandomWeights;
use crate::models::resnet::{self, ConvSpec};
use crate::weights::Weights;

/// The published icosphere level (642 vertices, then 2562).
pub const LEVEL: usize = 3;
/// The finest level built: the second stage attends over the once more subdivided
/// mesh, whose scores grow as its vertex count squared (level 4: 4 x 10242^2 floats).
pub const MAX_LEVEL: usize = 4;
const ENCODER: &str = "feature_extractor.encoder";
const HEADS: usize = 4;

/// Normalised RGB `[1, 3, H, W]` in [0, 1] to the four GAF maps G0..G3: per encoder
/// level of c channels, three Conv2d 3x3 stride (2,1) + bias + ELU blocks,
/// c -> c/2 -> c/4 -> c (`slicing_module.slc_lst.{i}.layer.{j}.layers.0.1.*`).
pub fn image_features(g: &mut Graph, w: &Weights, rgb: TensorId) -> Result<[TensorId; 4]> {
    let x = resnet::normalize(g, rgb)?;
    let levels = resnet::encoder(g, w, ENCODER, x)?;
    let mut maps = Vec::new();
    for (i, level) in levels.into_iter().enumerate() {
        let mut y = level;
        for j in 0..3 {
            let path = format!("slicing_module.slc_lst.{i}.layer.{j}");
            let spec = ConvSpec {
                path: &format!("{path}.layers.0.1"),
                bn: None,
                stride: [2, 1],
                activation: Activation::Elu { alpha: 1.0 },
                residual: None,
                gate: None,
                upsample_rows: false,
            };
            y = resnet::conv(g, w, &path, y, spec)?;
        }
        // The level's module output is its last block's.
        let shape = g.shape(y).to_vec();
        maps.push(g.reshape(&format!("slicing_module.slc_lst.{i}"), y, &shape)?);
    }
    Ok([maps[0], maps[1], maps[2], maps[3]])
}

/// One refinement stage `p2m.stages.{s}` on vertices `verts` `[n, 3]` of `mesh`'s
/// topology; returns the moved vertices (node `p2m.stages.{s}`) and the last features.
fn stage(
    g: &mut Graph,
    w: &Weights,
    s: usize,
    maps: &[TensorId; 4],
    (verts, mesh): (TensorId, &Mesh),
    previous: Option<TensorId>,
) -> Result<(TensorId, TensorId)> {
    let p = format!("p2m.stages.{s}");
    let n = mesh.verts.len();
    let mut pooled = Vec::new();
    for (i, &map) in maps.iter().enumerate() {
        pooled.push(g.grid_sample(&format!("{p}:pool{i}"), map, verts, true)?);
    }
    let features = g.concat(&format!("{p}:pooled"), &pooled, 1)?;
    let d = g.shape(features)[1];
    let pe = g.constant(
        &format!("{p}:position_encoding"),
        &[n, d],
        attention::sinusoidal_encoding(n, d),
    )?;
    let x = g.add(&format!("{p}:encoded"), features, pe)?;
    let x = attention::prenorm_encoder_layer(
        g,
        w,
        &format!("{p}.projection.mhsa.encoder.transen.layers.0"),
        x,
        HEADS,
    )?;
    // Fused with its ReLU, so not the bottleneck module's own output.
    let b = layers::linear_as(
        g,
        w,
        &format!("{p}.bottleneck"),
        &format!("{p}:bottleneck_relu"),
        x,
        Activation::Relu,
    )?;
    let mut parts = vec![b, verts];
    parts.extend(previous);
    let mut h = g.concat(&format!("{p}:gconv_input0"), &parts, 1)?;
    let neighbours = mesh.neighbours();
    let mut f = h;
    for k in 0..6 {
        let c = format!("{p}.gconvs.{k}");
        let own = layers::linear(g, w, &format!("{c}.w0"), h, Activation::Identity)?;
        let sent = layers::linear(g, w, &format!("{c}.w1"), h, Activation::Identity)?;
        let y = g.gather_rows(&c, sent, Some(own), &neighbours)?;
        f = g.activation(&format!("{c}:relu"), y, Activation::Relu)?;
        h = g.concat(&format!("{p}:gconv_input{}", k + 1), &[f, verts], 1)?;
    }
    let offset = layers::linear(g, w, &format!("{p}.vert_offset"), h, Activation::Identity)?;
    let moved = g.add(&p, verts, offset)?;
    Ok((moved, f))
}

/// Builds Deep3DLayout on `rgb` `[1, 3, H, W]`: returns the stage-1 vertices `[n, 3]`
/// (node "output"; the stage-0 ones are node `p2m.stages.0`), camera at the origin,
/// Z up, PyTorch3D order. `level` is the icosphere's (published: [`LEVEL`]).
pub fn build(g: &mut Graph, w: &Weights, rgb: TensorId, level: usize) -> Result<TensorId> {
    if level > MAX_LEVEL {
        return Err(Error::shape(
            "p2m:icosphere",
            format!("icosphere level {level}: levels 0 to {MAX_LEVEL} are supported"),
        ));
    }
    let maps = image_features(g, w, rgb)?;
    let sphere = ico_sphere(level);
    let coords: Vec<f32> = sphere.verts.iter().flat_map(|v| v.to_array()).collect();
    let verts = g.constant("p2m:icosphere", &[sphere.verts.len(), 3], coords)?;
    let (moved, features) = stage(g, w, 0, &maps, (verts, &sphere), None)?;
    let (fine, table) = sphere.subdivide();
    let verts1 = g.gather_rows("p2m:subdivided_vertices", moved, None, &table)?;
    let features1 = g.gather_rows("p2m:subdivided_features", features, None, &table)?;
    let out = stage(g, w, 1, &maps, (verts1, &fine), Some(features1))?.0;
    g.reshape("output", out, &[fine.verts.len(), 3])
}

/// The backbone's name (`resnet18`).
pub fn backbone(w: &Weights) -> Result<String> {
    resnet::backbone_name(w, ENCODER)
}

/// The faces of the output mesh (stage 1) for `level`.
pub fn output_faces(level: usize) -> Vec<[u32; 3]> {
    ico_sphere(level).subdivide().0.faces
}

/// Deep3DLayout compiled for one input size: load once, predict many.
pub struct Deep3DLayout {
    exe: crate::graph::Executable,
    size: [usize; 2],
    faces: Vec<[u32; 3]>,
}

impl Deep3DLayout {
    /// The published input size.
    pub const SIZE: [usize; 2] = [512, 1024];

    /// The input size and icosphere level `w` was trained for: its metadata's, else
    /// the published [`Deep3DLayout::SIZE`] and [`LEVEL`] (the weights fix neither).
    pub fn config_of(w: &Weights) -> Result<([usize; 2], usize)> {
        let size = w.input_size()?.unwrap_or(Self::SIZE);
        let level = match w.metadata("icosphere_level") {
            Some(l) => l
                .parse()
                .map_err(|_| w.error(format!("metadata icosphere_level {l:?} is not a number")))?,
            None => LEVEL,
        };
        Ok((size, level))
    }

    /// Compiles the network from `w` for an input of `size` (H, W) on a level-`level`
    /// icosphere ([`LEVEL`] for the published checkpoints).
    pub fn build_for(
        gpu: &crate::gpu::Gpu,
        w: &Weights,
        size: [usize; 2],
        level: usize,
    ) -> Result<Self> {
        w.check_model(crate::models::Model::Layout)?;
        let mut g = Graph::new();
        let rgb = g.input("rgb", &[1, 3, size[0], size[1]])?;
        let verts = build(&mut g, w, rgb, level)?;
        g.output(verts);
        w.check_all_used(crate::models::Model::Layout)?;
        Ok(Self {
            exe: crate::graph::Executable::new(gpu, g)?,
            size,
            faces: output_faces(level),
        })
    }

    pub fn size(&self) -> [usize; 2] {
        self.size
    }

    /// The room mesh of `rgb` `[1, 3, H, W]` in [0, 1]: the stage-1 vertices (network
    /// frame: camera at the origin, Z up) and the faces, PyTorch3D order.
    pub fn predict(
        &self,
        rgb: &crate::tensor::HostTensor,
    ) -> Result<crate::io::mesh::TriangleMesh> {
        let mut out = self
            .exe
            .run(&[("rgb", rgb)], &crate::graph::RunOptions::default())?;
        let v = out
            .outputs
            .remove("output")
            .expect("the graph's output")
            .data;
        Ok(crate::io::mesh::TriangleMesh {
            verts: v.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(),
            faces: self.faces.clone(),
        })
    }
}

/// Seeded random weights of Deep3DLayout (deep3dlayout.md's shapes; any input size).
pub fn random_weights(seed: u64) -> Weights {
    let mut r = RandomWeights::new(seed);
    r.resnet(ENCODER, [2, 2, 2, 2], false);
    let mut d = 0;
    for (i, c) in [64, 128, 256, 512].into_iter().enumerate() {
        for (j, (a, b)) in [(c, c / 2), (c / 2, c / 4), (c / 4, c)]
            .into_iter()
            .enumerate()
        {
            r.conv_bias(
                &format!("slicing_module.slc_lst.{i}.layer.{j}.layers.0.1"),
                b,
                a,
                3,
            );
        }
        d += c;
    }
    const HIDDEN: usize = 128;
    for s in 0..2 {
        let p = format!("p2m.stages.{s}");
        r.transformer_layer(
            &format!("{p}.projection.mhsa.encoder.transen.layers.0"),
            d,
            2048,
        );
        r.linear(&format!("{p}.bottleneck"), HIDDEN, d);
        for k in 0..6 {
            let ci = if k == 0 && s == 1 {
                2 * HIDDEN + 3
            } else {
                HIDDEN + 3
            };
            r.linear(&format!("{p}.gconvs.{k}.w0"), HIDDEN, ci);
            r.linear(&format!("{p}.gconvs.{k}.w1"), HIDDEN, ci);
        }
        r.linear(&format!("{p}.vert_offset"), 3, HIDDEN + 3);
    }
    r.into_weights("random Deep3DLayout")
}
