//! Host-side tensors: what goes into a run and what comes back.

/// A dense row-major f32 tensor in host memory.
#[derive(Clone, Debug, PartialEq)]
pub struct HostTensor {
    /// The size of each dimension, outermost first (images are `[1, C, H, W]`).
    pub shape: Vec<usize>,
    /// The values in row-major order (last dimension fastest), as many as the
    /// product of `shape`.
    pub data: Vec<f32>,
}

impl HostTensor {
    /// A tensor of `shape` holding `data`.
    ///
    /// Panics if `data` does not hold exactly the elements of `shape`: a programming
    /// error, not an input error (use [`HostTensor::try_new`] for data from outside).
    pub fn new(shape: &[usize], data: Vec<f32>) -> Self {
        Self::try_new(shape, data).expect("data length matches shape")
    }

    /// A tensor of `shape` holding `data`, or a message saying how many values the
    /// shape needs where `data` holds another number.
    pub fn try_new(shape: &[usize], data: Vec<f32>) -> Result<Self, String> {
        let n: usize = shape.iter().product();
        if n != data.len() {
            return Err(format!(
                "shape {shape:?} needs {n} values, got {}",
                data.len()
            ));
        }
        Ok(Self {
            shape: shape.to_vec(),
            data,
        })
    }

    /// A tensor of `shape` filled with zeros.
    pub fn zeros(shape: &[usize]) -> Self {
        Self::new(shape, vec![0.0; shape.iter().product()])
    }

    /// The same values under another shape of as many elements (panics otherwise).
    pub fn reshaped(self, shape: &[usize]) -> Self {
        Self::new(shape, self.data)
    }

    /// The number of elements.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Whether it holds no elements (a dimension of size 0).
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
}

/// Each value rounded to the nearest half (f16), as files stored in f16 hold weights.
pub(crate) fn round_to_halves(values: &mut [f32]) {
    for v in values {
        *v = half::f16::from_f32(*v).to_f32();
    }
}

/// Deterministic pseudo-random values in [-1, 1) (no RNG dependency needed here): seeded
/// weights and inputs for benchmarks and tests.
pub fn seeded_values(seed: u64, n: usize) -> Vec<f32> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}
