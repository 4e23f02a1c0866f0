//! The networks, built as graphs from weights keyed by their PyTorch module paths.

pub mod deep3dlayout;
pub mod dpc;
pub mod random;
pub mod resnet;
pub mod slicenet;

/// The three networks, by the name the CLI, the benchmarks and the `model` entry of a
/// converted checkpoint's metadata give them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Model {
    SliceNet,
    Dpc,
    Layout,
}

impl Model {
    pub const ALL: [Model; 3] = [Model::SliceNet, Model::Dpc, Model::Layout];

    /// `slicenet`, `dpc` or `layout`.
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.key() == name)
    }

    pub fn key(self) -> &'static str {
        match self {
            Model::SliceNet => "slicenet",
            Model::Dpc => "dpc",
            Model::Layout => "layout",
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Model::SliceNet => "SliceNet",
            Model::Dpc => "DPC",
            Model::Layout => "Deep3DLayout",
        }
    }
}
