//! Layer-by-layer comparison with the PyTorch reference dumps in tests/reference/dumps
//! (written by generate.py; CI needs no PyTorch). Each test loads a dump, builds the op
//! or block from the dump's own weights, runs it with a tap on every module the engine
//! computes, and compares each tap with the dump's tensor of the same module path.

#[path = "../support/device.rs"]
mod device;
#[path = "../support/run.rs"]
mod run;
#[path = "../support/scratch.rs"]
mod scratch;

mod checkpoints;
mod compare;
mod networks;
mod ops;
mod shipped;
