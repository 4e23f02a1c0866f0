//! Building blocks made of kernels, each built under its PyTorch module path: the
//! block's weights are read from `{prefix}.*` and its output node is labelled
//! `{prefix}`. Nodes that are not PyTorch modules get `{prefix}:{step}` labels.

pub mod attention;
