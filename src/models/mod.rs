//! The networks, built as graphs from weights keyed by their PyTorch module paths.

pub mod resnet;
pub mod slicenet;
