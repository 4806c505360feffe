//! The layouts both batched convolution paths read, the direct kernel (`kernels`) and
//! Winograd's (`winograd`): the padded input of a convolution and the blocking of its output
//! channels. They live apart from both so that neither path imports the other for them.

use super::super::Shape;

/// The geometry of a padded batched convolution input: `shape`, `halo` zero columns each
/// side of each row (rows above and below are not stored).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct LaneLayout {
    /// The logical shape.
    pub(crate) shape: Shape,
    /// Zero columns each side.
    pub(crate) halo: usize,
}

impl LaneLayout {
    /// Values per padded row: `w + 2 halo`.
    pub(crate) const fn stride(&self) -> usize {
        self.shape.w + 2 * self.halo
    }

    /// Values of the whole padded tensor, `c h (w + 2 halo)`.
    pub(crate) const fn len(&self) -> usize {
        self.shape.c * self.shape.h * self.stride()
    }
}

/// Output channels per block of the convolution (the packed weights' blocking and the
/// register tile of both paths).
pub(crate) const OB: usize = 4;
