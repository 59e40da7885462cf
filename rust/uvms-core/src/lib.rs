//! uvms-core: a physically faithful, fast simulator of an underwater vehicle-manipulator
//! system (UVMS), after "Trajectory Generation and Sliding-Mode Controller Design of an
//! Underwater Vehicle-Manipulator System with Redundancy".
//!
//! Conventions: SI units and radians; earth frame NED (z down); body frame at the
//! vehicle's centre of buoyancy (x forward, y starboard, z down); twists and wrenches
//! linear-first; generalised velocity ζ = [ν_free, q̇] with ν in the body frame.

pub mod batch;
pub mod control;
pub mod dynamics;
pub mod energy;
pub mod env;
pub mod error;
pub mod integrate;
pub mod lanes;
pub mod linalg;
pub mod model;
pub mod paper;
pub mod spatial;
pub mod state;
pub mod trig;

// The public API at the root, one line per family; everything else is reached through its
// module (and internals are `pub(crate)`).
pub use batch::Batch;
pub use control::builder::{ControllerSettings, Method};
pub use control::trajectory::{TimeScaling, TipTrajectory};
pub use control::{ClosedLoop, Controller};
pub use dynamics::data::Data;
pub use env::{ActionMode, Autoreset, TaskConfig};
pub use error::{ArgumentError, ControlError, DynamicsError, ModelError, TaskError};
pub use integrate::{Integrator, State, Stepper};
pub use model::spec::ModelSpec;
pub use model::{Model, Variation};
pub use paper::PaperSetup;
pub use spatial::Pose;
