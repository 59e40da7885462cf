//! The task's settings (`TaskConfig`, every make-kwarg with its default), the action modes,
//! and one episode's random draws.

use crate::control::builder::Method;
use crate::error::TaskError;
use crate::model::{Model, Variation};
use nalgebra::Vector3;
use rand::RngExt;
use rand_pcg::Pcg64Mcg;

/// How actions in [−1, 1] become generalised forces.
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ActionMode {
    /// Thruster commands then joint torques, each scaled to its limit.
    Torque,
    /// Added (same scaling times `residual_scale`) to the paper's SMC + redundancy output.
    Residual,
    /// The null-space velocity γ of the redundancy resolution (ndof, scaled by
    /// `nullspace_scale`), tracked by the SMC.
    Nullspace,
}

impl std::str::FromStr for ActionMode {
    type Err = crate::error::UnknownName;
    fn from_str(s: &str) -> Result<Self, crate::error::UnknownName> {
        match s {
            "torque" => Ok(Self::Torque),
            "residual" => Ok(Self::Residual),
            "nullspace" => Ok(Self::Nullspace),
            _ => Err(crate::error::UnknownName::new(
                "action_mode",
                s,
                "\"torque\", \"residual\" or \"nullspace\"",
            )),
        }
    }
}

/// Every setting of the task, with the defaults of `UVMS-v0` (each a make-kwarg).
#[derive(Clone, Debug, PartialEq)]
pub struct TaskConfig {
    /// Control period, s (20 ms, as Reacher-v5).
    pub control_dt: f64,
    /// RK4 physics steps per control step.
    pub substeps: usize,
    /// Episode length, s (truncation).
    pub episode_seconds: f64,
    /// Tip-goal offsets from the start tip pose, earth frame: x, y (6-DOF only), z (m) and
    /// the tip pitch change (rad). The paper's task is Δx = 3, Δz = 2, +20°.
    pub dx_range: [f64; 2],
    pub dy_range: [f64; 2],
    pub dz_range: [f64; 2],
    pub dpitch_range: [f64; 2],
    /// Duration of the straight-line motion, s (the paper: 6 s); then the goal is held.
    pub duration_range: [f64; 2],
    /// Start joint angles drawn uniformly from the middle `start_joint_fraction` of each
    /// joint's range.
    pub start_joint_fraction: f64,
    /// Payload mass range, kg (the paper's unknown object: 10 kg), and its density, kg/m³.
    pub payload_range: [f64; 2],
    pub payload_density: f64,
    /// Domain randomisation of hydrodynamics: vehicle damping ×, log-uniform in
    /// [1/√8, √8] (published sets for one vehicle differ by up to 8x); added mass ×
    /// U[0.8, 1.2]; link C_d × U[0.7, 1.4].
    pub randomize_hydrodynamics: bool,
    /// Largest current speed, m/s: uniform direction in the plane of the free translations
    /// (earth x-z for the planar model, x-y for 6-DOF), uniform magnitude.
    pub max_current: f64,
    /// Standard deviation of Gaussian noise on the measured part of the observation
    /// (pose, velocities, joints), SI units.
    pub obs_noise: f64,
    pub action_mode: ActionMode,
    /// Residual actions are scaled by this fraction of the actuator limits.
    pub residual_scale: f64,
    /// Null-space actions are scaled to this γ magnitude (per component, SI).
    pub nullspace_scale: f64,
    /// Reward weights (relative: the reward is their weighted mean, see `reward_terms`) of
    /// tracking, actuator energy, attitude (J_p3), joint-limit proximity and restoring
    /// moment (J_p1).
    pub w_track: f64,
    pub w_energy: f64,
    pub w_att: f64,
    pub w_jl: f64,
    pub w_rm: f64,
    /// σ_t, m: the tracking term's scale (the paper's controller tracks to about 1 mm).
    pub track_scale: f64,
    /// P_ref, W: the energy term's scale, the actuator power typical of the paper's
    /// controller on this task (`None`: [`default_power_scale`](crate::env::reward::default_power_scale) of the model).
    pub power_scale: Option<f64>,
    /// σ_a, rad: the attitude term's scale (10°).
    pub attitude_scale: f64,
    /// β ∈ [0, 1): the joint-limit term is zero while every normalised joint position
    /// |q_J| ≤ β and rises to 1 at a limit.
    pub jl_buffer: f64,
    /// s_rm, m²: the restoring-moment term's scale (½ (5 cm)²).
    pub rm_scale: f64,
    /// Subtracted from the reward of a step that terminates the episode (default 0: a
    /// termination then costs only the rewards it forfeits).
    pub termination_cost: f64,
    /// Success: the episode runs to its time limit and ends with the tip within this
    /// distance (m) and rotation (rad) of the goal.
    pub success_position: f64,
    pub success_orientation: f64,
    /// Length that turns orientation error (rad) into tracking error (m).
    pub orientation_scale: f64,
    /// Termination: tip position error beyond this, m.
    pub max_tip_error: f64,
    /// Termination: any |ζ| component beyond this, SI.
    pub max_speed: f64,
    /// Period of the paper's controller (SMC + redundancy resolution) inside one control
    /// step in the `residual` and `nullspace` modes, s: it needs ≤ 2 ms (see
    /// `docs/paper-reproduction.md`), so it runs as an inner loop.
    pub controller_dt: f64,
    /// RK4 physics steps per controller period in those modes.
    pub controller_substeps: usize,
    /// Keep the controller's reference in `torque` mode too, so that the SMC policy can
    /// act (its action is then held for a whole control step).
    pub controller: bool,
    /// The controller's trajectory generator: the paper's proposed index (default), its
    /// horizontal-J_p1 variant, Han's index or inverse kinematics only.
    pub controller_index: Method,
    /// The controller's joint-limit buffer (β, w) added to its index
    /// ([`crate::control::redundancy::LimitBuffer`]; w = 0 turns it off, leaving the paper's index):
    /// the episode ends at a joint limit, and the paper's quadratic J_p2 alone lets about
    /// 6 % of the default episodes reach one.
    pub limit_buffer_start: f64,
    pub limit_buffer_weight: f64,
    /// The controller's thrust allocation within the thrusters' limits: bounded least
    /// squares (default) or the one-factor scaling ([`crate::model::allocation`]).
    pub thrust_allocation: crate::model::allocation::Allocation,
}

impl Default for TaskConfig {
    fn default() -> Self {
        let deg = std::f64::consts::PI / 180.0;
        Self {
            control_dt: 0.02,
            substeps: 2,
            episode_seconds: 10.0,
            dx_range: [-3.0, 3.0],
            dy_range: [-1.0, 1.0],
            dz_range: [-2.0, 2.0],
            dpitch_range: [-20.0 * deg, 20.0 * deg],
            duration_range: [4.0, 8.0],
            start_joint_fraction: 0.8,
            payload_range: [0.0, 10.0],
            payload_density: 5000.0,
            randomize_hydrodynamics: false,
            max_current: 0.0,
            obs_noise: 0.0,
            action_mode: ActionMode::Torque,
            residual_scale: 0.2,
            nullspace_scale: 2.0,
            w_track: 1.0,
            w_energy: 0.25,
            w_att: 0.25,
            w_jl: 0.25,
            w_rm: 0.0,
            track_scale: 1e-3,
            power_scale: None,
            attitude_scale: 10.0 * deg,
            jl_buffer: 0.8,
            rm_scale: 1.25e-3,
            termination_cost: 0.0,
            success_position: 0.01,
            success_orientation: 2.0 * deg,
            orientation_scale: 0.3,
            max_tip_error: 2.0,
            max_speed: 20.0,
            controller_dt: 0.002,
            controller_substeps: 1,
            controller: false,
            controller_index: Method::Proposed,
            limit_buffer_start: 0.8,
            limit_buffer_weight: 0.05,
            thrust_allocation: crate::model::allocation::Allocation::Bounded,
        }
    }
}

impl TaskConfig {
    /// The task's defaults for `model`: [`TaskConfig::default`] (the paper's task, sized for
    /// its 80 kg vehicle, 1.1 m arm and 10 kg object) unless the model is a shipped preset
    /// with a task of its own scale, as below. Every keyword setting still overrides them.
    ///
    /// `bluerov2-heavy-alpha5` (assumed, sized to the platform; `docs/env.md`):
    /// * goals ±1 m (x), ±0.5 m (y, z), ±10° of tool pitch, in 4–8 s: a cubic 1 m move in 4 s
    ///   peaks at 0.38 m/s, where the identified surge drag (von Benzon et al. 2022) is
    ///   25 N of the four horizontal T200s' 145 N (at 1.5 m/s, the quadratic drag alone
    ///   would exceed it);
    /// * an object of 0–1 kg: 2.9 N·m on the Alpha 5's 9 N·m joints at its 0.3 m reach,
    ///   and about 4 N·m of pitch moment on the vehicle of the ~20 N·m its vertical
    ///   thrusters give;
    /// * episodes of 10 s, the rest as the paper's task.
    pub fn for_model(model: &Model) -> Self {
        let mut c = Self::default();
        if model.spec().name == "bluerov2-heavy-alpha5" {
            let deg = std::f64::consts::PI / 180.0;
            c.dx_range = [-1.0, 1.0];
            c.dy_range = [-0.5, 0.5];
            c.dz_range = [-0.5, 0.5];
            c.dpitch_range = [-10.0 * deg, 10.0 * deg];
            c.payload_range = [0.0, 1.0];
        }
        c
    }
}

/// A bound as people write it: 0.001, 1000, 1e-6, 1e12.
fn num(x: f64) -> String {
    if x == 0.0 || (1e-3..1e6).contains(&x.abs()) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// Largest `substeps`, `controller_substeps` and controller periods per control step.
pub const MAX_SUBSTEPS: usize = 10_000;
/// Largest number of control steps in an episode (`episode_seconds / control_dt`).
pub const MAX_EPISODE_STEPS: u64 = 100_000_000;
/// Largest |tip-goal offset| of `dx_range`, `dy_range`, `dz_range`, m.
pub const MAX_OFFSET: f64 = 1e3;

impl TaskConfig {
    /// Check every setting against its validated range (the table in `docs/env.md`,
    /// "Validated ranges"); the message names the field and the accepted range.
    ///
    /// The bounds are physical, not numerical: wide enough for any real task, tight enough
    /// that every derived number (step counts, trajectories, the payload's inertia, the
    /// float32 observation) stays finite.
    pub fn validate(&self) -> Result<(), TaskError> {
        // (name, value, low, high, low included): a finite number in [low or (low, high].
        let within = |name: &str, x: f64, lo: f64, hi: f64, lo_incl: bool| {
            let ok = x.is_finite() && x <= hi && if lo_incl { x >= lo } else { x > lo };
            if ok {
                Ok(())
            } else {
                let open = if lo_incl { '[' } else { '(' };
                Err(TaskError::invalid(
                    name,
                    format!(
                        "expected a finite number in {open}{}, {}], got {x:?}",
                        num(lo),
                        num(hi)
                    ),
                ))
            }
        };
        let range = |name: &str, r: [f64; 2], lo: f64, hi: f64| {
            if r.iter().all(|x| x.is_finite() && (lo..=hi).contains(x)) && r[0] <= r[1] {
                Ok(())
            } else {
                Err(TaskError::invalid(
                    name,
                    format!(
                        "expected [low, high] with {} <= low <= high <= {}, got {r:?}",
                        num(lo),
                        num(hi)
                    ),
                ))
            }
        };
        let count = |name: &str, n: usize, hi: usize| {
            if (1..=hi).contains(&n) {
                Ok(())
            } else {
                Err(TaskError::invalid(
                    name,
                    format!("expected an integer in [1, {hi}], got {n}"),
                ))
            }
        };
        let fraction = |name: &str, x: f64| {
            if (0.0..1.0).contains(&x) {
                Ok(())
            } else {
                Err(TaskError::invalid(
                    name,
                    format!("expected a number in [0, 1), got {x}"),
                ))
            }
        };
        use std::f64::consts::PI;
        within("control_dt", self.control_dt, 1e-6, 1.0, true)?;
        count("substeps", self.substeps, MAX_SUBSTEPS)?;
        within("episode_seconds", self.episode_seconds, 0.0, 1e6, false)?;
        if self.max_steps() > MAX_EPISODE_STEPS {
            return Err(TaskError::invalid(
                "episode_seconds",
                format!(
                    "expected at most {MAX_EPISODE_STEPS} control steps per episode \
                     (episode_seconds / control_dt), got {}",
                    self.max_steps()
                ),
            ));
        }
        range("dx_range", self.dx_range, -MAX_OFFSET, MAX_OFFSET)?;
        range("dy_range", self.dy_range, -MAX_OFFSET, MAX_OFFSET)?;
        range("dz_range", self.dz_range, -MAX_OFFSET, MAX_OFFSET)?;
        range("dpitch_range", self.dpitch_range, -PI, PI)?;
        range("duration_range", self.duration_range, 0.0, 1e6)?;
        within("duration_range[0]", self.duration_range[0], 0.0, 1e6, false)?;
        fraction("start_joint_fraction", self.start_joint_fraction)?;
        range("payload_range", self.payload_range, 0.0, 1e4)?;
        within("payload_density", self.payload_density, 1.0, 1e5, true)?;
        within("max_current", self.max_current, 0.0, 100.0, true)?;
        within("obs_noise", self.obs_noise, 0.0, 1e3, true)?;
        within("residual_scale", self.residual_scale, 0.0, 1e3, true)?;
        within("nullspace_scale", self.nullspace_scale, 0.0, 1e3, true)?;
        for (n, w) in [
            ("w_track", self.w_track),
            ("w_energy", self.w_energy),
            ("w_att", self.w_att),
            ("w_jl", self.w_jl),
            ("w_rm", self.w_rm),
        ] {
            within(n, w, 0.0, 1e6, true)?;
        }
        within("orientation_scale", self.orientation_scale, 0.0, 1e3, true)?;
        if self.weight_sum() <= 0.0 {
            return Err(TaskError::invalid(
                "w_track, w_energy, w_att, w_jl, w_rm",
                "expected at least one weight > 0",
            ));
        }
        within("track_scale", self.track_scale, 0.0, 1e3, false)?;
        if let Some(p) = self.power_scale {
            within("power_scale", p, 0.0, 1e12, false)?;
        }
        within("attitude_scale", self.attitude_scale, 0.0, 1e3, false)?;
        fraction("jl_buffer", self.jl_buffer)?;
        within("rm_scale", self.rm_scale, 0.0, 1e6, false)?;
        within("termination_cost", self.termination_cost, 0.0, 1e6, true)?;
        within("success_position", self.success_position, 0.0, 1e4, false)?;
        within(
            "success_orientation",
            self.success_orientation,
            0.0,
            PI,
            false,
        )?;
        within("max_tip_error", self.max_tip_error, 0.0, 1e4, false)?;
        within("max_speed", self.max_speed, 0.0, 1e4, false)?;
        count(
            "controller_substeps",
            self.controller_substeps,
            MAX_SUBSTEPS,
        )?;
        fraction("limit_buffer_start", self.limit_buffer_start)?;
        within(
            "limit_buffer_weight",
            self.limit_buffer_weight,
            0.0,
            1e6,
            true,
        )?;
        // The controller's period matters only where it runs as an inner loop; in torque
        // mode (also with `controller`, the SMC held for a step) it runs at control_dt.
        within("controller_dt", self.controller_dt, 0.0, 1.0, false)?;
        if self.action_mode != ActionMode::Torque {
            if !(self.controller_dt > 0.0 && self.controller_dt <= self.control_dt) {
                return Err(TaskError::invalid(
                    "controller_dt",
                    format!(
                        "expected a number in (0, control_dt = {}], got {:?}",
                        self.control_dt, self.controller_dt
                    ),
                ));
            }
            let inner = self.control_dt / self.controller_dt;
            if (inner - inner.round()).abs() > 1e-9 * inner {
                return Err(TaskError::invalid(
                    "controller_dt",
                    format!(
                        "expected control_dt / controller_dt to be a whole number, got {inner}"
                    ),
                ));
            }
            if inner.round() as usize > MAX_SUBSTEPS {
                return Err(TaskError::invalid(
                    "controller_dt",
                    format!(
                        "expected at most {MAX_SUBSTEPS} controller periods per control step, \
                         got {inner}"
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Controller periods per control step.
    pub fn inner_steps(&self) -> usize {
        (self.control_dt / self.controller_dt).round().max(1.0) as usize
    }

    /// Whether the environments carry the paper's controller.
    pub fn uses_controller(&self) -> bool {
        self.controller || self.action_mode != ActionMode::Torque
    }

    /// Action dimension for `model`: thrusters + joints, or ndof for `nullspace`.
    pub fn action_dim(&self, model: &Model) -> usize {
        match self.action_mode {
            ActionMode::Nullspace => model.ndof(),
            _ => model.thrusters.len() + model.njoints(),
        }
    }

    /// Σ of the reward weights.
    pub fn weight_sum(&self) -> f64 {
        self.w_track + self.w_energy + self.w_att + self.w_jl + self.w_rm
    }

    /// Control steps per episode.
    pub fn max_steps(&self) -> u64 {
        (self.episode_seconds / self.control_dt).round().max(1.0) as u64
    }
}

/// Uniform draw in [r0, r1] (exactly r0 when the range is a point).
pub fn uniform(rng: &mut Pcg64Mcg, r: [f64; 2]) -> f64 {
    r[0] + (r[1] - r[0]) * rng.random::<f64>()
}

/// Standard normal draw (Box–Muller on two uniforms; deterministic per stream).
pub fn normal(rng: &mut Pcg64Mcg) -> f64 {
    let u1 = 1.0 - rng.random::<f64>();
    let u2 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// One episode's random draws: start joints, goal line offsets, the model variation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct EpisodeDraw {
    pub variation: Variation,
    pub dp: Vector3<f64>,
    pub dpitch: f64,
    pub duration: f64,
}

/// Draw an episode for `model` into `q0` (joint angles) and the returned draw, in a fixed
/// order so that an environment's episodes depend only on its own stream.
pub(crate) fn draw_episode(
    cfg: &TaskConfig,
    model: &Model,
    rng: &mut Pcg64Mcg,
    q0: &mut [f64],
) -> EpisodeDraw {
    for (q, j) in q0.iter_mut().zip(model.joints.iter()) {
        let mid = 0.5 * (j.lower + j.upper);
        let half = 0.5 * (j.upper - j.lower) * cfg.start_joint_fraction;
        *q = uniform(rng, [mid - half, mid + half]);
    }
    let six = model.free_vehicle.contains(&1);
    let dx = uniform(rng, cfg.dx_range);
    let dy = if six { uniform(rng, cfg.dy_range) } else { 0.0 };
    let dz = uniform(rng, cfg.dz_range);
    let dpitch = uniform(rng, cfg.dpitch_range);
    let duration = uniform(rng, cfg.duration_range);
    let payload_mass = uniform(rng, cfg.payload_range);
    let mut variation = Variation {
        payload_mass,
        payload_volume: payload_mass / cfg.payload_density,
        ..Variation::default()
    };
    if cfg.randomize_hydrodynamics {
        let l8 = 8f64.ln();
        variation.damping_scale = (uniform(rng, [-0.5 * l8, 0.5 * l8])).exp();
        variation.added_mass_scale = uniform(rng, [0.8, 1.2]);
        variation.link_drag_scale = uniform(rng, [0.7, 1.4]);
    }
    if cfg.max_current > 0.0 {
        let ang = uniform(rng, [0.0, 2.0 * std::f64::consts::PI]);
        let mag = uniform(rng, [0.0, cfg.max_current]);
        let (c, s) = (ang.cos() * mag, ang.sin() * mag);
        variation.current = if six {
            Vector3::new(c, s, 0.0)
        } else {
            Vector3::new(c, 0.0, s)
        };
    }
    EpisodeDraw {
        variation,
        dp: Vector3::new(dx, dy, dz),
        dpitch,
        duration,
    }
}

/// What a batched step does with an environment whose episode ended (Gymnasium's
/// `AutoresetMode`).
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Autoreset {
    /// The step after the end resets it (the action is ignored, reward 0).
    NextStep,
    /// It is reset in the same step; its last observation and info go to `final_*`.
    SameStep,
}
