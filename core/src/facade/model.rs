//! A checked weight file and the network read from it.

use crate::family::Family;
use crate::nn::Ncsnv2;
use crate::weights::{Header, WeightsView};

use super::Error;

/// A weight file that passed every check of the format (`weights/FORMAT.md`: magic, version,
/// CRC-32, shapes, finite values) and the NCSNv2 network that reads its tensors in place.
/// Borrows the file's bytes (`'w`, e.g. flash); copies nothing.
#[derive(Clone, Copy, Debug)]
pub struct Model<'w> {
    view: WeightsView<'w>,
    net: Ncsnv2<'w>,
}

impl<'w> Model<'w> {
    /// Checks `bytes` (the whole file, 16-byte aligned: see [`crate::include_weights!`]) and
    /// sets up the network. Costs one pass over the file for the CRC and one over the weights.
    ///
    /// Errors: [`Error::Weights`], [`Error::Network`].
    pub fn from_bytes(bytes: &'w [u8]) -> Result<Self, Error> {
        let view = WeightsView::from_bytes(bytes)?;
        let net = Ncsnv2::new(&view)?;
        Ok(Model { view, net })
    }

    /// The file's header: architecture, `ngf`, nodes, noise schedule, scaling, training steps.
    pub fn header(&self) -> &Header {
        self.view.header()
    }

    /// The problem family the model generates for (what its image rows are).
    pub fn family(&self) -> Family {
        self.view.header().family
    }

    /// Filters of the first layer (`ngf`).
    pub fn ngf(&self) -> usize {
        self.net.ngf()
    }

    /// Nodes n of the trajectories the model generates (image columns).
    pub fn nodes(&self) -> usize {
        self.net.nodes()
    }

    /// The CRC-32 of the file (as stored in its last 4 bytes).
    pub fn crc32(&self) -> u32 {
        self.view.crc32()
    }

    /// The checked file.
    pub fn weights(&self) -> &WeightsView<'w> {
        &self.view
    }

    /// The score network, for the samplers of [`crate::edm`] and [`crate::langevin`].
    pub fn network(&self) -> &Ncsnv2<'w> {
        &self.net
    }
}
