//! torchvision ResNet encoders (conv1, bn1, relu, maxpool, layer1-4) as SliceNet and
//! Deep3DLayout use them: every conv with W padding circularly padded along W (their
//! keys carry the `.1` of the LR_PAD wrapper), batch norm folded, ReLU and the
//! residual add fused into the convolutions.

use crate::error::Result;
use crate::graph::{Graph, TensorId};
use crate::kernels::{Activation, PadMode};
use crate::layers::conv::{Conv, LR_PAD};
use crate::weights::{Vars, Weights};

const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const STD: [f32; 3] = [0.229, 0.224, 0.225];

/// ImageNet normalisation of RGB in [0, 1] (node `normalize`).
pub fn normalize(g: &mut Graph, rgb: TensorId) -> Result<TensorId> {
    let scale: Vec<f32> = STD.iter().map(|s| 1.0 / s).collect();
    let shift: Vec<f32> = MEAN.iter().zip(&STD).map(|(m, s)| -m / s).collect();
    g.channel_affine("normalize", rgb, &scale, &shift)
}

/// The shape of a ResNet: block kind, blocks per layer, stem width.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ResNetConfig {
    /// Bottleneck blocks (ResNet-50 and up), else BasicBlock.
    pub bottleneck: bool,
    /// Residual blocks in each of layer1-4 (ResNet-18: `[2, 2, 2, 2]`).
    pub blocks: [usize; 4],
    /// The stem's channels (torchvision: 64; the tests' tiny networks: 8).
    pub base: usize,
}

impl ResNetConfig {
    /// torchvision's ResNet-18 (Deep3DLayout's published encoder).
    pub const RESNET18: Self = Self {
        bottleneck: false,
        blocks: [2, 2, 2, 2],
        base: 64,
    };
    /// torchvision's ResNet-50 (SliceNet's published encoder).
    pub const RESNET50: Self = Self {
        bottleneck: true,
        blocks: [3, 4, 6, 3],
        base: 64,
    };

    /// The ResNet whose weights lie under `prefix` of `w`.
    pub fn of(w: &Weights, prefix: &str) -> Result<Self> {
        let mut blocks = [0; 4];
        for (layer, n) in (1..=4).zip(&mut blocks) {
            *n = (0..)
                .take_while(|b| w.contains(&format!("{prefix}.layer{layer}.{b}.bn1.weight")))
                .count();
            if *n == 0 {
                return Err(w.error(format!("no blocks in {prefix}.layer{layer}")));
            }
        }
        Ok(Self {
            bottleneck: w.contains(&format!("{prefix}.layer1.0.conv3.weight")),
            blocks,
            base: match w.shape_of(&format!("{prefix}.conv1.1.weight"))?.first() {
                Some(&base) if base > 0 => base,
                _ => return Err(w.error(format!("{prefix}.conv1.1.weight has no channels"))),
            },
        })
    }

    fn expansion(&self) -> usize {
        if self.bottleneck { 4 } else { 1 }
    }

    /// The channels of the four layer outputs.
    pub fn channels(&self) -> [usize; 4] {
        [0, 1, 2, 3].map(|i| (self.base << i) * self.expansion())
    }

    /// The torchvision name (`resnet50`), with the base width where that is not 64
    /// (`resnet50-topology-base8`, the test configurations), or the blocks where they
    /// are no torchvision ResNet's (`resnet-basic[1, 1, 1, 1]-base16`).
    pub fn name(&self) -> String {
        let depth = match (self.bottleneck, self.blocks) {
            (false, [2, 2, 2, 2]) => Some(18),
            (false, [3, 4, 6, 3]) => Some(34),
            (true, [3, 4, 6, 3]) => Some(50),
            (true, [3, 4, 23, 3]) => Some(101),
            (true, [3, 8, 36, 3]) => Some(152),
            _ => None,
        };
        match depth {
            Some(d) if self.base == 64 => format!("resnet{d}"),
            Some(d) => format!("resnet{d}-topology-base{}", self.base),
            None => {
                let block = if self.bottleneck {
                    "bottleneck"
                } else {
                    "basic"
                };
                format!("resnet-{block}{:?}-base{}", self.blocks, self.base)
            }
        }
    }

    /// The four layer outputs of the ResNet of module `vs` on `x`, Bottleneck (v1.5:
    /// stride on the 3x3) or BasicBlock.
    pub fn encoder(&self, g: &mut Graph, vs: &Vars, x: TensorId) -> Result<[TensorId; 4]> {
        let stem = Conv::new(self.base, 7, LR_PAD)
            .stride([2, 2])
            .batch_norm(vs.pp("bn1"))
            .activation(Activation::Relu)
            .build(g, &vs.pp("conv1.1"), vs.pp("relu").path(), x)?;
        let mut h = g.max_pool2d(
            vs.pp("maxpool").path(),
            stem,
            [3, 3],
            [2, 2],
            [1, 1],
            [PadMode::Zeros; 2],
        )?;
        let mut inplanes = self.base;
        let mut outputs = [h; 4];
        for (layer, blocks) in self.blocks.into_iter().enumerate() {
            let planes = self.base << layer;
            for b in 0..blocks {
                let stride = if layer > 0 && b == 0 { 2 } else { 1 };
                let block = vs.pp(format!("layer{}", layer + 1)).pp(b);
                let downsample = b == 0 && (layer > 0 || inplanes != planes * self.expansion());
                let identity = if downsample {
                    let d = block.pp("downsample");
                    Conv::new(planes * self.expansion(), 1, LR_PAD)
                        .stride([stride; 2])
                        .batch_norm(d.pp(1))
                        .build(g, &d.pp(0), d.path(), h)?
                } else {
                    h
                };
                h = if self.bottleneck {
                    bottleneck_block(g, &block, h, planes, stride, identity)?
                } else {
                    basic_block(g, &block, h, planes, stride, identity)?
                };
                inplanes = planes * self.expansion();
            }
            outputs[layer] = h;
        }
        Ok(outputs)
    }
}

/// Conv `{p}.{conv}` + folded `{p}.{bn}` + ReLU (after the residual, if any).
fn conv_bn_relu(
    g: &mut Graph,
    p: &Vars,
    (conv, bn): (&str, &str),
    (out, kernel, stride): (usize, usize, usize),
    label: &str,
    x: TensorId,
    residual: Option<TensorId>,
) -> Result<TensorId> {
    let mut c = Conv::new(out, kernel, LR_PAD)
        .stride([stride; 2])
        .batch_norm(p.pp(bn))
        .activation(Activation::Relu);
    c.residual = residual;
    c.build(g, &p.pp(conv), label, x)
}

fn bottleneck_block(
    g: &mut Graph,
    p: &Vars,
    x: TensorId,
    planes: usize,
    stride: usize,
    identity: TensorId,
) -> Result<TensorId> {
    let h = conv_bn_relu(
        g,
        p,
        ("conv1", "bn1"),
        (planes, 1, 1),
        &p.step("conv1"),
        x,
        None,
    )?;
    let h = conv_bn_relu(
        g,
        p,
        ("conv2.1", "bn2"),
        (planes, 3, stride),
        &p.step("conv2"),
        h,
        None,
    )?;
    let out = (4 * planes, 1, 1);
    conv_bn_relu(g, p, ("conv3", "bn3"), out, p.path(), h, Some(identity))
}

fn basic_block(
    g: &mut Graph,
    p: &Vars,
    x: TensorId,
    planes: usize,
    stride: usize,
    identity: TensorId,
) -> Result<TensorId> {
    let first = (planes, 3, stride);
    let h = conv_bn_relu(g, p, ("conv1.1", "bn1"), first, &p.step("conv1"), x, None)?;
    let second = (planes, 3, 1);
    conv_bn_relu(
        g,
        p,
        ("conv2.1", "bn2"),
        second,
        p.path(),
        h,
        Some(identity),
    )
}
