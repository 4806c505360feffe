//! Planar state vectors.

/// A 2-vector of f64 (x, y), in whatever unit the caller states.
pub type Vec2 = nalgebra::Vector2<f64>;

/// A planar two-body state: position `r` and velocity `v` in one consistent unit system
/// (for example km and km/s, or m and m/s); functions that take one say which.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanarState {
    /// Position, length unit L.
    pub r: Vec2,
    /// Velocity, L/s.
    pub v: Vec2,
}

impl PlanarState {
    /// A state from position (L) and velocity (L/s) components.
    pub const fn new(rx: f64, ry: f64, vx: f64, vy: f64) -> Self {
        Self {
            r: Vec2::new(rx, ry),
            v: Vec2::new(vx, vy),
        }
    }

    /// True when all four components are finite.
    pub fn is_finite(&self) -> bool {
        self.r.x.is_finite() && self.r.y.is_finite() && self.v.x.is_finite() && self.v.y.is_finite()
    }

    /// The state as `[x, y, vx, vy]`.
    pub fn to_array(&self) -> [f64; 4] {
        [self.r.x, self.r.y, self.v.x, self.v.y]
    }
}
