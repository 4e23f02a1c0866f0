//! The networks, built as graphs from weights keyed by their PyTorch module paths.

pub mod deep3dlayout;
pub mod dpc;
pub mod random;
pub mod resnet;
pub mod slicenet;
