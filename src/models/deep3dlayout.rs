//! Deep3DLayout (Pintore et al., SIGGRAPH Asia 2021; ../shared/design/deep3dlayout.md).
//! So far its image features: the ResNet-18 encoder and the gravity-aligned features
//! (GAF) the mesh stages sample. The icosphere, vertex pooling, graph convolutions
//! and the two refinement stages are its issue's remaining work.

use crate::error::Result;
use crate::graph::{Graph, TensorId};
use crate::kernels::Activation;
use crate::models::resnet::{self, ConvSpec};
use crate::weights::Weights;

/// Normalised RGB `[1, 3, H, W]` in [0, 1] to the four GAF maps G0..G3: per encoder
/// level of c channels, three Conv2d 3x3 stride (2,1) + bias + ELU blocks,
/// c -> c/2 -> c/4 -> c (`slicing_module.slc_lst.{i}.layer.{j}.layers.0.1.*`).
pub fn image_features(g: &mut Graph, w: &Weights, rgb: TensorId) -> Result<[TensorId; 4]> {
    let x = resnet::normalize(g, rgb)?;
    let levels = resnet::encoder(g, w, "feature_extractor.encoder", x)?;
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
            };
            y = resnet::conv(g, w, &path, y, spec)?;
        }
        // The level's module output is its last block's.
        let shape = g.shape(y).to_vec();
        maps.push(g.reshape(&format!("slicing_module.slc_lst.{i}"), y, &shape)?);
    }
    Ok([maps[0], maps[1], maps[2], maps[3]])
}
