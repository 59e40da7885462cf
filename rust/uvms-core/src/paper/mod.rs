//! The paper's simulations (Sec. 5) on any model with the paper-planar structure, with
//! every algorithm parameter in one documented place ([`PaperSetup`]).
//!
//! * Simulation 1 ([`Simulation::HoldTip`]): the tool held at its initial pose; joints start
//!   at 20°, 70°, −60°, the vehicle at the origin, level, at rest; no payload.
//! * Simulation 2 ([`Simulation::Track`]): the tool moves along a straight line by
//!   Δx = 3.0 m, Δz = 2.0 m (earth frame, z down) and turns by +20° about the earth y axis
//!   over 6 s with a cubic profile, then holds; a 10 kg object (zero volume) is in the
//!   gripper and unknown to the planner and the controller (both use the model without it;
//!   the SMC knows only the bound 10 kg).
//! * Methods ([`Method`]): inverse kinematics only (γ = 0), Han's index only (Eq. 20), the
//!   paper's proposed index (Eq. 23); all tracked by the same SMC.
//!
//! [`run`] returns a time series ([`Trace`]) and the metrics of the paper's claims
//! ([`Summary`]), computed over every control step.

use crate::control::builder::ControllerSettings;
use crate::control::redundancy::{IndexWeights, PerformanceIndex, ResolverConfig};
use crate::control::trajectory::{rotation_vector, TimeScaling, TipTrajectory};
use crate::control::{ClosedLoop, ControlError};
use crate::dynamics;
use crate::dynamics::data::Data;
use crate::dynamics::kinematics;
use crate::error::{check_scalar, check_vec};
use crate::integrate::State;
use crate::model::Model;
use nalgebra::{SymmetricEigen, Vector3};

mod recorder;

pub use crate::control::builder::Method;
use recorder::Recorder;

/// Largest number of control periods in one paper run.
pub const MAX_PAPER_STEPS: usize = 10_000_000;
/// Largest number of recorded rows in one paper run's trace.
pub const MAX_TRACE_ROWS: usize = 200_000;

/// The paper's two simulations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Simulation {
    /// Simulation 1: hold the tool at its initial pose.
    HoldTip,
    /// Simulation 2: the straight-line task with the unknown 10 kg object.
    Track,
}

impl Simulation {
    pub fn number(self) -> u32 {
        match self {
            Simulation::HoldTip => 1,
            Simulation::Track => 2,
        }
    }

    pub fn from_number(n: u32) -> Result<Self, crate::error::UnknownName> {
        match n {
            1 => Ok(Simulation::HoldTip),
            2 => Ok(Simulation::Track),
            _ => Err(crate::error::UnknownName::new(
                "simulation",
                &n.to_string(),
                "1 or 2",
            )),
        }
    }
}

/// Every parameter of the reproduction, with its reason.
#[derive(Clone, Debug, PartialEq)]
pub struct PaperSetup {
    /// Initial joint angles, rad: 20°, 70°, −60° (paper).
    pub q0: Vec<f64>,
    /// The controller: every algorithm parameter with its reason (shared with the RL
    /// environments' controller).
    pub controller: ControllerSettings,
    /// Record every this many control steps (the summary uses every step).
    pub record_every: usize,
    /// Durations, s: Simulation 1 10 s; Simulation 2 the 6 s move (paper) plus 2 s hold.
    pub hold_duration: f64,
    pub track_move_time: f64,
    pub track_duration: f64,
    /// The tool's displacement (earth frame, m) (paper) and turn about earth y (rad) (paper).
    pub track_delta: [f64; 3],
    pub track_turn: f64,
    pub track_scaling: TimeScaling,
    /// The object of Simulation 2: 10 kg (paper), zero displaced volume (assumed: the
    /// worst case, its whole weight acts).
    pub payload_mass: f64,
    pub payload_volume: f64,
    /// Offsets of the plant's start from the reference's (η: 6, q: n): 0 in the paper;
    /// non-zero to study convergence from an initial error.
    pub start_offset_eta: [f64; 6],
    pub start_offset_q: Vec<f64>,
}

impl PaperSetup {
    pub fn new(model: &Model) -> Self {
        let n = model.njoints();
        let deg = std::f64::consts::PI / 180.0;
        let mut q0 = vec![0.0; n];
        for (k, d) in [20.0, 70.0, -60.0].iter().enumerate().take(n) {
            q0[k] = d * deg;
        }
        Self {
            q0,
            controller: ControllerSettings::paper(model),
            record_every: 10,
            hold_duration: 10.0,
            track_move_time: 6.0,
            track_duration: 8.0,
            track_delta: [3.0, 0.0, 2.0],
            track_turn: 20.0 * deg,
            track_scaling: TimeScaling::Cubic,
            payload_mass: 10.0,
            payload_volume: 0.0,
            start_offset_eta: [0.0; 6],
            start_offset_q: vec![0.0; n],
        }
    }

    /// The resolver configuration of `method`.
    pub fn resolver(&self, model: &Model, method: Method) -> ResolverConfig {
        self.controller.resolver(model, method)
    }

    /// Every setting checked (the scenario's and the controller's), naming the field.
    pub fn validate(&self, model: &Model) -> Result<(), ControlError> {
        self.controller.validate(model)?;
        for (field, x) in [
            ("hold_duration", self.hold_duration),
            ("track_move_time", self.track_move_time),
            ("track_duration", self.track_duration),
        ] {
            check_scalar(field, x, |x| x > 0.0, "a time > 0 s")?;
        }
        for (field, x) in [
            ("payload_mass", self.payload_mass),
            ("payload_volume", self.payload_volume),
        ] {
            check_scalar(field, x, |x| x >= 0.0, "a value >= 0")?;
        }
        if self.record_every == 0 {
            return Err(ControlError::config(
                "record_every",
                "expected an integer >= 1",
            ));
        }
        // Bounded work and memory: a run is at most MAX_PAPER_STEPS control periods, and its
        // trace at most MAX_TRACE_ROWS rows (about 90 columns of f64 each).
        let dt = self.controller.loop_config.control_dt;
        for (field, duration) in [
            ("hold_duration", self.hold_duration),
            ("track_duration", self.track_duration),
        ] {
            let steps = duration / dt;
            if steps > MAX_PAPER_STEPS as f64 {
                return Err(ControlError::config(
                    field,
                    format!(
                        "{field} / control_dt = {steps:.3e} control periods; expected at most \
                         {MAX_PAPER_STEPS:.0e} (a shorter duration or a larger control_dt)"
                    ),
                ));
            }
            let rows = steps / self.record_every as f64;
            if rows > MAX_TRACE_ROWS as f64 {
                return Err(ControlError::config(
                    "record_every",
                    format!(
                        "{field} would record {rows:.3e} rows; expected at most {MAX_TRACE_ROWS} \
                         (a larger record_every)"
                    ),
                ));
            }
        }
        check_scalar(
            "track_turn",
            self.track_turn,
            |_| true,
            "a finite angle, rad",
        )?;
        check_vec(
            "track_delta",
            &self.track_delta,
            3,
            |_| true,
            "a displacement, m",
        )?;
        check_vec(
            "q0",
            &self.q0,
            model.njoints(),
            |_| true,
            "joint angles, rad",
        )?;
        check_vec(
            "start_offset_eta",
            &self.start_offset_eta,
            6,
            |_| true,
            "m and rad",
        )?;
        check_vec(
            "start_offset_q",
            &self.start_offset_q,
            model.njoints(),
            |_| true,
            "rad",
        )
    }
}

/// Column-major time series: `names[c]` and `columns[c]` (one value per recorded step).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    pub names: Vec<String>,
    pub columns: Vec<Vec<f64>>,
}

impl Trace {
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|i| self.columns[i].as_slice())
    }

    pub fn len(&self) -> usize {
        self.columns.first().map_or(0, |c| c.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// CSV text (header line, then one line per recorded step).
    pub fn to_csv(&self) -> String {
        let mut s = self.names.join(",");
        s.push('\n');
        for r in 0..self.len() {
            let row: Vec<String> = self
                .columns
                .iter()
                .map(|c| format!("{:.9e}", c[r]))
                .collect();
            s.push_str(&row.join(","));
            s.push('\n');
        }
        s
    }
}

/// The metrics of one run (every control step). Angles in rad, lengths in m.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Summary {
    pub duration: f64,
    /// max |pitch| of the plant and of the generated trajectory.
    pub max_abs_pitch: f64,
    pub max_abs_pitch_desired: f64,
    /// Pitch at the end (plant).
    pub final_pitch: f64,
    /// First time |pitch| of the generated trajectory exceeds 20° (∞ if never).
    pub time_pitch_past_20deg: f64,
    /// First time a generated joint angle leaves ±90° (∞ if never).
    pub time_joint_past_90deg: f64,
    /// Joint ranges, plant and generated (n each).
    pub joint_min: Vec<f64>,
    pub joint_max: Vec<f64>,
    pub joint_min_desired: Vec<f64>,
    pub joint_max_desired: Vec<f64>,
    /// The method's own index along the generated trajectory: its largest step increase
    /// (≤ 0 when non-increasing), start and end values.
    pub own_index_max_increase: f64,
    pub own_index_start: f64,
    pub own_index_end: f64,
    /// The proposed index (Eq. 23, the setup's weights) along the generated trajectory:
    /// largest step increase, start, end; and J_p1 (Eq. 20, W1 = I) of the plant's
    /// configuration (evaluated on the nominal model) at start and end.
    pub jp_max_increase: f64,
    pub jp_start: f64,
    pub jp_end: f64,
    pub jp1_start: f64,
    pub jp1_end: f64,
    /// Horizontal CG–CB offset |x_CG − x_CB| of the plant at the end, m.
    pub final_horizontal_offset: f64,
    /// Tool error of the plant against the target: RMS of the position error after 1 s,
    /// maximum, final position and orientation errors.
    pub tip_rms_after_1s: f64,
    pub tip_max_error: f64,
    pub tip_final_error: f64,
    pub tip_final_angle_error: f64,
    /// Smallest singular value of the task Jacobian along the generated trajectory, and
    /// the largest DLS damping λ² used (0: the exact pseudo-inverse throughout).
    pub min_sigma: f64,
    pub max_dls_damping: f64,
    /// Largest tool error of the generated trajectory against the target (m, rad).
    pub reference_tip_max_error: f64,
    pub reference_tip_max_angle_error: f64,
    /// Effort and energy (see [`crate::energy`]).
    pub thrust_effort: f64,
    pub torque_effort: f64,
    pub thruster_energy: f64,
    pub joint_energy: f64,
    /// Smallest thrust saturation factor and count of control steps with a clipped joint.
    pub min_thrust_scale: f64,
    pub clipped_steps: usize,
    /// Lyapunov function V = ½ sᵀ M s (plant M, Eq. 27). With K2_i ≥ |Δ_i| each DOF's
    /// switching term beats its share of the uncertainty outside its layer and leaves at
    /// most K2_iΦ_i/4 inside it, so V̇ ≤ −λ_min(K1)‖s‖² + ¼ Σ K2_iΦ_i: V must decrease
    /// whenever ‖s‖ > r = √(Σ K2_iΦ_i / (4 λ_min(K1))), the boundary-layer ball. Counted:
    /// control steps where V grew while ‖s‖ > r; the first time ‖s‖ ≤ r; the largest
    /// ‖s‖/r after that and overall; the largest and final max_i |s_i|/Φ_i (the box layer,
    /// for information: with the coupled K1 a DOF without uncertainty can sit outside its
    /// own thin layer).
    pub lyapunov_increases_outside_ball: usize,
    pub time_into_ball: f64,
    pub max_ball_ratio_after_entry: f64,
    pub max_ball_ratio: f64,
    pub max_layer_ratio: f64,
    pub final_layer_ratio: f64,
}

/// A run: its time series and summary.
#[derive(Clone, Debug)]
pub struct PaperRun {
    pub trace: Trace,
    pub summary: Summary,
}

fn tool_pitch(rot: &nalgebra::Matrix3<f64>) -> f64 {
    rot[(0, 2)].atan2(rot[(0, 0)])
}

/// The initial state, trajectory and plant of a simulation.
pub fn scenario(
    base: &Model,
    sim: Simulation,
    setup: &PaperSetup,
) -> Result<(Model, Model, State, State, TipTrajectory, f64), ControlError> {
    let nominal = base.with_payload(0.0, 0.0)?;
    let plant = match sim {
        Simulation::HoldTip => nominal.clone(),
        Simulation::Track => base.with_payload(setup.payload_mass, setup.payload_volume)?,
    };
    if setup.q0.len() != base.njoints() {
        return Err(ControlError::config(
            "q0",
            format!(
                "expected {} joint angles, got {}",
                base.njoints(),
                setup.q0.len()
            ),
        ));
    }
    let zeros = vec![0.0; base.ndof()];
    let start = State::from_eta(&[0.0; 6], &setup.q0, &zeros);
    // Offsets only on the free vehicle DOFs (the others are held at zero).
    let mut eta = [0.0; 6];
    for &i in &base.free_vehicle {
        eta[i] = setup.start_offset_eta[i];
    }
    if setup.start_offset_q.len() != base.njoints() {
        return Err(ControlError::config(
            "start_offset_q",
            format!(
                "expected {} values, got {}",
                base.njoints(),
                setup.start_offset_q.len()
            ),
        ));
    }
    let q: Vec<f64> = setup
        .q0
        .iter()
        .zip(&setup.start_offset_q)
        .map(|(a, b)| a + b)
        .collect();
    let plant_start = State::from_eta(&eta, &q, &zeros);
    let mut data = Data::new(&nominal);
    let rot = start.attitude.to_rotation_matrix().into_inner();
    kinematics::update(
        &nominal,
        &mut data,
        &start.position,
        &rot,
        start.q.as_slice(),
    );
    let tip = kinematics::end_effector(&nominal, &data);
    let (traj, duration) = match sim {
        Simulation::HoldTip => (TipTrajectory::hold(tip), setup.hold_duration),
        Simulation::Track => (
            TipTrajectory::line_by(
                tip,
                Vector3::from(setup.track_delta),
                Vector3::new(0.0, setup.track_turn, 0.0),
                0.0,
                setup.track_move_time,
                setup.track_scaling,
            )?,
            setup.track_duration,
        ),
    };
    Ok((plant, nominal, start, plant_start, traj, duration))
}

/// Run one simulation with one method on `base` (any payload in `base` is replaced).
pub fn run(
    base: &Model,
    sim: Simulation,
    method: Method,
    setup: &PaperSetup,
) -> Result<PaperRun, ControlError> {
    setup.validate(base)?;
    let (plant, nominal, start, plant_start, traj, duration) = scenario(base, sim, setup)?;
    let cl = setup.controller.build(&plant, &nominal, method)?;
    run_custom(
        &plant,
        &nominal,
        &start,
        &plant_start,
        &traj,
        cl,
        duration,
        setup.record_every,
        &setup.controller.proposed_weights,
    )
}

/// Run the closed loop `cl` from reference start `start` and plant start `plant_start` for
/// `duration` s, recording every `record_every` control steps; `jp_weights` define the
/// common yardstick index reported for every method.
#[allow(clippy::too_many_arguments)]
pub fn run_custom(
    plant: &Model,
    nominal: &Model,
    start: &State,
    plant_start: &State,
    traj: &TipTrajectory,
    mut cl: ClosedLoop,
    duration: f64,
    record_every: usize,
    jp_weights: &IndexWeights,
) -> Result<PaperRun, ControlError> {
    let n = nominal.ndof();
    let nj = nominal.njoints();
    let own_weights = cl.reference.resolver.config.weights.clone();
    let loop_config = cl.config;
    let mut state = plant_start.clone();
    cl.reset(nominal, start, traj, 0.0)?;
    let mut yard = PerformanceIndex::new(nominal, jp_weights.clone())?;
    let mut han = PerformanceIndex::new(nominal, IndexWeights::han(nj))?;
    let mut own = PerformanceIndex::new(nominal, own_weights)?;
    let mut data_d = Data::new(nominal);
    let mut data_a = Data::new(plant);
    let steps = (duration / loop_config.control_dt).round() as usize;
    let record_every = record_every.max(1);

    let mut rec = Recorder::new();

    let inf = f64::INFINITY;
    let mut sm = Summary {
        duration,
        time_pitch_past_20deg: inf,
        time_joint_past_90deg: inf,
        joint_min: vec![inf; nj],
        joint_max: vec![-inf; nj],
        joint_min_desired: vec![inf; nj],
        joint_max_desired: vec![-inf; nj],
        own_index_max_increase: -inf,
        jp_max_increase: -inf,
        min_thrust_scale: 1.0,
        time_into_ball: inf,
        min_sigma: inf,
        ..Default::default()
    };
    let (mut sq_sum, mut sq_count) = (0.0, 0usize);
    let (mut prev_own, mut prev_jp) = (f64::NAN, f64::NAN);
    let mut prev_v = f64::NAN;
    let mut prev_outside = false;
    let deg = std::f64::consts::PI / 180.0;
    let mut target =
        crate::control::trajectory::TipTarget::at_rest(&crate::spatial::Pose::identity());

    for k in 0..=steps {
        let t = cl.t;
        let last = k == steps;
        cl.control(nominal, &state)?;
        let r = &cl.reference.reference;
        let d = &r.desired;
        // Plant quantities.
        let rot = state.attitude.to_rotation_matrix().into_inner();
        kinematics::update(
            plant,
            &mut data_a,
            &state.position,
            &rot,
            state.q.as_slice(),
        );
        let tip = kinematics::end_effector(plant, &data_a);
        dynamics::crba(plant, &mut data_a);
        let s = &cl.out.s;
        let mut v = 0.0;
        for a in 0..n {
            for b in 0..n {
                v += s[a] * data_a.mass[(a, b)] * s[b];
            }
        }
        v *= 0.5;
        let (cg, cb) = kinematics::centers(plant, &data_a);
        // The nominal index at the actual configuration (what the planner would see).
        kinematics::update(
            nominal,
            &mut data_d,
            &state.position,
            &rot,
            state.q.as_slice(),
        );
        let jp_act = yard
            .evaluate(nominal, &data_d, state.q.as_slice(), None)
            .total();
        let han_act = han.evaluate(nominal, &data_d, state.q.as_slice(), None).j1;
        // Reference quantities.
        let rot_d = d.attitude.to_rotation_matrix().into_inner();
        kinematics::update(nominal, &mut data_d, &d.position, &rot_d, d.q.as_slice());
        let tip_d = kinematics::end_effector(nominal, &data_d);
        let yv = yard.evaluate(nominal, &data_d, d.q.as_slice(), None);
        let own_v = own.evaluate(nominal, &data_d, d.q.as_slice(), None).total();
        traj.sample(t, &mut target);
        let ep = (target.position - tip.pos).norm();
        let eo = rotation_vector(&(target.rotation * tip.rot.transpose())).norm();
        let epr = (target.position - tip_d.pos).norm();
        let eor = rotation_vector(&(target.rotation * tip_d.rot.transpose())).norm();
        let eta = state.eta();
        let eta_d = d.eta();
        let layer_ratio = (0..n)
            .map(|i| s[i].abs() / cl.out.phi[i])
            .fold(0.0, f64::max);
        // The boundary-layer ball radius r (see `Summary`).
        let k1 = cl.smc.k1().clone();
        let lmin = SymmetricEigen::new(k1).eigenvalues.min();
        let k2phi: f64 = (0..n).map(|i| cl.out.k2[i] * cl.out.phi[i]).sum();
        let ball = if lmin > 0.0 {
            (k2phi / (4.0 * lmin)).sqrt()
        } else {
            f64::INFINITY
        };
        let s_norm = s.norm();
        let ball_ratio = if ball > 0.0 {
            s_norm / ball
        } else if s_norm > 0.0 {
            f64::INFINITY
        } else {
            0.0
        };

        // Summary.
        sm.max_abs_pitch = sm.max_abs_pitch.max(eta[4].abs());
        sm.max_abs_pitch_desired = sm.max_abs_pitch_desired.max(eta_d[4].abs());
        sm.final_pitch = eta[4];
        if eta_d[4].abs() > 20.0 * deg && sm.time_pitch_past_20deg == inf {
            sm.time_pitch_past_20deg = t;
        }
        for j in 0..nj {
            sm.joint_min[j] = sm.joint_min[j].min(state.q[j]);
            sm.joint_max[j] = sm.joint_max[j].max(state.q[j]);
            sm.joint_min_desired[j] = sm.joint_min_desired[j].min(d.q[j]);
            sm.joint_max_desired[j] = sm.joint_max_desired[j].max(d.q[j]);
            if d.q[j].abs() > 90.0 * deg && sm.time_joint_past_90deg == inf {
                sm.time_joint_past_90deg = t;
            }
        }
        if k == 0 {
            sm.own_index_start = own_v;
            sm.jp_start = yv.total();
            sm.jp1_start = han_act;
        } else {
            sm.own_index_max_increase = sm.own_index_max_increase.max(own_v - prev_own);
            sm.jp_max_increase = sm.jp_max_increase.max(yv.total() - prev_jp);
        }
        prev_own = own_v;
        prev_jp = yv.total();
        sm.own_index_end = own_v;
        sm.jp_end = yv.total();
        sm.jp1_end = han_act;
        sm.final_horizontal_offset = (cg.x - cb.x).abs();
        if t >= 1.0 - 1e-9 {
            sq_sum += ep * ep;
            sq_count += 1;
        }
        sm.tip_max_error = sm.tip_max_error.max(ep);
        sm.tip_final_error = ep;
        sm.tip_final_angle_error = eo;
        sm.reference_tip_max_error = sm.reference_tip_max_error.max(epr);
        sm.min_sigma = sm.min_sigma.min(r.info.sigma_min);
        sm.max_dls_damping = sm.max_dls_damping.max(r.info.damping);
        sm.reference_tip_max_angle_error = sm.reference_tip_max_angle_error.max(eor);
        sm.max_layer_ratio = sm.max_layer_ratio.max(layer_ratio);
        sm.final_layer_ratio = layer_ratio;
        sm.max_ball_ratio = sm.max_ball_ratio.max(ball_ratio);
        if k > 0 && prev_outside && v > prev_v {
            sm.lyapunov_increases_outside_ball += 1;
        }
        if ball_ratio <= 1.0 && sm.time_into_ball == inf {
            sm.time_into_ball = t;
        }
        if sm.time_into_ball < inf {
            sm.max_ball_ratio_after_entry = sm.max_ball_ratio_after_entry.max(ball_ratio);
        }
        prev_outside = ball_ratio > 1.0;
        prev_v = v;

        if k % record_every == 0 || last {
            const ETA: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];
            rec.put("t", t);
            for (name, x) in ETA.iter().zip(&eta) {
                rec.put(name, *x);
            }
            rec.put_indexed("q", 1, "", state.q.iter());
            rec.put_indexed("zeta", 0, "", state.zeta.iter());
            for (name, x) in ETA.iter().zip(&eta_d) {
                rec.put(&format!("{name}_d"), *x);
            }
            rec.put_indexed("q", 1, "_d", d.q.iter());
            rec.put_indexed("zeta", 0, "_d", d.zeta.iter());
            for (p, (pos, rr)) in ["tip", "tip_ref", "tip_target"].iter().zip([
                (tip.pos, tip.rot),
                (tip_d.pos, tip_d.rot),
                (target.position, target.rotation),
            ]) {
                rec.put(&format!("{p}_x"), pos.x);
                rec.put(&format!("{p}_y"), pos.y);
                rec.put(&format!("{p}_z"), pos.z);
                rec.put(&format!("{p}_theta"), tool_pitch(&rr));
            }
            rec.put("tip_error", ep);
            rec.put("tip_angle_error", eo);
            rec.put("jp_own", own_v);
            rec.put("jp1", yv.j1);
            rec.put("jp2", yv.j2);
            rec.put("jp3", yv.j3);
            rec.put("jp", yv.total());
            rec.put("jp_actual", jp_act);
            rec.put("han_jp1_actual", han_act);
            rec.put("offset_x", cg.x - cb.x);
            rec.put("offset_z", cg.z - cb.z);
            rec.put_indexed("thrust", 1, "", cl.out.thrust.iter());
            rec.put_indexed("tau", 0, "", cl.out.tau_applied.iter());
            rec.put_indexed("s", 0, "", s.iter());
            rec.put_indexed("phi", 0, "", cl.out.phi.iter());
            let e = &cl.energy;
            rec.put("sigma_min", r.info.sigma_min);
            rec.put("s_norm", s_norm);
            rec.put("layer_ratio", layer_ratio);
            rec.put("ball_radius", ball);
            rec.put("lyapunov", v);
            rec.put("eq34_bound", cl.out.eq34_bound);
            rec.put("thrust_scale", cl.out.thrust_scale);
            rec.put("thruster_energy", e.thruster_energy);
            rec.put("joint_energy", e.joint_energy);
            rec.put("thrust_effort", e.thrust_effort);
            rec.put("torque_effort", e.torque_effort);
            rec.end_row();
        }
        if last {
            break;
        }
        sm.min_thrust_scale = sm.min_thrust_scale.min(cl.out.thrust_scale);
        if cl.out.joints_clipped > 0 {
            sm.clipped_steps += 1;
        }
        cl.advance(plant, nominal, &mut state, traj)?;
    }
    sm.tip_rms_after_1s = if sq_count > 0 {
        (sq_sum / sq_count as f64).sqrt()
    } else {
        0.0
    };
    let e = &cl.energy;
    sm.thrust_effort = e.thrust_effort;
    sm.torque_effort = e.torque_effort;
    sm.thruster_energy = e.thruster_energy;
    sm.joint_energy = e.joint_energy;
    Ok(PaperRun {
        trace: rec.finish(),
        summary: sm,
    })
}
