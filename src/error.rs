//! The library's error type. Every failure a user can cause (bad sizes, a device that
//! is too small, a missing tap) is one of these, never a panic.

/// Everything pano-gpu can fail with. More variants may come: match with a `_` arm.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// No adapter matches the request: none at all (no driver), none whose name
    /// contains [`GpuOptions::adapter`](crate::GpuOptions::adapter), no `n`th discrete
    /// GPU, or a GPU id that is not a number. The text says which, and lists the
    /// adapters found.
    #[error("no GPU adapter found{0}")]
    NoAdapter(String),
    /// The device's limits are below the minimum pano-gpu's kernels need; the text
    /// names the first such limit, its value and the minimum.
    #[error("the device cannot run pano-gpu: {0}")]
    DeviceTooLimited(String),
    /// wgpu refused to open a device on the chosen adapter.
    #[error("requesting the device failed: {0}")]
    RequestDevice(#[from] wgpu::RequestDeviceError),
    /// A graph node or layer got shapes or parameters it cannot work with (while a
    /// graph is built or compiled), or its work exceeds one dispatch.
    #[error("{node}: {message}")]
    Shape {
        /// The node or tensor, by name.
        node: String,
        /// What is wrong with it.
        message: String,
    },
    /// A tensor, or the part of it one kernel must bind at once, is larger than the
    /// adapter's buffer or binding limit.
    #[error("{tensor}: {bytes} bytes exceed what this adapter can hold ({limit} bytes): {why}")]
    TooLarge {
        /// The tensor or node, by name.
        tensor: String,
        /// The bytes it needs.
        bytes: u64,
        /// The adapter's limit, in bytes (`max_buffer_size` or the binding size).
        limit: u64,
        /// Which limit, and why it is hit.
        why: &'static str,
    },
    /// Data given to the library is unusable: a run's input missing or of the wrong
    /// shape, an image or depth file that cannot be read or decoded (`name` is then
    /// its path), a mesh that is not closed, sizes that do not match.
    #[error("input {name}: {message}")]
    Input {
        /// The input, file or argument, by name.
        name: String,
        /// What is wrong with it.
        message: String,
    },
    /// A run named an input, output or tap that the graph does not have (or that is
    /// not an input, where an input was given).
    #[error("no tensor named {0} in this graph")]
    UnknownTensor(String),
    /// The GPU reported an error other than running out of memory (a validation
    /// error, a failed read-back), or a tier was asked for that the device cannot
    /// run or that `PANO_GPU_TIER` does not name.
    #[error("GPU error: {0}")]
    Gpu(String),
    /// The device was lost (driver reset, device removed). The [`Gpu`](crate::Gpu) is
    /// unusable from now on: open a new one.
    #[error("the GPU device on {adapter} was lost ({reason}); open a new one")]
    DeviceLost {
        /// The adapter and backend.
        adapter: String,
        /// What wgpu gave as the reason.
        reason: String,
    },
    /// The device ran out of memory while allocating for a graph or a run.
    #[error("{adapter} is out of GPU memory: {what} asked for {bytes} bytes ({} MiB)", bytes >> 20)]
    OutOfMemory {
        /// The adapter and backend.
        adapter: String,
        /// What was being allocated.
        what: &'static str,
        /// The bytes asked for.
        bytes: u64,
    },
    /// A file could not be read (weights, checkpoints) or written (outputs).
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A weights file or checkpoint is malformed, is another model's, lacks a tensor
    /// the model needs, holds one in another shape, or holds one no layer takes.
    #[error("weights {source_name}: {message}")]
    Weights {
        /// The file or source the weights came from.
        source_name: String,
        /// What is wrong, naming the tensor where one is.
        message: String,
    },
}

/// `std::result::Result` with pano-gpu's [`Error`] as the default error type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub(crate) fn shape(node: &str, message: impl Into<String>) -> Self {
        Error::Shape {
            node: node.to_string(),
            message: message.into(),
        }
    }
}
