//! The three things flight code does, in a few typed values: load weights ([`Model`]),
//! generate a guess ([`Sampler`]), check it ([`Trajectory::drn`], [`Trajectory::misses`]) and
//! refine it into a converged transfer ([`Refiner`]).
//!
//! Every buffer is the caller's and has one place: the sampler and the refiner each take their
//! scratch once, at construction, sized by a `const fn` ([`Sampler::scratch_len`],
//! [`Refiner::workspace_len`]) and checked there; trajectories are [`Trajectory<N>`] values of
//! `N` nodes, so a sampler's output cannot go where a scratch belongs, and a model of another
//! node count is refused when the sampler is made. Errors are one type, [`Error`].
//!
//! The modules below the facade ([`crate::edm`], [`crate::langevin`], [`crate::corrector`],
//! [`crate::metrics`], ...) stay available for work the facade does not cover (batches, other
//! noise paths, other dynamics).

mod error;
mod model;
mod refiner;
mod sampler;
mod trajectory;

pub use error::Error;
pub use model::Model;
pub use refiner::Refiner;
pub use sampler::{Method, Sampler};
pub use trajectory::{Misses, Trajectory};

#[cfg(test)]
mod tests;
