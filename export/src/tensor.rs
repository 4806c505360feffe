//! One network variable on its way out of the host.

/// A variable of the network: its PyTorch `state_dict` name, its shape and its values
/// (row-major, f32, the training precision).
#[derive(Clone, Debug, PartialEq)]
pub struct NamedTensor {
    /// The `state_dict` name, for example `res1.0.conv1.weight`.
    pub name: String,
    /// Dimensions, outermost first (`[out, in, k, k]` for a convolution weight).
    pub shape: Vec<usize>,
    /// `shape.iter().product()` values, row-major.
    pub data: Vec<f32>,
}

impl NamedTensor {
    /// The number of values the shape calls for.
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }
}
