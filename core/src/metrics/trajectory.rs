//! A validated, zero-copy view of one trajectory's nodes.

use super::MetricError;
use crate::state::{PlanarState, Vec2};

/// Number of rows per node: t (s), x, y (km), vx, vy (km/s).
pub const ROWS: usize = 5;

/// One node: time (s) and planar state (km, km/s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Node {
    /// Time since departure, s.
    pub t_s: f64,
    /// Heliocentric planar state, km and km/s.
    pub state: PlanarState,
}

/// `n` nodes stored row-major as `[5, n]`: `data[row * n + k]` with rows t (s), x, y (km),
/// vx, vy (km/s). Built once by [`TrajectoryView::new`], which checks the shape and that
/// every value is finite, so the accessors cannot fail.
#[derive(Clone, Copy, Debug)]
pub struct TrajectoryView<'a> {
    data: &'a [f64],
    nodes: usize,
}

impl<'a> TrajectoryView<'a> {
    /// Validates `data` as `[5, nodes]` finite values with `nodes >= 2`.
    pub fn new(data: &'a [f64], nodes: usize) -> Result<Self, MetricError> {
        if nodes < 2 || data.len() != ROWS * nodes {
            return Err(MetricError::BadShape);
        }
        if !data.iter().all(|v| v.is_finite()) {
            return Err(MetricError::NonFinite);
        }
        Ok(TrajectoryView { data, nodes })
    }

    /// Node count `n`.
    pub fn len(&self) -> usize {
        self.nodes
    }

    /// Always false: a view has at least two nodes.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Node `k` (0-based); `k` is clamped to the last node.
    pub fn node(&self, k: usize) -> Node {
        let k = k.min(self.nodes - 1);
        let n = self.nodes;
        // `new` checked `len == 5 n`, so every read is in bounds; `get` keeps the bounds
        // checks (panic sites in the firmware) out of this hot accessor.
        let at = |row: usize| self.data.get(row * n + k).copied().unwrap_or(f64::NAN);
        Node {
            t_s: at(0),
            state: PlanarState {
                r: Vec2::new(at(1), at(2)),
                v: Vec2::new(at(3), at(4)),
            },
        }
    }

    /// The first node.
    pub fn first(&self) -> Node {
        self.node(0)
    }

    /// The last node.
    pub fn last(&self) -> Node {
        self.node(self.nodes - 1)
    }

    /// Time of flight, s: last node's time minus the first's (equal to the paper's "t of
    /// the last node" whenever the first time is 0, as in the dataset).
    pub fn tof_s(&self) -> f64 {
        self.last().t_s - self.first().t_s
    }
}
