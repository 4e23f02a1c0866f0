//! Engine tests on the default adapter (lavapipe in CI): every kernel against a CPU
//! reference over awkward shapes, the graph executor, and tensors larger than one
//! storage binding. One device is shared by the whole binary.

mod common;
mod conv;
mod graph;
mod gravity;
mod kernels;
mod large;
