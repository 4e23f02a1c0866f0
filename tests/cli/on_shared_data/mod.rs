//! The commands that read ../shared: the real panoramas of ../shared/assets and the
//! validation sets of ../shared/data. Each test returns early, saying why, where they
//! are missing.

mod batch;
mod complete;
mod depth;
mod layout;
mod markers;
mod simulate;
