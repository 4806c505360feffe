//! The layers of NCSNv2 resolved to their tensors: what [`super::Ncsnv2::new`] builds once from
//! a weights file and what every [`super::engine::Engine`] runs. Apart from both, so that the
//! network (which drives an engine) and the engines (which run these layers) do not import
//! each other.

use super::kernels::Taps;
use crate::weights::TensorData;

/// A resolved convolution: its weights in place and its geometry.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Conv<'a> {
    pub(crate) weight: TensorData<'a>,
    pub(crate) bias: Option<TensorData<'a>>,
    pub(crate) c_in: usize,
    pub(crate) c_out: usize,
    pub(crate) taps: Taps,
}

/// A resolved InstanceNorm++.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Norm<'a> {
    pub(crate) alpha: TensorData<'a>,
    pub(crate) gamma: TensorData<'a>,
    pub(crate) beta: TensorData<'a>,
}

/// A residual block: `IN++ -> ELU -> conv1 -> IN++ -> ELU -> conv2`, plus the shortcut.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ResBlock<'a> {
    pub(crate) norm1: Norm<'a>,
    pub(crate) conv1: Conv<'a>,
    pub(crate) norm2: Norm<'a>,
    pub(crate) conv2: Conv<'a>,
    /// `None`: identity. Else the shortcut convolution of a 'down' block.
    pub(crate) shortcut: Option<Conv<'a>>,
    /// Whether conv2 and the shortcut are followed by a 2 x 2 mean pool (`ConvMeanPool`).
    pub(crate) pool: bool,
}

/// Residual conv units: up to 3 blocks of 2 convolutions (3 x 3, no bias).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Rcu<'a> {
    pub(crate) blocks: [Option<[Conv<'a>; 2]>; 3],
}

/// A RefineNet block: an RCU per input, MSF when there are two inputs, CRP, output RCU.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Refine<'a> {
    pub(crate) adapt: [Option<Rcu<'a>>; 2],
    pub(crate) msf: Option<[Conv<'a>; 2]>,
    pub(crate) crp: [Conv<'a>; 2],
    pub(crate) output: Rcu<'a>,
}
