//! The library's error type. Every failure a user can cause (bad sizes, a device that
//! is too small, a missing tap) is one of these, never a panic.

/// Everything pano-gpu can fail with. More variants may come: match with a `_` arm.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    #[error("no GPU adapter found{0}")]
    NoAdapter(String),
    #[error("the device cannot run pano-gpu: {0}")]
    DeviceTooLimited(String),
    #[error("requesting the device failed: {0}")]
    RequestDevice(#[from] wgpu::RequestDeviceError),
    #[error("{node}: {message}")]
    Shape { node: String, message: String },
    #[error("{tensor}: {bytes} bytes exceed what this adapter can hold ({limit} bytes): {why}")]
    TooLarge {
        tensor: String,
        bytes: u64,
        limit: u64,
        why: &'static str,
    },
    #[error("input {name}: {message}")]
    Input { name: String, message: String },
    #[error("no tensor named {0} in this graph")]
    UnknownTensor(String),
    #[error("GPU error: {0}")]
    Gpu(String),
    #[error("the GPU device on {adapter} was lost ({reason}); open a new one")]
    DeviceLost { adapter: String, reason: String },
    #[error("{adapter} is out of GPU memory: {what} asked for {bytes} bytes ({} MiB)", bytes >> 20)]
    OutOfMemory {
        adapter: String,
        what: &'static str,
        bytes: u64,
    },
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("weights {source_name}: {message}")]
    Weights {
        source_name: String,
        message: String,
    },
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub(crate) fn shape(node: &str, message: impl Into<String>) -> Self {
        Error::Shape {
            node: node.to_string(),
            message: message.into(),
        }
    }
}
