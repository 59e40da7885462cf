//! The paper's closed loop (Secs. 3–5): redundancy resolution → reference (η_d, q_d, ζ_d,
//! ζ̇_d) → sliding-mode controller → thruster allocation / torque limits → plant, with the
//! actuator energy meter. Everything here is allocation-free after construction, so one
//! [`ClosedLoop`] per environment can be stepped from a rayon batch.
//!
//! Timing (zero-order hold): at control time t_k the controller reads the plant state and
//! the reference at t_k and computes τ_k; the plant is integrated over [t_k, t_k + Δt]
//! with τ_k held (`physics_substeps` RK4 steps); then the reference is advanced to t_k+1.
//! The planner and the controller use the *nominal* model (no payload); the plant the true
//! one.

pub mod builder;
pub mod fixed;
pub mod redundancy;
pub mod smc;
pub mod trajectory;

use crate::control::redundancy::{ReferenceGenerator, ResolverConfig};
use crate::control::smc::{SlidingModeController, SmcConfig, SmcOutput};
use crate::control::trajectory::TipTrajectory;
use crate::energy::EnergyMeter;
use crate::error::check_scalar;
pub use crate::error::ControlError;
use crate::integrate::{Integrator, State, Stepper};
use crate::model::Model;
use nalgebra::DVector;

/// Timing of the closed loop.
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq)]
pub struct LoopConfig {
    /// Control period Δt (s): τ is held constant over it.
    pub control_dt: f64,
    /// Plant integration steps per control period.
    pub physics_substeps: usize,
    pub integrator: Integrator,
}

impl Default for LoopConfig {
    /// 1 ms control period (1 kHz, the rate of electric manipulator joint controllers) with
    /// one RK4 step (0.25 ms substeps change the paper runs by < 1e-13). The default SMC
    /// rates ([`crate::control::smc::SmcTuning`]) need Δt ≤ 2 ms; at 5 ms they chatter. They are
    /// that high because the unknown 10 kg object must leave less than 1 cm at the tool:
    /// see `docs/paper-reproduction.md`.
    fn default() -> Self {
        Self {
            control_dt: 1e-3,
            physics_substeps: 1,
            integrator: Integrator::Rk4,
        }
    }
}

impl LoopConfig {
    pub fn validate(&self) -> Result<(), ControlError> {
        check_scalar(
            "control_dt",
            self.control_dt,
            |x| x > 0.0,
            "a time step > 0 s",
        )?;
        if self.physics_substeps == 0 {
            return Err(ControlError::config("physics_substeps", "expected >= 1"));
        }
        Ok(())
    }
}

/// What an environment needs of its controller: the closed loop's steps and its outputs.
/// [`ClosedLoop`] is the general implementation; [`crate::control::fixed::FixedLoop`] the
/// fixed-size one for the common model sizes ([`crate::control::fixed::compile`] picks).
pub trait Controller: Send + Sync + std::fmt::Debug {
    /// Start at plant state `state` (its configuration) and time `t0`, tracking
    /// `trajectory`: `advance` and `advance_reference` must be given the same trajectory
    /// until the next reset (the fixed-size loop keeps its samples).
    fn reset(
        &mut self,
        nominal: &Model,
        state: &State,
        trajectory: &TipTrajectory,
        t0: f64,
    ) -> Result<(), ControlError>;
    /// The controller output at plant state `state` for the current reference.
    fn control(&mut self, nominal: &Model, state: &State) -> Result<(), ControlError>;
    /// Integrate the plant over one control period with the output held, then advance
    /// the reference.
    fn advance(
        &mut self,
        plant: &Model,
        nominal: &Model,
        state: &mut State,
        trajectory: &TipTrajectory,
    ) -> Result<(), ControlError>;
    /// The loop's timing: the plant steps that [`Self::advance`] takes per period.
    fn loop_config(&self) -> LoopConfig;
    /// Meter one plant step of `h` s taken elsewhere with the output held: q̇ (njoints)
    /// at its start and end. With [`Self::end_period`] after the period's
    /// `physics_substeps` steps this is [`Self::advance`] with the plant stepped outside
    /// (by lanes, [`crate::lanes`]): the same calls in the same order.
    fn meter(&mut self, plant: &Model, qdot0: &[f64], qdot1: &[f64], h: f64);
    /// The end of a control period whose plant steps are done and metered: the reference
    /// advanced by `control_dt` (the end of [`Self::advance`]).
    fn end_period(
        &mut self,
        nominal: &Model,
        trajectory: &TipTrajectory,
    ) -> Result<(), ControlError>;
    /// Advance the reference alone by `dt` s.
    fn advance_reference(
        &mut self,
        nominal: &Model,
        trajectory: &TipTrajectory,
        dt: f64,
    ) -> Result<(), ControlError>;
    /// The external null-space velocity γ_ext (ndof).
    fn set_gamma(&mut self, gamma: &[f64]);
    /// (thrusts (k, N), applied τ (ndof)) of the last control step.
    fn actuators(&self) -> (&[f64], &[f64]);
    fn actuators_mut(&mut self) -> (&mut [f64], &mut [f64]);
    /// Energy metered by [`Self::advance`] since the last reset.
    fn energy(&self) -> &EnergyMeter;
    /// (ζ_d, ζ̇_d) of the current reference (ndof each).
    fn desired_zeta(&self) -> (&[f64], &[f64]);
    fn boxed_clone(&self) -> Box<dyn Controller>;
    /// The controller as `Any`, for code that runs several of one concrete type together
    /// (the lanes' reference advance of [`crate::control::fixed`]); `None` if it has no
    /// such path.
    fn as_any_mut(&mut self) -> Option<&mut dyn std::any::Any> {
        None
    }
    /// Its whole state (reference, caches, outputs, energy) as bytes: [`Self::load`] on a
    /// controller built the same way (same model and settings) makes it continue
    /// bit-identically.
    fn save(&self) -> Result<Vec<u8>, String>;
    /// Restore a state from [`Self::save`] of a controller built the same way.
    fn load(&mut self, bytes: &[u8]) -> Result<(), String>;
}

/// `value` as bytes (postcard: serde, each f64 as its 8 bytes, so floats round-trip).
pub(crate) fn save_bytes<T: serde::Serialize>(value: &T) -> Result<Vec<u8>, String> {
    postcard::to_allocvec(value).map_err(|e| e.to_string())
}

/// Overwrite `value` with the one `bytes` encodes ([`save_bytes`]); on an error it is left
/// as it was.
pub(crate) fn load_bytes<T: serde::de::DeserializeOwned>(
    value: &mut T,
    bytes: &[u8],
) -> Result<(), String> {
    let (decoded, rest) = postcard::take_from_bytes(bytes).map_err(|e| e.to_string())?;
    if !rest.is_empty() {
        return Err(format!("{} bytes left over after the state", rest.len()));
    }
    *value = decoded;
    Ok(())
}

impl Clone for Box<dyn Controller> {
    fn clone(&self) -> Self {
        self.boxed_clone()
    }
}

impl Controller for ClosedLoop {
    fn reset(
        &mut self,
        nominal: &Model,
        state: &State,
        trajectory: &TipTrajectory,
        t0: f64,
    ) -> Result<(), ControlError> {
        ClosedLoop::reset(self, nominal, state, trajectory, t0)
    }
    fn control(&mut self, nominal: &Model, state: &State) -> Result<(), ControlError> {
        ClosedLoop::control(self, nominal, state)
    }
    fn advance(
        &mut self,
        plant: &Model,
        nominal: &Model,
        state: &mut State,
        trajectory: &TipTrajectory,
    ) -> Result<(), ControlError> {
        ClosedLoop::advance(self, plant, nominal, state, trajectory)
    }
    fn loop_config(&self) -> LoopConfig {
        self.config
    }
    fn meter(&mut self, plant: &Model, qdot0: &[f64], qdot1: &[f64], h: f64) {
        ClosedLoop::meter(self, plant, qdot0, qdot1, h)
    }
    fn end_period(
        &mut self,
        nominal: &Model,
        trajectory: &TipTrajectory,
    ) -> Result<(), ControlError> {
        ClosedLoop::end_period(self, nominal, trajectory)
    }
    fn advance_reference(
        &mut self,
        nominal: &Model,
        trajectory: &TipTrajectory,
        dt: f64,
    ) -> Result<(), ControlError> {
        self.reference.advance(nominal, trajectory, dt)
    }
    fn set_gamma(&mut self, gamma: &[f64]) {
        self.reference.gamma.copy_from_slice(gamma);
    }
    fn actuators(&self) -> (&[f64], &[f64]) {
        (self.out.thrust.as_slice(), self.out.tau_applied.as_slice())
    }
    fn actuators_mut(&mut self) -> (&mut [f64], &mut [f64]) {
        (
            self.out.thrust.as_mut_slice(),
            self.out.tau_applied.as_mut_slice(),
        )
    }
    fn energy(&self) -> &EnergyMeter {
        &self.energy
    }
    fn desired_zeta(&self) -> (&[f64], &[f64]) {
        let d = &self.reference.reference.desired;
        (d.zeta.as_slice(), d.zeta_dot.as_slice())
    }
    fn boxed_clone(&self) -> Box<dyn Controller> {
        Box::new(self.clone())
    }
    fn save(&self) -> Result<Vec<u8>, String> {
        // The plant stepper and q̇₀ are scratch, and a step on lanes leaves them as they
        // were: saved cleared, so the bytes do not depend on how the steps ran.
        let mut saved = self.clone();
        saved.stepper.clear();
        saved.qdot0.fill(0.0);
        save_bytes(&saved)
    }
    fn load(&mut self, bytes: &[u8]) -> Result<(), String> {
        load_bytes(self, bytes)
    }
}

/// One environment's controller stack: reference generator, SMC, stepper and energy meter.
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
pub struct ClosedLoop {
    pub reference: ReferenceGenerator,
    pub smc: SlidingModeController,
    /// The controller output of the last control step.
    pub out: SmcOutput,
    pub stepper: Stepper,
    pub energy: EnergyMeter,
    pub config: LoopConfig,
    /// Time of the plant state, s.
    pub t: f64,
    qdot0: DVector<f64>,
}

impl ClosedLoop {
    /// `plant` and `nominal` must share their structure (the nominal model is the plant
    /// without its payload, e.g. `plant.with_payload(0.0, 0.0)`).
    pub fn new(
        plant: &Model,
        nominal: &Model,
        resolver: ResolverConfig,
        smc: SmcConfig,
        config: LoopConfig,
    ) -> Result<Self, ControlError> {
        config.validate()?;
        if plant.ndof() != nominal.ndof() || plant.bodies.len() != nominal.bodies.len() {
            return Err(ControlError::config(
                "nominal",
                "the nominal model must have the plant's structure",
            ));
        }
        Ok(Self {
            reference: ReferenceGenerator::new(nominal, resolver)?,
            smc: SlidingModeController::new(nominal, smc)?,
            out: SmcOutput::new(nominal),
            stepper: Stepper::new(plant),
            energy: EnergyMeter::default(),
            config,
            t: 0.0,
            qdot0: DVector::zeros(nominal.njoints()),
        })
    }

    /// Start at plant state `state` and time `t0`: the reference starts at the same
    /// configuration (the paper's simulations), the energy meter at zero.
    pub fn reset(
        &mut self,
        nominal: &Model,
        state: &State,
        trajectory: &TipTrajectory,
        t0: f64,
    ) -> Result<(), ControlError> {
        self.t = t0;
        self.energy = EnergyMeter::default();
        self.reference.reset(nominal, state, trajectory, t0)
    }

    /// One control period: [`Self::control`] then [`Self::advance`].
    pub fn step(
        &mut self,
        plant: &Model,
        nominal: &Model,
        state: &mut State,
        trajectory: &TipTrajectory,
    ) -> Result<(), ControlError> {
        self.control(nominal, state)?;
        self.advance(plant, nominal, state, trajectory)
    }

    /// The controller output at plant state `state` and the current reference into
    /// `self.out` (τ of Eq. 25, thrusts, applied τ).
    pub fn control(&mut self, nominal: &Model, state: &State) -> Result<(), ControlError> {
        self.smc.compute(
            nominal,
            state,
            &self.reference.reference.desired,
            &mut self.out,
        )
    }

    /// Integrate the plant over Δt with `self.out.tau_applied` held (metering the energy),
    /// then advance the reference to t + Δt.
    pub fn advance(
        &mut self,
        plant: &Model,
        nominal: &Model,
        state: &mut State,
        trajectory: &TipTrajectory,
    ) -> Result<(), ControlError> {
        let n = self.config.physics_substeps;
        let h = self.config.control_dt / n as f64;
        let nf = plant.nfree_vehicle();
        let nj = plant.njoints();
        for _ in 0..n {
            self.qdot0.copy_from(&state.zeta.rows(nf, nj));
            self.stepper.step(
                plant,
                state,
                self.out.tau_applied.as_slice(),
                h,
                self.config.integrator,
            )?;
            meter_output(
                &mut self.energy,
                &self.out,
                plant,
                self.qdot0.as_slice(),
                &state.zeta.as_slice()[nf..],
                h,
            );
        }
        self.end_period(nominal, trajectory)
    }

    /// The actuator energy of one plant step of `h` s with the output held (q̇ at its
    /// start and end, njoints each) into the meter.
    pub fn meter(&mut self, plant: &Model, qdot0: &[f64], qdot1: &[f64], h: f64) {
        meter_output(&mut self.energy, &self.out, plant, qdot0, qdot1, h);
    }

    /// The reference advanced by one control period, and the plant time with it.
    pub fn end_period(
        &mut self,
        nominal: &Model,
        trajectory: &TipTrajectory,
    ) -> Result<(), ControlError> {
        let dt = self.config.control_dt;
        self.reference.advance(nominal, trajectory, dt)?;
        self.t += dt;
        Ok(())
    }
}

/// `energy` += the actuator energy of one plant step of `h` s with `out` held (q̇ at its
/// start and end, njoints each).
fn meter_output(
    energy: &mut EnergyMeter,
    out: &SmcOutput,
    plant: &Model,
    qdot0: &[f64],
    qdot1: &[f64],
    h: f64,
) {
    let nf = plant.nfree_vehicle();
    energy.accumulate(
        plant,
        out.thrust.as_slice(),
        &out.tau_applied.as_slice()[nf..],
        qdot0,
        qdot1,
        h,
    );
}
