//! Static graphs for one input size: tensors and the nodes that compute them. Shapes
//! are inferred while the graph is built (by the ops in `kernels/`, each of which adds
//! its own builder methods to [`Graph`]), so a size the graph cannot take fails there
//! with the node named; [`Executable`] then plans memory and records every dispatch of
//! a run into one submission.
//!
//! A node's label is its PyTorch module path: the same string names its output tensor,
//! its tap and its key in a reference dump.

mod buffers;
mod exec;
mod memory;
pub(crate) mod passes;

pub use buffers::MemoryReport;
pub use exec::{Executable, NodeTime, RunOptions, RunOutput};

use std::collections::HashMap;

use crate::error::{Error, Result};
use crate::tensor::HostTensor;
use passes::{Buf, Limits, Pass};

/// A tensor of a [`Graph`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct TensorId(pub(crate) usize);

#[derive(Clone, Debug)]
pub(crate) struct TensorInfo {
    pub name: String,
    pub shape: Vec<usize>,
    /// A reshape shares the storage of the tensor it was made from.
    pub alias_of: Option<TensorId>,
    /// A constant tensor lives in this constant's buffer (`Graph::constant`).
    pub constant: Option<usize>,
}

impl TensorInfo {
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }
}

/// What a node computes, as the kernels that run it see it: one per op, in the op's
/// module under `kernels/`.
/// `Send + Sync`: a compiled network moves to and is shared between threads (a
/// host's worker threads, Python's).
pub(crate) trait Op: std::fmt::Debug + Send + Sync {
    /// The node's passes on a device with `limits`; `node` names it in errors.
    fn plan(&self, limits: &Limits, node: &str, io: &NodeIo) -> Result<Vec<Pass>>;

    /// Floats of working memory (`NodeIo::scratch`) the passes planned for `limits`
    /// use; nothing is kept there from one node to the next.
    fn scratch(&self, _limits: &Limits) -> usize {
        0
    }

    /// Whether the op can write its output over its main input (each output element
    /// depends on the input's element at the same index only), when the memory plan
    /// finds nothing else reads it ([`NodeIo::in_place`]).
    fn in_place(&self) -> bool {
        false
    }
}

/// The buffers of a node: its main input (the first of its inputs), its output and its
/// private working memory.
pub(crate) struct NodeIo {
    pub input: Buf,
    pub output: Buf,
    /// Elements of the output.
    pub output_len: usize,
    pub scratch: Buf,
    /// The output lives in the main input's storage: bind it once, read and write it.
    pub in_place: bool,
}

#[derive(Debug)]
pub(crate) struct Node {
    pub label: String,
    pub op: Box<dyn Op>,
    /// Every tensor the node reads (for lifetimes); the first is its main input.
    pub inputs: Vec<TensorId>,
    pub output: TensorId,
    pub flops: u64,
}

/// A static computation graph; see the module docs.
#[derive(Default)]
pub struct Graph {
    pub(crate) tensors: Vec<TensorInfo>,
    pub(crate) nodes: Vec<Node>,
    pub(crate) constants: Vec<Vec<f32>>,
    pub(crate) inputs: Vec<TensorId>,
    pub(crate) outputs: Vec<TensorId>,
    names: HashMap<String, TensorId>,
}

impl Graph {
    /// An empty graph: no tensors, inputs or outputs yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Shape of a tensor.
    pub fn shape(&self, t: TensorId) -> &[usize] {
        &self.tensors[t.0].shape
    }

    /// Total floating-point operations of one run (multiply-adds count two).
    pub fn flops(&self) -> u64 {
        self.nodes.iter().map(|n| n.flops).sum()
    }

    /// Bytes one run moves at the least: each node reads its inputs and writes its
    /// output once, and the constants are read once (all of them: a node that holds a
    /// constant in two forms, one per tier, counts both).
    pub(crate) fn least_traffic_bytes(&self) -> u64 {
        let len = |t: &TensorId| self.tensors[t.0].len() as u64;
        let nodes: u64 = self
            .nodes
            .iter()
            .map(|n| n.inputs.iter().map(len).sum::<u64>() + len(&n.output))
            .sum();
        let constants: u64 = self.constants.iter().map(|c| c.len() as u64).sum();
        4 * (nodes + constants)
    }

    pub(crate) fn add_tensor(
        &mut self,
        name: &str,
        shape: Vec<usize>,
        alias_of: Option<TensorId>,
    ) -> Result<TensorId> {
        if self.names.contains_key(name) {
            return Err(Error::shape(name, "a tensor of this name already exists"));
        }
        if shape.contains(&0) {
            return Err(Error::shape(name, format!("empty shape {shape:?}")));
        }
        let id = TensorId(self.tensors.len());
        self.tensors.push(TensorInfo {
            name: name.to_string(),
            shape,
            alias_of,
            constant: None,
        });
        self.names.insert(name.to_string(), id);
        Ok(id)
    }

    /// Values uploaded once with the weights (a layer's weights, a lookup table).
    pub(crate) fn add_const(&mut self, values: Vec<f32>) -> Buf {
        self.constants.push(values);
        Buf::Const(self.constants.len() - 1)
    }

    /// A node computing `op` from `inputs` (the first its main input) into a new
    /// tensor `label` of `shape`.
    pub(crate) fn add_node(
        &mut self,
        label: &str,
        op: impl Op + 'static,
        inputs: Vec<TensorId>,
        shape: Vec<usize>,
        flops: u64,
    ) -> Result<TensorId> {
        let output = self.add_tensor(label, shape, None)?;
        self.nodes.push(Node {
            label: label.to_string(),
            op: Box::new(op),
            inputs,
            output,
            flops,
        });
        Ok(output)
    }

    /// The NCHW sizes of `x`, or an error naming the node `label`.
    pub(crate) fn nchw(&self, label: &str, x: TensorId) -> Result<[usize; 4]> {
        match *self.shape(x) {
            [n, c, h, w] => Ok([n, c, h, w]),
            ref s => Err(Error::shape(
                label,
                format!("expects an NCHW tensor, got shape {s:?}"),
            )),
        }
    }

    /// A named input, filled at each run.
    pub fn input(&mut self, name: &str, shape: &[usize]) -> Result<TensorId> {
        let id = self.add_tensor(name, shape.to_vec(), None)?;
        self.inputs.push(id);
        Ok(id)
    }

    /// A tensor of fixed values (uploaded once, like weights), e.g. a position encoding.
    pub fn constant(&mut self, name: &str, shape: &[usize], data: Vec<f32>) -> Result<TensorId> {
        if data.len() != shape.iter().product::<usize>() {
            return Err(Error::shape(
                name,
                format!("{} values do not fill shape {shape:?}", data.len()),
            ));
        }
        let id = self.add_tensor(name, shape.to_vec(), None)?;
        let Buf::Const(c) = self.add_const(data) else {
            unreachable!("add_const gives a constant")
        };
        self.tensors[id.0].constant = Some(c);
        Ok(id)
    }

    /// Marks a tensor as an output of every run.
    pub fn output(&mut self, t: TensorId) {
        if !self.outputs.contains(&t) {
            self.outputs.push(t);
        }
    }

    /// Looks a tensor up by name (its node's label, or the input's name).
    pub fn tensor(&self, name: &str) -> Option<TensorId> {
        self.names.get(name).copied()
    }

    /// A view with another shape of the same elements (no copy).
    pub fn reshape(&mut self, label: &str, x: TensorId, shape: &[usize]) -> Result<TensorId> {
        let n: usize = shape.iter().product();
        if n != self.tensors[x.0].len() {
            return Err(Error::shape(
                label,
                format!("cannot view {:?} as {shape:?}", self.shape(x)),
            ));
        }
        let root = self.tensors[x.0].alias_of.unwrap_or(x);
        self.add_tensor(label, shape.to_vec(), Some(root))
    }

    /// Checks that a run's input has the shape its graph input was declared with.
    pub(crate) fn check_input(&self, id: TensorId, data: &HostTensor) -> Result<()> {
        let info = &self.tensors[id.0];
        if data.shape != info.shape {
            return Err(Error::Input {
                name: info.name.clone(),
                message: format!(
                    "has shape {:?}, the graph was built for {:?}",
                    data.shape, info.shape
                ),
            });
        }
        Ok(())
    }
}
