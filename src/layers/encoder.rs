//! The image encoders SliceNet and Deep3DLayout take under `feature_extractor.encoder`:
//! a torchvision ResNet (the published networks) or EfficientNet-Lite (ImageNet
//! weights for fine-tuning), told apart by their weights' names.

use crate::error::Result;
use crate::graph::{Graph, TensorId};
use crate::layers::efficientnet::EfficientNetLiteConfig;
use crate::layers::resnet::{self, ResNetConfig};
use crate::weights::{Vars, Weights};

/// An encoder giving four feature maps at strides 4, 8, 16 and 32.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Encoder {
    /// torchvision's ResNet layout.
    ResNet(ResNetConfig),
    /// EfficientNet-Lite with TensorFlow's padding and normalisation.
    EfficientNetLite(EfficientNetLiteConfig),
}

impl Encoder {
    /// The encoder whose weights lie under `prefix` of `w`.
    pub fn of(w: &Weights, prefix: &str) -> Result<Self> {
        if EfficientNetLiteConfig::is_in(w, prefix) {
            EfficientNetLiteConfig::of(w, prefix).map(Self::EfficientNetLite)
        } else {
            ResNetConfig::of(w, prefix).map(Self::ResNet)
        }
    }

    /// The checkpoints' `backbone` name (`resnet50`, `efficientnet_lite0`, ...).
    pub fn name(&self) -> String {
        match self {
            Self::ResNet(r) => r.name(),
            Self::EfficientNetLite(e) => e.name(),
        }
    }

    /// The channels of the four outputs.
    pub fn channels(&self) -> [usize; 4] {
        match self {
            Self::ResNet(r) => r.channels(),
            Self::EfficientNetLite(e) => e.channels(),
        }
    }

    /// RGB in [0, 1] normalised as this encoder was trained (node `normalize`).
    pub fn normalize(&self, g: &mut Graph, rgb: TensorId) -> Result<TensorId> {
        match self {
            Self::ResNet(_) => resnet::normalize(g, rgb),
            Self::EfficientNetLite(_) => EfficientNetLiteConfig::normalize(g, rgb),
        }
    }

    /// The four outputs of the encoder of module `vs` on normalised `x`.
    pub fn features(&self, g: &mut Graph, vs: &Vars, x: TensorId) -> Result<[TensorId; 4]> {
        match self {
            Self::ResNet(r) => r.encoder(g, vs, x),
            Self::EfficientNetLite(e) => e.encoder(g, vs, x),
        }
    }
}
