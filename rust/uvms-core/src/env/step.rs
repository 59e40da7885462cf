//! One environment of the task: its episode bookkeeping, its view of the batch's arrays,
//! the per-thread scratch that steps it, and reset, step, observe and reward — what
//! [`crate::batch`] runs for every environment (it owns the storage and the threads).
//!
//! Determinism: an environment draws only from its own random stream and reads no other
//! environment, so its trajectory does not depend on the batch size or thread count. A
//! diverging environment is restored to its last finite state, flagged `diverged` and
//! terminated; the others go on.

use crate::control::trajectory::{rotation_vector, TimeScaling, TipTarget, TipTrajectory};
use crate::control::Controller;
use crate::dynamics::kinematics;
use crate::dynamics::planar_lanes::LaneModel;
use crate::energy::EnergyMeter;
use crate::env::{self, ActionMode, Autoreset, TaskConfig};
use crate::integrate::{Integrator, State, Stepper};
use crate::lanes::{stepper::LaneStepper, LANES};
use crate::model::{Model, Variation};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rand_pcg::Pcg64Mcg;

/// Per-environment bookkeeping (small, not numeric state).
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
pub(crate) struct Meta {
    pub(crate) time: f64,
    pub(crate) steps: u64,
    pub(crate) line: TipTrajectory,
    pub(crate) rng: Pcg64Mcg,
    pub(crate) needs_reset: bool,
    /// The model variation of the episode (`None` before the first reset): the
    /// environment's model is the nominal one with it applied.
    pub(crate) variation: Option<Variation>,
}

impl Meta {
    /// The random payload mass of the episode, kg.
    pub(crate) fn payload(&self) -> f64 {
        self.variation.map_or(0.0, |v| v.payload_mass)
    }
}

/// Read-only context of a step, shared by every environment.
pub(crate) struct Shared<'a> {
    pub(crate) cfg: &'a TaskConfig,
    /// The nominal model (no random payload or variation).
    pub(crate) nominal: &'a Model,
    pub(crate) autoreset: Autoreset,
    /// Observation bounds: every emitted observation is clipped into them.
    pub(crate) obs_low: &'a [f32],
    pub(crate) obs_high: &'a [f32],
    /// P_s of the energy term, W ([`TaskConfig::power_scale`] or the model's default).
    pub(crate) power_scale: f64,
    /// Whether the plant steps may run in lane groups ([`crate::lanes`]; the results
    /// are the same bit for bit either way).
    pub(crate) lanes: bool,
    /// Lane groups stepped so far ([`crate::Batch::lane_groups`]).
    pub(crate) lane_groups: &'a std::sync::atomic::AtomicU64,
}

/// Per-thread scratch: stepping allocates nothing.
pub(crate) struct Worker {
    pub(crate) stepper: Stepper,
    pub(crate) state: State,
    pub(crate) backup: State,
    pub(crate) tau: Vec<f64>,
    pub(crate) thrust: Vec<f64>,
    pub(crate) tau_v: Vec<f64>,
    pub(crate) qdot0: Vec<f64>,
    /// The environment's action of the step before (clipped), for the null-space hold.
    pub(crate) last_action: Vec<f64>,
    /// Lane groups of plant steps (planar models; see [`crate::lanes`]).
    pub(crate) lanes: Option<Box<LaneScratch>>,
}

/// A worker's scratch for stepping [`LANES`] environments at once: one scalar worker per
/// lane (for the parts of a step that stay per environment), the lane stepper and the
/// lane group's packed models.
pub(crate) struct LaneScratch {
    pub(crate) workers: Vec<Worker>,
    pub(crate) stepper: LaneStepper,
    pub(crate) model: LaneModel,
}

impl Worker {
    /// Scratch for `model`'s environments, with lane scratch where `model` is planar.
    pub(crate) fn new(model: &Model) -> Self {
        let mut w = Self::scalar(model);
        w.lanes = LaneModel::pack([model; LANES]).map(|lm| {
            Box::new(LaneScratch {
                workers: (0..LANES).map(|_| Self::scalar(model)).collect(),
                stepper: LaneStepper::new(model, &lm),
                model: lm,
            })
        });
        w
    }

    fn scalar(model: &Model) -> Self {
        Self {
            stepper: Stepper::new(model),
            state: State::zeros(model),
            backup: State::zeros(model),
            tau: vec![0.0; model.ndof()],
            thrust: vec![0.0; model.thrusters.len()],
            tau_v: vec![0.0; model.nfree_vehicle()],
            qdot0: vec![0.0; model.njoints()],
            last_action: vec![0.0; model.ndof().max(model.thrusters.len() + model.njoints())],
            lanes: None,
        }
    }
}

/// Mutable views of one environment's model and state slots in the batch arrays.
pub(crate) struct EnvMut<'a> {
    pub(crate) model: &'a mut Model,
    pub(crate) slots: Slots<'a>,
}

pub(crate) struct Slots<'a> {
    pub(crate) pos: &'a mut [f64],
    pub(crate) att: &'a mut [f64],
    pub(crate) q: &'a mut [f64],
    pub(crate) zeta: &'a mut [f64],
    pub(crate) prev_action: &'a mut [f64],
    pub(crate) thrust: &'a mut [f64],
    pub(crate) controller: &'a mut Option<Box<dyn Controller>>,
    pub(crate) meta: &'a mut Meta,
}

/// Output rows of one environment.
pub(crate) struct RowOut<'a> {
    pub(crate) obs: &'a mut [f32],
    pub(crate) reward: &'a mut f64,
    pub(crate) terminated: &'a mut bool,
    pub(crate) truncated: &'a mut bool,
    pub(crate) info: &'a mut [f64],
    pub(crate) final_obs: &'a mut [f32],
    pub(crate) final_info: &'a mut [f64],
    pub(crate) ended: &'a mut bool,
}

pub(crate) fn load(w: &mut Worker, env: &Slots<'_>) {
    w.state.position = Vector3::from_column_slice(env.pos);
    let a = &env.att;
    w.state.attitude = UnitQuaternion::new_unchecked(Quaternion::new(a[0], a[1], a[2], a[3]));
    w.state.q.copy_from_slice(env.q);
    w.state.zeta.copy_from_slice(env.zeta);
}

pub(crate) fn store(w: &Worker, env: &mut Slots<'_>) {
    env.pos.copy_from_slice(w.state.position.as_slice());
    let c = w.state.attitude.quaternion();
    env.att.copy_from_slice(&[c.w, c.i, c.j, c.k]);
    env.q.copy_from_slice(w.state.q.as_slice());
    env.zeta.copy_from_slice(w.state.zeta.as_slice());
}

/// New episode: draw, vary the model, start level at rest at the origin, build the line.
pub(crate) fn reset_env(cfg: &TaskConfig, nominal: &Model, w: &mut Worker, env: &mut EnvMut<'_>) {
    let draw = env::draw_episode(cfg, nominal, &mut env.slots.meta.rng, env.slots.q);
    env.model.apply_variation(nominal, &draw.variation);
    env.slots.pos.fill(0.0);
    env.slots.att.copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
    env.slots.zeta.fill(0.0);
    env.slots.prev_action.fill(0.0);
    env.slots.thrust.fill(0.0);
    load(w, &env.slots);
    let rot = w.state.attitude.to_rotation_matrix().into_inner();
    kinematics::update(
        env.model,
        &mut w.stepper.data,
        &w.state.position,
        &rot,
        env.slots.q,
    );
    let start = kinematics::end_effector(env.model, &w.stepper.data);
    let turn = Vector3::new(0.0, draw.dpitch, 0.0);
    env.slots.meta.line =
        TipTrajectory::line_by(start, draw.dp, turn, 0.0, draw.duration, TimeScaling::Cubic)
            .unwrap_or(TipTrajectory::hold(start));
    env.slots.meta.time = 0.0;
    env.slots.meta.steps = 0;
    env.slots.meta.variation = Some(draw.variation);
    env.slots.meta.needs_reset = false;
    if let Some(cl) = env.slots.controller.as_mut() {
        // A new episode: no null-space action yet (γ of the last episode must not leak).
        w.tau.fill(0.0);
        cl.set_gamma(&w.tau);
        // The reference starts at the plant's start (at rest); a failure here can only come
        // from a degenerate model and leaves the controller idle (its output zero).
        if cl
            .reset(nominal, &w.state, &env.slots.meta.line, 0.0)
            .is_err()
        {
            cl.actuators_mut().1.fill(0.0);
        }
    }
}

/// Scale a clipped action in [−1, 1] to thrusts (N) and joint torques (N·m).
pub(crate) fn scale_action(model: &Model, act: &[f32], thrust: &mut [f64], tau_m: &mut [f64]) {
    let k = thrust.len();
    for (j, (f, t)) in thrust
        .iter_mut()
        .zip(model.thrusters.list.iter())
        .enumerate()
    {
        let a = (act[j] as f64).clamp(-1.0, 1.0);
        *f = if a >= 0.0 {
            a * t.max_thrust
        } else {
            -a * t.min_thrust
        };
    }
    for (i, (tm, j)) in tau_m.iter_mut().zip(model.joints.iter()).enumerate() {
        *tm = (act[k + i] as f64).clamp(-1.0, 1.0) * j.max_torque;
    }
}

pub(crate) fn step_env(
    sh: &Shared<'_>,
    w: &mut Worker,
    env: &mut EnvMut<'_>,
    act: &[f32],
    row: &mut RowOut<'_>,
) {
    if !begin_step(sh, w, env, act, row) {
        return;
    }
    let cfg = sh.cfg;
    let model: &Model = &*env.model;
    let line = env.slots.meta.line;
    let (integrated, energy) = match env.slots.controller.as_mut() {
        Some(cl) if cfg.action_mode != ActionMode::Torque => {
            controlled_step(sh, w, model, cl.as_mut(), &line, act, env.slots.thrust)
        }
        _ => torque_step(cfg, w, model, act, env.slots.thrust),
    };
    finish_step(sh, w, env, row, integrated, energy);
}

/// The start of a step: a pending reset instead (the row is written and `false` returned),
/// or the state loaded into `w`, its backup taken and the clipped action recorded.
pub(crate) fn begin_step(
    sh: &Shared<'_>,
    w: &mut Worker,
    env: &mut EnvMut<'_>,
    act: &[f32],
    row: &mut RowOut<'_>,
) -> bool {
    let cfg = sh.cfg;
    *row.ended = false;
    if env.slots.meta.needs_reset {
        reset_env(cfg, sh.nominal, w, env);
        observe(
            sh,
            w,
            env,
            row.obs,
            row.info,
            Energy::default(),
            Flags::default(),
        );
        *row.reward = 0.0;
        sanitize(row.obs, row.info, row.reward);
        *row.terminated = false;
        *row.truncated = false;
        return false;
    }
    load(w, &env.slots);
    let na = env.slots.prev_action.len();
    w.last_action[..na].copy_from_slice(env.slots.prev_action);
    for (p, a) in env.slots.prev_action.iter_mut().zip(act) {
        *p = (*a as f64).clamp(-1.0, 1.0);
    }
    w.backup.copy_from(&w.state);
    true
}

/// The end of a step whose integration (in `w.state`) succeeded or not (`integrated`) with
/// actuator energy `energy`: the torque mode's SMC reference kept in step, divergence and
/// speed checks, the stored state, observation, reward, termination and autoreset.
pub(crate) fn finish_step(
    sh: &Shared<'_>,
    w: &mut Worker,
    env: &mut EnvMut<'_>,
    row: &mut RowOut<'_>,
    integrated: bool,
    energy: Energy,
) {
    let cfg = sh.cfg;
    if cfg.action_mode == ActionMode::Torque && integrated {
        if let Some(cl) = env.slots.controller.as_mut() {
            // Keep the SMC policy's reference in step with the plant.
            let line = env.slots.meta.line;
            let _ = cl.advance_reference(sh.nominal, &line, cfg.control_dt);
        }
    }
    // A numerical failure keeps the last finite state; a speed beyond the limit is real
    // motion: the state is kept and the episode ends.
    let integrated = integrated && w.state.is_finite();
    let mut flags = Flags {
        diverged: !integrated,
        speed_exceeded: integrated && w.state.zeta.iter().any(|z| z.abs() > cfg.max_speed),
    };
    if flags.diverged {
        w.state.copy_from(&w.backup);
    }
    store(w, &mut env.slots);
    env.slots.meta.time += cfg.control_dt;
    env.slots.meta.steps += 1;
    let energy = if flags.diverged {
        Energy::default()
    } else {
        energy
    };
    let mut reward = observe(sh, w, env, row.obs, row.info, energy, flags);
    // One finiteness pass on the usual path; the rest only when it fails.
    if !outputs_finite(row.obs, row.info, reward) {
        if !flags.diverged {
            // A finite state with a non-finite output (an observation beyond float32, a
            // reward overflow): a divergence like any other, so the last state is restored.
            flags = Flags {
                diverged: true,
                speed_exceeded: false,
            };
            w.state.copy_from(&w.backup);
            store(w, &mut env.slots);
            reward = observe(sh, w, env, row.obs, row.info, Energy::default(), flags);
        }
        sanitize(row.obs, row.info, &mut reward);
    }
    *row.reward = reward;
    let tip_error = row.info[INFO_TIP];
    let joints_out = env
        .slots
        .q
        .iter()
        .zip(sh.nominal.joints.iter())
        .any(|(q, j)| *q < j.lower || *q > j.upper);
    *row.terminated =
        flags.diverged || flags.speed_exceeded || tip_error > cfg.max_tip_error || joints_out;
    if *row.terminated {
        *row.reward -= cfg.termination_cost;
    }
    *row.truncated = !*row.terminated && env.slots.meta.steps >= cfg.max_steps();
    // Success: the episode ran to its time limit and ends with the tip at the goal.
    if *row.truncated
        && tip_error <= cfg.success_position
        && row.info[INFO_ORIENTATION] <= cfg.success_orientation
    {
        row.info[INFO_SUCCESS] = 1.0;
    }
    if *row.terminated || *row.truncated {
        match sh.autoreset {
            Autoreset::NextStep => env.slots.meta.needs_reset = true,
            Autoreset::SameStep => {
                row.final_obs.copy_from_slice(row.obs);
                row.final_info.copy_from_slice(row.info);
                *row.ended = true;
                reset_env(cfg, sh.nominal, w, env);
                let mut r = observe(
                    sh,
                    w,
                    env,
                    row.obs,
                    row.info,
                    Energy::default(),
                    Flags::default(),
                );
                sanitize(row.obs, row.info, &mut r);
            }
        }
    }
}

fn outputs_finite(obs: &[f32], info: &[f64], reward: f64) -> bool {
    reward.is_finite() && obs.iter().all(|x| x.is_finite()) && info.iter().all(|x| x.is_finite())
}

/// The last guard of every output path: no non-finite number leaves an environment
/// unflagged. Non-finite entries (possible only from a state that is itself extreme, the
/// step having restored the last finite one) become 0 and the row is flagged `diverged`.
pub(crate) fn sanitize(obs: &mut [f32], info: &mut [f64], reward: &mut f64) {
    if outputs_finite(obs, info, *reward) {
        return;
    }
    obs.iter_mut()
        .filter(|x| !x.is_finite())
        .for_each(|x| *x = 0.0);
    info.iter_mut()
        .filter(|x| !x.is_finite())
        .for_each(|x| *x = 0.0);
    if !reward.is_finite() {
        *reward = 0.0;
    }
    info[INFO_DIVERGED] = 1.0;
}

/// `torque` mode: the action is the actuator command, held for the control step. Returns
/// (integrated, actuator energy).
pub(crate) fn torque_step(
    cfg: &TaskConfig,
    w: &mut Worker,
    model: &Model,
    act: &[f32],
    thrust_out: &mut [f64],
) -> (bool, Energy) {
    torque_command(w, model, act, thrust_out);
    let ok = w
        .stepper
        .advance(
            model,
            &mut w.state,
            &w.tau,
            cfg.control_dt,
            cfg.substeps,
            Integrator::Rk4,
        )
        .is_ok();
    (ok, torque_energy(cfg, w, model))
}

/// `torque` mode before the integration: the generalised force of the action into
/// `w.tau`, the thrusts into `thrust_out`, and q̇ at the start into `w.qdot0`.
pub(crate) fn torque_command(w: &mut Worker, model: &Model, act: &[f32], thrust_out: &mut [f64]) {
    let nf = model.nfree_vehicle();
    let Worker {
        thrust,
        tau,
        tau_v,
        qdot0,
        ..
    } = w;
    scale_action(model, act, thrust, &mut tau[nf..]);
    model.thrusters.wrench(thrust, tau_v);
    tau[..nf].copy_from_slice(tau_v);
    thrust_out.copy_from_slice(thrust);
    qdot0.copy_from_slice(&w.state.zeta.as_slice()[nf..]);
}

/// `torque` mode after the integration: the actuator energy of the step.
pub(crate) fn torque_energy(cfg: &TaskConfig, w: &Worker, model: &Model) -> Energy {
    let nf = model.nfree_vehicle();
    let mut meter = EnergyMeter::default();
    let qdot1 = &w.state.zeta.as_slice()[nf..];
    meter.accumulate(
        model,
        &w.thrust,
        &w.tau[nf..],
        &w.qdot0,
        qdot1,
        cfg.control_dt,
    );
    Energy::of(&meter)
}

/// `residual` / `nullspace` modes: the paper's controller runs `inner_steps` periods of
/// `controller_dt`; the residual action is added to its thrusts and torques (then each is
/// clipped to its limit), the null-space action is its external γ. Returns (integrated,
/// actuator energy).
pub(crate) fn controlled_step(
    sh: &Shared<'_>,
    w: &mut Worker,
    model: &Model,
    cl: &mut dyn Controller,
    line: &TipTrajectory,
    act: &[f32],
    thrust_out: &mut [f64],
) -> (bool, Energy) {
    let e0 = *cl.energy();
    let mut ok = true;
    controlled_begin(sh.cfg, w, model, act);
    for period in 0..sh.cfg.inner_steps() {
        if !controller_output(sh, w, model, cl, act, period)
            || cl.advance(model, sh.nominal, &mut w.state, line).is_err()
        {
            ok = false;
            break;
        }
    }
    (ok, controlled_end(model, cl, &e0, thrust_out))
}

/// The start of a controlled step: the residual action in actuator units (the same for
/// every period of the step) into `w.thrust` and `w.tau`.
pub(crate) fn controlled_begin(cfg: &TaskConfig, w: &mut Worker, model: &Model, act: &[f32]) {
    if cfg.action_mode == ActionMode::Residual {
        let nf = model.nfree_vehicle();
        let Worker { thrust, tau, .. } = w;
        scale_action(model, act, thrust, &mut tau[nf..]);
    }
}

/// The controller's output for period `period` of a controlled step at the plant state
/// `w.state`: γ_ext of the null-space action set, the SMC run, the residual added.
/// Returns whether the controller succeeded.
pub(crate) fn controller_output(
    sh: &Shared<'_>,
    w: &mut Worker,
    model: &Model,
    cl: &mut dyn Controller,
    act: &[f32],
    period: usize,
) -> bool {
    controller_gamma(sh.cfg, w, cl, act, period);
    if cl.control(sh.nominal, &w.state).is_err() {
        return false;
    }
    add_residual(sh.cfg, w, model, cl);
    true
}

/// Before the SMC of period `period` runs: in `nullspace` mode, γ_ext of the action
/// (`w.tau` is its scratch).
pub(crate) fn controller_gamma(
    cfg: &TaskConfig,
    w: &mut Worker,
    cl: &mut dyn Controller,
    act: &[f32],
    period: usize,
) {
    let inner = cfg.inner_steps();
    if cfg.action_mode == ActionMode::Nullspace {
        // γ_ext by a first-order hold: from the last step's action to this one's over
        // the step, so that ζ_d has no jumps for the SMC to chase.
        let f = (period + 1) as f64 / inner as f64;
        for ((g, a), a0) in w.tau.iter_mut().zip(act).zip(&w.last_action) {
            let a = (*a as f64).clamp(-1.0, 1.0);
            *g = (a0 + (a - a0) * f) * cfg.nullspace_scale;
        }
        cl.set_gamma(&w.tau);
    }
}

/// After the SMC has run: in `residual` mode, the residual action (in `w.thrust` and
/// `w.tau`, from [`controlled_begin`]) added to its thrusts and torques, each clipped to its
/// limit, and the vehicle's generalised force of the thrusts.
pub(crate) fn add_residual(
    cfg: &TaskConfig,
    w: &mut Worker,
    model: &Model,
    cl: &mut dyn Controller,
) {
    if cfg.action_mode == ActionMode::Residual {
        let nf = model.nfree_vehicle();
        let Worker { thrust, tau, .. } = w;
        let (out_thrust, out_tau) = cl.actuators_mut();
        for (j, t) in model.thrusters.list.iter().enumerate() {
            let f = out_thrust[j] + cfg.residual_scale * thrust[j];
            out_thrust[j] = f.clamp(t.min_thrust, t.max_thrust);
        }
        for (i, j) in model.joints.iter().enumerate() {
            let m = out_tau[nf + i] + cfg.residual_scale * tau[nf + i];
            out_tau[nf + i] = m.clamp(-j.max_torque, j.max_torque);
        }
        model.thrusters.wrench(out_thrust, &mut out_tau[..nf]);
    }
}

/// The end of a controlled step: the last thrusts into `thrust_out`, and the actuator
/// energy since `e0` (the meter at the start).
pub(crate) fn controlled_end(
    model: &Model,
    cl: &dyn Controller,
    e0: &EnergyMeter,
    thrust_out: &mut [f64],
) -> Energy {
    let k = model.thrusters.len();
    thrust_out.copy_from_slice(&cl.actuators().0[..k]);
    let e1 = cl.energy();
    Energy {
        thrusters: e1.thruster_energy - e0.thruster_energy,
        joints: e1.joint_energy - e0.joint_energy,
    }
}

/// Actuator energy of one control step, J.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Energy {
    pub(crate) thrusters: f64,
    pub(crate) joints: f64,
}

impl Energy {
    pub(crate) fn of(meter: &EnergyMeter) -> Self {
        Self {
            thrusters: meter.thruster_energy,
            joints: meter.joint_energy,
        }
    }

    pub(crate) fn total(&self) -> f64 {
        self.thrusters + self.joints
    }
}

pub(crate) const INFO_TIP: usize = env::info_index("tip_error");

pub(crate) const INFO_ORIENTATION: usize = env::info_index("orientation_error");

pub(crate) const INFO_SUCCESS: usize = env::info_index("is_success");
pub(crate) const INFO_DIVERGED: usize = env::info_index("diverged");

/// Why a step may end an episode besides the task's own conditions.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Flags {
    /// The integration failed or went non-finite (the last finite state is kept).
    pub(crate) diverged: bool,
    /// A velocity beyond `max_speed`.
    pub(crate) speed_exceeded: bool,
}

/// Write the observation and info row of the environment's current state, which `w.state`
/// holds (every caller has just loaded or stored it); return the reward (with this step's
/// actuator `energy`).
pub(crate) fn observe(
    sh: &Shared<'_>,
    w: &mut Worker,
    env: &mut EnvMut<'_>,
    obs: &mut [f32],
    info: &mut [f64],
    energy: Energy,
    flags: Flags,
) -> f64 {
    let (cfg, nominal) = (sh.cfg, sh.nominal);
    debug_assert!(
        w.state.q.as_slice() == &*env.slots.q && w.state.zeta.as_slice() == &*env.slots.zeta
    );
    let model: &Model = &*env.model;
    let data = &mut w.stepper.data;
    let s = &w.state;
    let rot = s.attitude.to_rotation_matrix().into_inner();
    kinematics::update(model, data, &s.position, &rot, s.q.as_slice());
    let tip = kinematics::end_effector(model, data);
    let mut target = TipTarget::at_rest(&tip);
    env.slots.meta.line.sample(env.slots.meta.time, &mut target);
    let ep = target.position - tip.pos;
    let er = rotation_vector(&(target.rotation * tip.rot.transpose()));
    let twist = target.twist();
    let (cg, cb) = kinematics::centers(model, data);
    let d = cg - cb;
    // The observed CG–CB offset is the nominal model's (the payload is not observed);
    // the reward's J_p1 is the true one.
    let (cg0, cb0) = kinematics::centers(nominal, data);
    let d_obs = cg0 - cb0;
    let eta = s.eta_for(model);
    let (jp1, jp2, jp3) = env::index_terms(model, &d, s.q.as_slice(), eta[3], eta[4]);
    let joint_activation = model
        .joints
        .iter()
        .zip(s.q.iter())
        .map(|(j, q)| {
            let q_j = (2.0 * q - (j.upper + j.lower)) / (j.upper - j.lower);
            env::joint_activation(q_j, cfg.jl_buffer)
        })
        .fold(0.0, f64::max);
    let inputs = env::RewardInputs {
        track2: ep.norm_squared() + (cfg.orientation_scale * er.norm()).powi(2),
        energy: energy.total(),
        roll: eta[3],
        pitch: eta[4],
        joint_activation,
        jp1,
    };
    let terms = env::reward_terms(cfg, sh.power_scale, &inputs);
    let e6 = [ep.x, ep.y, ep.z, er.x, er.y, er.z];
    let nf = model.nfree_vehicle();
    let n = model.njoints();
    let mut at = 0;
    let mut put = |x: f64, noisy: bool, rng: &mut Pcg64Mcg| {
        let noise = if noisy && cfg.obs_noise > 0.0 {
            cfg.obs_noise * env::normal(rng)
        } else {
            0.0
        };
        obs[at] = ((x + noise) as f32).clamp(sh.obs_low[at], sh.obs_high[at]);
        at += 1;
    };
    let rng = &mut env.slots.meta.rng;
    for &i in &model.free_vehicle {
        put(eta[i], true, rng);
    }
    for k in 0..nf {
        put(s.zeta[k], true, rng);
    }
    for k in 0..n {
        put(s.q[k], true, rng);
    }
    for k in 0..n {
        put(s.zeta[nf + k], true, rng);
    }
    for &i in &model.free_vehicle {
        put(e6[i], false, rng);
    }
    for &i in &model.free_vehicle {
        put(twist[i], false, rng);
    }
    let phase = (env.slots.meta.time / env.slots.meta.line.end_time().max(1e-9)).clamp(0.0, 1.0);
    put(phase, false, rng);
    for k in 0..3 {
        put(d_obs[k], false, rng);
    }
    for a in env.slots.prev_action.iter() {
        put(*a, false, rng);
    }
    debug_assert_eq!(at, obs.len());
    let values = [
        ep.norm(),
        er.norm(),
        terms[0],
        terms[1],
        terms[2],
        terms[3],
        terms[4],
        energy.total(),
        energy.thrusters,
        energy.joints,
        jp1,
        jp2,
        jp3,
        eta[4],
        env.slots.meta.payload(),
        env.slots.meta.time,
        0.0,
        if flags.diverged { 1.0 } else { 0.0 },
        if flags.speed_exceeded { 1.0 } else { 0.0 },
    ];
    info.copy_from_slice(&values);
    terms.iter().sum()
}

/// The paper's controller's command at the environment's current state as a `torque`-mode
/// action row (thrusts over their limits, joint torques over theirs, in [−1, 1]); zeros
/// without a controller or when it fails.
pub(crate) fn controller_action(
    nominal: &Model,
    w: &mut Worker,
    env: &mut EnvMut<'_>,
    row: &mut [f32],
) {
    load(w, &env.slots);
    row.fill(0.0);
    let Some(cl) = env.slots.controller.as_mut() else {
        return;
    };
    if cl.control(nominal, &w.state).is_err() {
        return;
    }
    let model: &Model = &*env.model;
    let nf = model.nfree_vehicle();
    let (thrust, tau_applied) = cl.actuators();
    for (j, t) in model.thrusters.list.iter().enumerate() {
        let f = thrust[j];
        let a = if f >= 0.0 {
            f / t.max_thrust
        } else {
            -f / t.min_thrust
        };
        row[j] = a.clamp(-1.0, 1.0) as f32;
    }
    let k = model.thrusters.len();
    for (i, j) in model.joints.iter().enumerate() {
        row[k + i] = (tau_applied[nf + i] / j.max_torque).clamp(-1.0, 1.0) as f32;
    }
}
