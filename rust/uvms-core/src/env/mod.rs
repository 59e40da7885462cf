//! The reinforcement-learning task of `UVMS-v0` (the paper's task, randomised): from a
//! random feasible start (vehicle level at rest at the origin, joints inside their limits)
//! the tool tip follows a straight line with a cubic time profile to a random goal, then
//! holds it, carrying a payload of random mass that is not observed.
//!
//! Everything here is per environment and allocation-free; [`crate::batch`] runs it for N
//! environments in parallel.

pub mod controller;
pub mod step;

mod observation;
mod reward;
mod task;
pub use observation::*;
pub use reward::*;
pub use task::*;
