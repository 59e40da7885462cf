//! A batch of N `UVMS-v0` environments, stored structure-of-arrays and stepped in parallel
//! with rayon. One call steps every environment; results go into caller-owned buffers.
//!
//! Determinism: environment `i` draws only from its own random stream (seeded by the
//! caller, Gymnasium-style `seed + i`), and its computation never reads another
//! environment, so its trajectory does not depend on the batch size or thread count.
//! A diverging environment (non-finite state, failed dynamics) is restored to its last
//! finite state, flagged `diverged` and terminated; the others go on.
//!
//! In the `residual` and `nullspace` action modes every environment carries the paper's
//! controller ([`ClosedLoop`]: redundancy resolution, reference, SMC), which runs as an
//! inner loop at `controller_dt` inside each control step; it plans and controls with the
//! nominal model (it does not know the payload).

use crate::control::redundancy::LimitBuffer;
use crate::control::smc::{K2Rule, PayloadBound, SmcConfig, SmcTuning};
use crate::control::trajectory::{rotation_vector, TimeScaling, TipTarget, TipTrajectory};
use crate::control::{ClosedLoop, Controller, LoopConfig};
use crate::dynamics::kinematics;
use crate::energy::EnergyMeter;
use crate::env::{self as task, ActionMode, TaskConfig, INFO_FIELDS};
use crate::error::{ControlError, TaskError};
use crate::integrate::{Integrator, State, Stepper};
use crate::model::Model;
use crate::paper::PaperSetup;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

/// What a batched step does with an environment whose episode ended (Gymnasium's
/// `AutoresetMode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Autoreset {
    /// The step after the end resets it (the action is ignored, reward 0).
    NextStep,
    /// It is reset in the same step; its last observation and info go to `final_*`.
    SameStep,
}

/// Number of info columns per environment (see [`INFO_FIELDS`]).
pub const NINFO: usize = INFO_FIELDS.len();

/// Per-environment bookkeeping (small, not numeric state).
#[derive(Clone, Debug)]
struct Meta {
    time: f64,
    steps: u64,
    line: TipTrajectory,
    rng: Pcg64Mcg,
    needs_reset: bool,
    payload: f64,
}

/// Read-only context of a step, shared by every environment.
struct Shared<'a> {
    cfg: &'a TaskConfig,
    /// The nominal model (no random payload or variation).
    base: &'a Model,
    autoreset: Autoreset,
    /// Observation bounds: every emitted observation is clipped into them.
    obs_low: &'a [f32],
    obs_high: &'a [f32],
    /// P_s of the energy term, W ([`TaskConfig::power_scale`] or the model's default).
    power_scale: f64,
}

/// A worker's scratch on its own cache lines (the threads write theirs constantly).
#[repr(align(128))]
struct Padded(Mutex<Worker>);

/// Per-thread scratch: stepping allocates nothing.
struct Worker {
    stepper: Stepper,
    state: State,
    backup: State,
    tau: Vec<f64>,
    thrust: Vec<f64>,
    tau_v: Vec<f64>,
    qdot0: Vec<f64>,
    /// The environment's action of the step before (clipped), for the null-space hold.
    last_action: Vec<f64>,
}

impl Worker {
    fn new(model: &Model) -> Self {
        Self {
            stepper: Stepper::new(model),
            state: State::zeros(model),
            backup: State::zeros(model),
            tau: vec![0.0; model.ndof()],
            thrust: vec![0.0; model.thrusters.len()],
            tau_v: vec![0.0; model.nfree_vehicle()],
            qdot0: vec![0.0; model.njoints()],
            last_action: vec![0.0; model.ndof().max(model.thrusters.len() + model.njoints())],
        }
    }
}

/// Mutable views of one environment's model and state slots in the batch arrays.
struct EnvMut<'a> {
    model: &'a mut Model,
    slots: Slots<'a>,
}

struct Slots<'a> {
    pos: &'a mut [f64],
    att: &'a mut [f64],
    q: &'a mut [f64],
    zeta: &'a mut [f64],
    prev_action: &'a mut [f64],
    thrust: &'a mut [f64],
    controller: &'a mut Option<Box<dyn Controller>>,
    meta: &'a mut Meta,
}

/// Batches smaller than this step on the calling thread (a pool hand-off costs more).
const SEQUENTIAL_BELOW: usize = 8;
/// A parallel step's threads claim runs of environments at run time, each a share
/// `1 / (CLAIM_SHARE * threads)` of those not yet claimed and at least `MIN_CLAIM`:
/// large runs first, small ones at the end, so the threads finish within a few
/// environments of each other.
const CLAIM_SHARE: usize = 2;
const MIN_CLAIM: usize = 4;

/// The per-environment arrays (structure of arrays).
struct Arrays {
    models: Vec<Model>,
    /// (N, 3) positions, (N, 4) attitude quaternions [w, x, y, z], (N, n) joints,
    /// (N, ndof) velocities, (N, action_dim) previous actions.
    pos: Vec<f64>,
    att: Vec<f64>,
    q: Vec<f64>,
    zeta: Vec<f64>,
    prev_action: Vec<f64>,
    /// (N, k) thrusts applied in the last step, N.
    thrust: Vec<f64>,
    /// The paper's controller per environment (controller modes only): its fixed-size
    /// form where the model's size is compiled ([`crate::control::fixed::compile`]). Boxed: a `None`
    /// slot is one word, so the torque-mode step does not stride over it.
    controllers: Vec<Option<Box<dyn Controller>>>,
    meta: Vec<Meta>,
}

impl Arrays {
    /// Parallel mutable views, one per environment (no allocation).
    fn views(
        &mut self,
        n: usize,
        nd: usize,
        na: usize,
        nt: usize,
    ) -> impl IndexedParallelIterator<Item = EnvMut<'_>> {
        (
            self.models.par_iter_mut(),
            self.pos.par_chunks_mut(3),
            self.att.par_chunks_mut(4),
            self.q.par_chunks_mut(n),
            self.zeta.par_chunks_mut(nd),
            self.prev_action.par_chunks_mut(na),
            self.thrust.par_chunks_mut(nt),
            self.controllers.par_iter_mut(),
            self.meta.par_iter_mut(),
        )
            .into_par_iter()
            .map(
                |(model, pos, att, q, zeta, prev_action, thrust, controller, meta)| EnvMut {
                    model,
                    slots: Slots {
                        pos,
                        att,
                        q,
                        zeta,
                        prev_action,
                        thrust,
                        controller,
                        meta,
                    },
                },
            )
    }
}

/// A contiguous run of environments: their slices of every array, their actions and
/// their output rows. One thread steps a chunk with one sequential loop.
struct Chunk<'a> {
    models: &'a mut [Model],
    pos: &'a mut [f64],
    att: &'a mut [f64],
    q: &'a mut [f64],
    zeta: &'a mut [f64],
    prev_action: &'a mut [f64],
    thrust: &'a mut [f64],
    controllers: &'a mut [Option<Box<dyn Controller>>],
    meta: &'a mut [Meta],
    actions: &'a [f32],
    out: StepBuffers<'a>,
}

impl<'a> Chunk<'a> {
    /// The first `k` environments and the rest (`dims` as in [`Chunk::step`]).
    fn split_at(self, k: usize, dims: (usize, usize, usize, usize, usize)) -> (Self, Self) {
        let (n, nd, na, nt, od) = dims;
        let k = k.min(self.models.len());
        let (models, models1) = self.models.split_at_mut(k);
        let (pos, pos1) = self.pos.split_at_mut(3 * k);
        let (att, att1) = self.att.split_at_mut(4 * k);
        let (q, q1) = self.q.split_at_mut(n * k);
        let (zeta, zeta1) = self.zeta.split_at_mut(nd * k);
        let (prev_action, prev_action1) = self.prev_action.split_at_mut(na * k);
        let (thrust, thrust1) = self.thrust.split_at_mut(nt * k);
        let (controllers, controllers1) = self.controllers.split_at_mut(k);
        let (meta, meta1) = self.meta.split_at_mut(k);
        let (actions, actions1) = self.actions.split_at(na * k);
        let (o0, o1) = self.out.split_at(k, od);
        let head = Chunk {
            models,
            pos,
            att,
            q,
            zeta,
            prev_action,
            thrust,
            controllers,
            meta,
            actions,
            out: o0,
        };
        let tail = Chunk {
            models: models1,
            pos: pos1,
            att: att1,
            q: q1,
            zeta: zeta1,
            prev_action: prev_action1,
            thrust: thrust1,
            controllers: controllers1,
            meta: meta1,
            actions: actions1,
            out: o1,
        };
        (head, tail)
    }

    fn len(&self) -> usize {
        self.models.len()
    }

    /// Step every environment of the chunk with worker scratch `w`.
    fn step(self, sh: &Shared<'_>, w: &mut Worker, dims: (usize, usize, usize, usize, usize)) {
        let (n, nd, na, nt, od) = dims;
        let envs = self
            .models
            .iter_mut()
            .zip(self.pos.chunks_mut(3))
            .zip(self.att.chunks_mut(4))
            .zip(self.q.chunks_mut(n))
            .zip(self.zeta.chunks_mut(nd))
            .zip(self.prev_action.chunks_mut(na))
            .zip(self.thrust.chunks_mut(nt))
            .zip(self.controllers.iter_mut())
            .zip(self.meta.iter_mut());
        let o = self.out;
        let rows = o
            .obs
            .chunks_mut(od)
            .zip(o.reward.iter_mut())
            .zip(o.terminated.iter_mut())
            .zip(o.truncated.iter_mut())
            .zip(o.info.chunks_mut(NINFO))
            .zip(o.final_obs.chunks_mut(od))
            .zip(o.final_info.chunks_mut(NINFO))
            .zip(o.ended.iter_mut());
        for ((env, act), row) in envs.zip(self.actions.chunks(na)).zip(rows) {
            let ((((((((model, pos), att), q), zeta), prev_action), thrust), controller), meta) =
                env;
            let mut env = EnvMut {
                model,
                slots: Slots {
                    pos,
                    att,
                    q,
                    zeta,
                    prev_action,
                    thrust,
                    controller,
                    meta,
                },
            };
            let (
                ((((((obs, reward), terminated), truncated), info), final_obs), final_info),
                ended,
            ) = row;
            let mut row = RowOut {
                obs,
                reward,
                terminated,
                truncated,
                info,
                final_obs,
                final_info,
                ended,
            };
            step_env(sh, w, &mut env, act, &mut row);
        }
    }
}

/// Output rows of one environment.
struct RowOut<'a> {
    obs: &'a mut [f32],
    reward: &'a mut f64,
    terminated: &'a mut bool,
    truncated: &'a mut bool,
    info: &'a mut [f64],
    final_obs: &'a mut [f32],
    final_info: &'a mut [f64],
    ended: &'a mut bool,
}

impl<'a> StepBuffers<'a> {
    /// The rows of the first `k` environments and the rest (`od` = obs_dim).
    fn split_at(self, k: usize, od: usize) -> (Self, Self) {
        let (obs, obs1) = self.obs.split_at_mut(od * k);
        let (reward, reward1) = self.reward.split_at_mut(k);
        let (terminated, terminated1) = self.terminated.split_at_mut(k);
        let (truncated, truncated1) = self.truncated.split_at_mut(k);
        let (info, info1) = self.info.split_at_mut(NINFO * k);
        let (final_obs, final_obs1) = self.final_obs.split_at_mut(od * k);
        let (final_info, final_info1) = self.final_info.split_at_mut(NINFO * k);
        let (ended, ended1) = self.ended.split_at_mut(k);
        (
            StepBuffers {
                obs,
                reward,
                terminated,
                truncated,
                info,
                final_obs,
                final_info,
                ended,
            },
            StepBuffers {
                obs: obs1,
                reward: reward1,
                terminated: terminated1,
                truncated: truncated1,
                info: info1,
                final_obs: final_obs1,
                final_info: final_info1,
                ended: ended1,
            },
        )
    }
}

/// Caller-owned output buffers of a batched step (row-major, one row per environment).
pub struct StepBuffers<'a> {
    /// (N, obs_dim) observations.
    pub obs: &'a mut [f32],
    /// (N,) rewards.
    pub reward: &'a mut [f64],
    /// (N,) termination and truncation flags.
    pub terminated: &'a mut [bool],
    pub truncated: &'a mut [bool],
    /// (N, NINFO) info columns.
    pub info: &'a mut [f64],
    /// SAME_STEP: (N, obs_dim) and (N, NINFO) of environments that ended this step,
    /// flagged in `ended` (N,). Untouched in NEXT_STEP mode.
    pub final_obs: &'a mut [f32],
    pub final_info: &'a mut [f64],
    pub ended: &'a mut [bool],
}

/// N environments of one model.
pub struct Batch {
    cfg: TaskConfig,
    autoreset: Autoreset,
    base: Model,
    arrays: Arrays,
    workers: Vec<Padded>,
    pool: rayon::ThreadPool,
    /// Parallel steps started (the workers' keep-warm spin watches it), and when the last
    /// one ended.
    epoch: Arc<AtomicUsize>,
    last_step_end: Option<std::time::Instant>,
    obs_dim: usize,
    action_dim: usize,
    obs_low: Vec<f32>,
    obs_high: Vec<f32>,
    power_scale: f64,
}

impl Batch {
    /// A batch of `num_envs` environments of `model` (its payload is the base on which the
    /// random payload is added), `num_threads` workers (0 = all cores).
    pub fn new(
        model: Model,
        cfg: TaskConfig,
        num_envs: usize,
        num_threads: usize,
        autoreset: Autoreset,
    ) -> Result<Batch, TaskError> {
        cfg.validate()?;
        if num_envs == 0 {
            return Err(TaskError::invalid("num_envs", "expected an integer >= 1"));
        }
        if model.njoints() == 0 || model.thrusters.is_empty() {
            return Err(TaskError::Model {
                model: model.spec.name.clone(),
                message: "the task needs an arm and thrusters".into(),
            });
        }

        let threads = if num_threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            num_threads
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| TaskError::invalid("num_threads", e.to_string()))?;
        let (n, nd) = (model.njoints(), model.ndof());
        let action_dim = cfg.action_dim(&model);
        let controllers = if cfg.uses_controller() {
            let c = controller(&model, &cfg).map_err(TaskError::Controller)?;
            vec![Some(c); num_envs]
        } else {
            vec![None; num_envs]
        };
        let obs_dim = task::obs_layout(&model, action_dim)
            .last()
            .map_or(0, |(_, at, len)| at + len);
        let (obs_low, obs_high) = task::obs_bounds(&model, &cfg, action_dim);
        let power_scale = cfg
            .power_scale
            .unwrap_or_else(|| task::default_power_scale(&model));
        let meta = Meta {
            time: 0.0,
            steps: 0,
            line: TipTrajectory::hold(crate::spatial::Pose::identity()),
            rng: Pcg64Mcg::seed_from_u64(0),
            needs_reset: true,
            payload: 0.0,
        };
        let mut meta = vec![meta; num_envs];
        for (i, m) in meta.iter_mut().enumerate() {
            m.rng = Pcg64Mcg::seed_from_u64(i as u64);
        }
        Ok(Batch {
            // Each worker's scratch is built on its own thread: its heap blocks come from
            // that thread's allocator arena, away from the other workers' (no false sharing).
            // The last scratch is the calling thread's (it steps chunks too).
            workers: {
                let mut w = pool.broadcast(|_| Padded(Mutex::new(Worker::new(&model))));
                w.push(Padded(Mutex::new(Worker::new(&model))));
                w
            },
            arrays: Arrays {
                models: vec![model.clone(); num_envs],
                pos: vec![0.0; 3 * num_envs],
                att: [1.0, 0.0, 0.0, 0.0].repeat(num_envs),
                q: vec![0.0; n * num_envs],
                zeta: vec![0.0; nd * num_envs],
                prev_action: vec![0.0; action_dim * num_envs],
                thrust: vec![0.0; model.thrusters.len() * num_envs],
                controllers,
                meta,
            },
            base: model,
            cfg,
            autoreset,
            pool,
            epoch: Arc::new(AtomicUsize::new(0)),
            last_step_end: None,
            obs_dim,
            action_dim,
            obs_low,
            obs_high,
            power_scale,
        })
    }

    pub fn num_envs(&self) -> usize {
        self.arrays.meta.len()
    }
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }
    pub fn num_threads(&self) -> usize {
        self.pool.current_num_threads()
    }
    pub fn config(&self) -> &TaskConfig {
        &self.cfg
    }
    pub fn model(&self) -> &Model {
        &self.base
    }
    pub fn autoreset(&self) -> Autoreset {
        self.autoreset
    }
    /// P_s of the reward's energy term, W.
    pub fn power_scale(&self) -> f64 {
        self.power_scale
    }

    /// The state of environment `i`: (η (6), q (n), ζ (ndof), time s, tip line).
    pub fn env_state(&self, i: usize) -> (State, f64, TipTrajectory) {
        let (n, nd) = (self.base.njoints(), self.base.ndof());
        let ar = &self.arrays;
        let a = &ar.att[4 * i..4 * i + 4];
        let s = State {
            position: Vector3::from_column_slice(&ar.pos[3 * i..3 * i + 3]),
            attitude: UnitQuaternion::new_unchecked(Quaternion::new(a[0], a[1], a[2], a[3])),
            q: nalgebra::DVector::from_column_slice(&ar.q[n * i..n * (i + 1)]),
            zeta: nalgebra::DVector::from_column_slice(&ar.zeta[nd * i..nd * (i + 1)]),
        };
        (s, ar.meta[i].time, ar.meta[i].line)
    }

    /// Thrusts (N) applied to environment `i` in its last step.
    pub fn env_thrust(&self, i: usize) -> &[f64] {
        let k = self.base.thrusters.len();
        &self.arrays.thrust[k * i..k * (i + 1)]
    }

    /// The random payload mass (kg) of environment `i`'s episode.
    pub fn env_payload(&self, i: usize) -> f64 {
        self.arrays.meta[i].payload
    }

    /// The per-environment model of `i` (with its payload and variation).
    pub fn env_model(&self, i: usize) -> &Model {
        &self.arrays.models[i]
    }

    /// Reset the environments selected by `mask` (all when `None`), first reseeding those
    /// with `Some` seed. Writes their observation and info rows; other rows are untouched.
    pub fn reset(
        &mut self,
        seeds: &[Option<u64>],
        mask: Option<&[bool]>,
        obs: &mut [f32],
        info: &mut [f64],
    ) -> Result<(), TaskError> {
        let n = self.num_envs();
        if !seeds.is_empty() && seeds.len() != n {
            return Err(TaskError::invalid(
                "seed",
                format!("expected {n} seeds, got {}", seeds.len()),
            ));
        }
        if mask.is_some_and(|m| m.len() != n) {
            return Err(TaskError::invalid(
                "reset_mask",
                format!("expected shape ({n},)"),
            ));
        }
        if obs.len() != n * self.obs_dim || info.len() != n * NINFO {
            return Err(TaskError::invalid(
                "reset buffers",
                format!("expected ({n}, {}) and ({n}, {NINFO})", self.obs_dim),
            ));
        }
        let sh = Shared {
            cfg: &self.cfg,
            base: &self.base,
            autoreset: self.autoreset,
            obs_low: &self.obs_low,
            obs_high: &self.obs_high,
            power_scale: self.power_scale,
        };
        let workers = &self.workers;
        let od = self.obs_dim;
        let (n, nd, na) = (self.base.njoints(), self.base.ndof(), self.action_dim);
        let envs = self.arrays.views(n, nd, na, self.base.thrusters.len());
        // Release workers still spinning after a step.
        self.epoch.fetch_add(1, Ordering::AcqRel);
        let pool = &self.pool;
        self.pool.install(|| {
            envs.into_par_iter()
                .zip(obs.par_chunks_mut(od))
                .zip(info.par_chunks_mut(NINFO))
                .enumerate()
                .for_each(|(i, ((mut env, obs), info))| {
                    if mask.is_some_and(|m| !m[i]) {
                        return;
                    }
                    if let Some(Some(s)) = seeds.get(i) {
                        env.slots.meta.rng = Pcg64Mcg::seed_from_u64(*s);
                    }
                    let mut w = lock(workers, pool.current_thread_index());
                    reset_env(sh.cfg, sh.base, &mut w, &mut env);
                    observe(
                        &sh,
                        &mut w,
                        &mut env,
                        obs,
                        info,
                        Energy::default(),
                        Flags::default(),
                    );
                });
        });
        Ok(())
    }

    /// Step every environment with `actions` ((N, action_dim), row-major, in [−1, 1];
    /// values outside are clipped). Fails, changing nothing, on a wrong size or a
    /// non-finite action.
    pub fn step(&mut self, actions: &[f32], out: StepBuffers<'_>) -> Result<(), TaskError> {
        let (n, na, od) = (self.num_envs(), self.action_dim, self.obs_dim);
        if actions.len() != n * na {
            return Err(TaskError::invalid(
                "actions",
                format!(
                    "expected {} values ({n} x {na}), got {}",
                    n * na,
                    actions.len()
                ),
            ));
        }
        if let Some(k) = actions.iter().position(|a| !a.is_finite()) {
            return Err(TaskError::invalid(
                "actions",
                format!(
                    "element [{}, {}] is {} (actions must be finite)",
                    k / na,
                    k % na,
                    actions[k]
                ),
            ));
        }
        if out.obs.len() != n * od
            || out.reward.len() != n
            || out.terminated.len() != n
            || out.truncated.len() != n
            || out.info.len() != n * NINFO
            || out.final_obs.len() != n * od
            || out.final_info.len() != n * NINFO
            || out.ended.len() != n
        {
            return Err(TaskError::invalid(
                "step buffers",
                format!("expected ({n}, {od}), ({n},) and ({n}, {NINFO}) buffers"),
            ));
        }
        let sh = Shared {
            cfg: &self.cfg,
            base: &self.base,
            autoreset: self.autoreset,
            obs_low: &self.obs_low,
            obs_high: &self.obs_high,
            power_scale: self.power_scale,
        };
        let workers = &self.workers;
        let (nj, nd, nt) = (
            self.base.njoints(),
            self.base.ndof(),
            self.base.thrusters.len(),
        );
        let dims = (nj, nd, na, nt, od);
        let a = &mut self.arrays;
        let whole = Chunk {
            models: &mut a.models,
            pos: &mut a.pos,
            att: &mut a.att,
            q: &mut a.q,
            zeta: &mut a.zeta,
            prev_action: &mut a.prev_action,
            thrust: &mut a.thrust,
            controllers: &mut a.controllers,
            meta: &mut a.meta,
            actions,
            out,
        };
        if self.pool.current_num_threads() == 1 || n < SEQUENTIAL_BELOW {
            // One chunk on the calling thread: no hand-off latency (results are identical).
            let mut w = workers[0].0.lock().unwrap_or_else(|e| e.into_inner());
            whole.step(&sh, &mut w, dims);
            return Ok(());
        }
        // The calling thread and `nw - 1` pool workers claim contiguous runs of
        // environments and step each by the same sequential loop; the caller claims from
        // the front, the workers from the back, so that an environment is usually stepped
        // by the same thread (and its data stays in that core's cache) from step to step.
        // Runs shrink as the unclaimed middle does (guided scheduling), so no thread waits
        // long for another's last run. The caller works instead of sleeping, and the
        // workers are kept awake between steps (`keep_warm`): waking a sleeping thread
        // costs 0.1-1 ms on a virtual machine.
        let nw = self.pool.current_num_threads();
        let unclaimed = Mutex::new(Some(whole));
        let finished = AtomicUsize::new(0);
        let pool = &self.pool;
        let run = |from_front: bool| loop {
            let claimed = {
                let mut g = unclaimed.lock().unwrap_or_else(|e| e.into_inner());
                let Some(rest) = g.take() else { break };
                let len = rest.len();
                let k = (len / (CLAIM_SHARE * nw)).max(MIN_CLAIM).min(len);
                let (mine, left) = if from_front {
                    rest.split_at(k, dims)
                } else {
                    let (left, mine) = rest.split_at(len - k, dims);
                    (mine, left)
                };
                *g = (left.len() > 0).then_some(left);
                mine
            };
            // Counted even if the run panics, so that the caller's wait below ends and
            // the scope passes the panic on (instead of spinning forever).
            let _done = Finished(&finished, claimed.len());
            let mut w = lock(workers, pool.current_thread_index());
            claimed.step(&sh, &mut w, dims);
        };
        let gap = self
            .last_step_end
            .map_or(std::time::Duration::MAX, |t| t.elapsed());
        let epoch_counter = &self.epoch;
        let mut epoch = 0;
        self.pool.in_place_scope(|scope| {
            for _ in 1..nw {
                scope.spawn(|_| run(false));
            }
            // Release the workers spinning in `keep_warm` only now that their jobs are
            // queued: they find them at once instead of going to sleep in between.
            epoch = epoch_counter.fetch_add(1, Ordering::AcqRel) + 1;
            run(true);
            // Wait for the workers' last runs here, awake, rather than asleep in the
            // scope's latch.
            while finished.load(Ordering::Acquire) < n {
                std::hint::spin_loop();
            }
        });
        // Keep the workers awake only for a driver that calls again soon: the gap before
        // this step predicts the next one (a policy update between steps would only be
        // slowed by spinning workers).
        let now = std::time::Instant::now();
        if gap < KEEP_WARM {
            for _ in 1..nw {
                let counter = Arc::clone(&self.epoch);
                self.pool.spawn(move || keep_warm(&counter, epoch));
            }
        }
        self.last_step_end = Some(now);
        Ok(())
    }
}

/// How long a pool worker stays awake after a parallel step, waiting for the next one, when
/// the driver called this step sooner than that after the last one.
const KEEP_WARM: std::time::Duration = std::time::Duration::from_micros(500);

/// Spin until the batch's step counter moves past `epoch` (the next step has started) or
/// [`KEEP_WARM`] has passed.
fn keep_warm(counter: &AtomicUsize, epoch: usize) {
    let start = std::time::Instant::now();
    while counter.load(Ordering::Acquire) == epoch && start.elapsed() < KEEP_WARM {
        std::hint::spin_loop();
    }
}

impl Batch {
    /// The paper's controller's command at every environment's current state as `torque`
    /// mode actions ((N, action_dim) row-major, in [−1, 1]): thrusts over their limits and
    /// joint torques over theirs. Needs the controller (`controller` or a controller mode).
    pub fn controller_actions(&mut self, out: &mut [f32]) -> Result<(), TaskError> {
        let (n, na) = (self.num_envs(), self.action_dim);
        if self.cfg.action_mode != ActionMode::Torque {
            return Err(TaskError::ControllerMode);
        }
        if !self.cfg.controller {
            return Err(TaskError::NeedsController);
        }
        if out.len() != n * na {
            return Err(TaskError::invalid(
                "out",
                format!("expected {} values", n * na),
            ));
        }
        let workers = &self.workers;
        let base = &self.base;
        let (nj, nd, nt) = (base.njoints(), base.ndof(), base.thrusters.len());
        let envs = self.arrays.views(nj, nd, na, nt);
        self.epoch.fetch_add(1, Ordering::AcqRel);
        let pool = &self.pool;
        self.pool.install(|| {
            envs.zip(out.par_chunks_mut(na)).for_each(|(env, row)| {
                let mut w = lock(workers, pool.current_thread_index());
                load(&mut w, &env.slots);
                row.fill(0.0);
                let Some(cl) = env.slots.controller.as_mut() else {
                    return;
                };
                if cl.control(base, &w.state).is_err() {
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
            });
        });
        Ok(())
    }

    /// Step the batch `steps` times with zero actions entirely in Rust (buffers allocated
    /// once here); returns the seconds spent stepping. The "Rust alone" throughput figure.
    pub fn bench(&mut self, steps: usize) -> f64 {
        let (n, od, na) = (self.num_envs(), self.obs_dim, self.action_dim);
        let actions = vec![0.0f32; n * na];
        let (mut obs, mut fobs) = (vec![0.0f32; n * od], vec![0.0f32; n * od]);
        let (mut info, mut finfo) = (vec![0.0; n * NINFO], vec![0.0; n * NINFO]);
        let mut reward = vec![0.0; n];
        let (mut te, mut tr, mut ended) = (vec![false; n], vec![false; n], vec![false; n]);
        let t0 = std::time::Instant::now();
        for _ in 0..steps {
            let bufs = StepBuffers {
                obs: &mut obs,
                reward: &mut reward,
                terminated: &mut te,
                truncated: &mut tr,
                info: &mut info,
                final_obs: &mut fobs,
                final_info: &mut finfo,
                ended: &mut ended,
            };
            self.step(&actions, bufs)
                .expect("buffers sized for this batch");
        }
        t0.elapsed().as_secs_f64()
    }
}

/// This thread's scratch (each rayon worker has its own; uncontended): `index` is the
/// thread's index in the batch's pool (`ThreadPool::current_thread_index`), `None` for the
/// calling thread, which has the last slot.
fn lock(workers: &[Padded], index: Option<usize>) -> std::sync::MutexGuard<'_, Worker> {
    let i = index.unwrap_or(workers.len() - 1) % workers.len();
    workers[i].0.lock().unwrap_or_else(|e| e.into_inner())
}

/// Counts a claimed run of environments (its length) as finished when dropped (also on a
/// panic).
struct Finished<'a>(&'a AtomicUsize, usize);

impl Drop for Finished<'_> {
    fn drop(&mut self) {
        self.0.fetch_add(self.1, Ordering::AcqRel);
    }
}

fn load(w: &mut Worker, env: &Slots<'_>) {
    w.state.position = Vector3::from_column_slice(env.pos);
    let a = &env.att;
    w.state.attitude = UnitQuaternion::new_unchecked(Quaternion::new(a[0], a[1], a[2], a[3]));
    w.state.q.copy_from_slice(env.q);
    w.state.zeta.copy_from_slice(env.zeta);
}

fn store(w: &Worker, env: &mut Slots<'_>) {
    env.pos.copy_from_slice(w.state.position.as_slice());
    let c = w.state.attitude.quaternion();
    env.att.copy_from_slice(&[c.w, c.i, c.j, c.k]);
    env.q.copy_from_slice(w.state.q.as_slice());
    env.zeta.copy_from_slice(w.state.zeta.as_slice());
}

/// New episode: draw, vary the model, start level at rest at the origin, build the line.
fn reset_env(cfg: &TaskConfig, base: &Model, w: &mut Worker, env: &mut EnvMut<'_>) {
    let draw = task::draw_episode(cfg, base, &mut env.slots.meta.rng, env.slots.q);
    env.model.apply_variation(base, &draw.variation);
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
    env.slots.meta.payload = draw.variation.payload_mass;
    env.slots.meta.needs_reset = false;
    if let Some(cl) = env.slots.controller.as_mut() {
        // A new episode: no null-space action yet (γ of the last episode must not leak).
        w.tau.fill(0.0);
        cl.set_gamma(&w.tau);
        // The reference starts at the plant's start (at rest); a failure here can only come
        // from a degenerate model and leaves the controller idle (its output zero).
        if cl.reset(base, &w.state, &env.slots.meta.line, 0.0).is_err() {
            cl.actuators_mut().1.fill(0.0);
        }
    }
}

/// The paper's controller for the batch: the index `controller_index` (default the
/// proposed one, Eq. 23) with the paper reproduction's weights and gains (`PaperSetup`)
/// plus the joint-limit buffer of the task, K2 from Eq. 34 for the largest payload
/// of the task, at `controller_dt` (the default tuning; scaled by
/// `SmcTuning::for_control_period` when `controller_dt` > 2 ms) — or, in `torque` mode with
/// `controller`, at the control period itself.
fn controller(model: &Model, cfg: &TaskConfig) -> Result<Box<dyn Controller>, ControlError> {
    let cl = controller_loop(model, cfg)?;
    let nominal = model.with_payload(0.0, 0.0)?;
    Ok(crate::control::fixed::compile(cl, &nominal))
}

/// The general (dynamic-size) form of the batch's controller for `model` and `cfg`, which
/// the batch compiles to its fixed-size form where it can (the tests' reference).
pub fn controller_loop(model: &Model, cfg: &TaskConfig) -> Result<ClosedLoop, ControlError> {
    let nominal = model.with_payload(0.0, 0.0)?;
    let setup = PaperSetup::new(&nominal);
    let dt = if cfg.action_mode == ActionMode::Torque {
        cfg.control_dt
    } else {
        cfg.controller_dt
    };
    let bound = PayloadBound {
        mass: cfg.payload_range[1],
        volume: 0.0,
    };
    let smc = SmcConfig::from_tuning(
        &nominal,
        &SmcTuning::for_control_period(dt),
        K2Rule::Eq34Componentwise,
        bound,
    )?;
    let loop_config = LoopConfig {
        control_dt: dt,
        physics_substeps: cfg.controller_substeps,
        integrator: Integrator::Rk4,
    };
    let mut resolver = setup.resolver(&nominal, cfg.controller_index);
    if resolver.kappa > 0.0 {
        resolver.weights.limit_buffer = LimitBuffer {
            start: cfg.limit_buffer_start,
            weight: cfg.limit_buffer_weight,
        };
    }
    let mut cl = ClosedLoop::new(model, &nominal, resolver, smc, loop_config)?;
    // The batch reports no σ_min: skip its eigen-decomposition where the damping does not
    // need it (the same ζ_d; 1.7x the controller modes' steps/s).
    cl.reference.resolver.sigma_min_always = false;
    Ok(cl)
}

/// Scale a clipped action in [−1, 1] to thrusts (N) and joint torques (N·m).
fn scale_action(model: &Model, act: &[f32], thrust: &mut [f64], tau_m: &mut [f64]) {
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

fn step_env(
    sh: &Shared<'_>,
    w: &mut Worker,
    env: &mut EnvMut<'_>,
    act: &[f32],
    row: &mut RowOut<'_>,
) {
    let cfg = sh.cfg;
    *row.ended = false;
    if env.slots.meta.needs_reset {
        reset_env(cfg, sh.base, w, env);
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
        *row.terminated = false;
        *row.truncated = false;
        return;
    }
    load(w, &env.slots);
    let na = env.slots.prev_action.len();
    w.last_action[..na].copy_from_slice(env.slots.prev_action);
    for (p, a) in env.slots.prev_action.iter_mut().zip(act) {
        *p = (*a as f64).clamp(-1.0, 1.0);
    }
    w.backup.copy_from(&w.state);
    let model: &Model = &*env.model;
    let line = env.slots.meta.line;
    let (integrated, energy) = match env.slots.controller.as_mut() {
        Some(cl) if cfg.action_mode != ActionMode::Torque => {
            controlled_step(sh, w, model, cl.as_mut(), &line, act, env.slots.thrust)
        }
        cl => {
            let r = torque_step(cfg, w, model, act, env.slots.thrust);
            if let (Some(cl), true) = (cl, r.0) {
                // Keep the SMC policy's reference in step with the plant.
                let _ = cl.advance_reference(sh.base, &line, cfg.control_dt);
            }
            r
        }
    };
    // A numerical failure keeps the last finite state; a speed beyond the limit is real
    // motion: the state is kept and the episode ends.
    let integrated = integrated && w.state.is_finite();
    let flags = Flags {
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
    let reward = observe(sh, w, env, row.obs, row.info, energy, flags);
    *row.reward = reward;
    let tip_error = row.info[INFO_TIP];
    let joints_out = env
        .slots
        .q
        .iter()
        .zip(sh.base.joints.iter())
        .any(|(q, j)| *q < j.lower || *q > j.upper);
    *row.terminated =
        flags.diverged || flags.speed_exceeded || tip_error > cfg.max_tip_error || joints_out;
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
                reset_env(cfg, sh.base, w, env);
                observe(
                    sh,
                    w,
                    env,
                    row.obs,
                    row.info,
                    Energy::default(),
                    Flags::default(),
                );
            }
        }
    }
}

/// `torque` mode: the action is the actuator command, held for the control step. Returns
/// (integrated, actuator energy).
fn torque_step(
    cfg: &TaskConfig,
    w: &mut Worker,
    model: &Model,
    act: &[f32],
    thrust_out: &mut [f64],
) -> (bool, Energy) {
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
    (ok, Energy::of(&meter))
}

/// `residual` / `nullspace` modes: the paper's controller runs `inner_steps` periods of
/// `controller_dt`; the residual action is added to its thrusts and torques (then each is
/// clipped to its limit), the null-space action is its external γ. Returns (integrated,
/// actuator energy).
fn controlled_step(
    sh: &Shared<'_>,
    w: &mut Worker,
    model: &Model,
    cl: &mut dyn Controller,
    line: &TipTrajectory,
    act: &[f32],
    thrust_out: &mut [f64],
) -> (bool, Energy) {
    let cfg = sh.cfg;
    let nf = model.nfree_vehicle();
    let k = model.thrusters.len();
    let e0 = *cl.energy();
    let mut ok = true;
    if cfg.action_mode == ActionMode::Residual {
        // The residual in actuator units, the same for every period of the step.
        let Worker { thrust, tau, .. } = w;
        scale_action(model, act, thrust, &mut tau[nf..]);
    }
    let inner = cfg.inner_steps();
    for period in 0..inner {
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
        if cl.control(sh.base, &w.state).is_err() {
            ok = false;
            break;
        }
        if cfg.action_mode == ActionMode::Residual {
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
        if cl.advance(model, sh.base, &mut w.state, line).is_err() {
            ok = false;
            break;
        }
    }
    thrust_out.copy_from_slice(&cl.actuators().0[..k]);
    let e1 = cl.energy();
    let energy = Energy {
        thrusters: e1.thruster_energy - e0.thruster_energy,
        joints: e1.joint_energy - e0.joint_energy,
    };
    (ok, energy)
}

/// Actuator energy of one control step, J.
#[derive(Clone, Copy, Debug, Default)]
struct Energy {
    thrusters: f64,
    joints: f64,
}

impl Energy {
    fn of(meter: &EnergyMeter) -> Self {
        Self {
            thrusters: meter.thruster_energy,
            joints: meter.joint_energy,
        }
    }

    fn total(&self) -> f64 {
        self.thrusters + self.joints
    }
}

const INFO_TIP: usize = task::info_index("tip_error");
const INFO_ORIENTATION: usize = task::info_index("orientation_error");
const INFO_SUCCESS: usize = task::info_index("is_success");

/// Why a step may end an episode besides the task's own conditions.
#[derive(Clone, Copy, Debug, Default)]
struct Flags {
    /// The integration failed or went non-finite (the last finite state is kept).
    diverged: bool,
    /// A velocity beyond `max_speed`.
    speed_exceeded: bool,
}

/// Write the observation and info row of the environment's current state, which `w.state`
/// holds (every caller has just loaded or stored it); return the reward (with this step's
/// actuator `energy`).
fn observe(
    sh: &Shared<'_>,
    w: &mut Worker,
    env: &mut EnvMut<'_>,
    obs: &mut [f32],
    info: &mut [f64],
    energy: Energy,
    flags: Flags,
) -> f64 {
    let (cfg, nominal) = (sh.cfg, sh.base);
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
    let (jp1, jp2, jp3) = task::index_terms(model, &d, s.q.as_slice(), eta[3], eta[4]);
    let joint_activation = model
        .joints
        .iter()
        .zip(s.q.iter())
        .map(|(j, q)| {
            let q_j = (2.0 * q - (j.upper + j.lower)) / (j.upper - j.lower);
            task::joint_activation(q_j, cfg.jl_buffer)
        })
        .fold(0.0, f64::max);
    let inputs = task::RewardInputs {
        track2: ep.norm_squared() + (cfg.orientation_scale * er.norm()).powi(2),
        energy: energy.total(),
        roll: eta[3],
        pitch: eta[4],
        joint_activation,
        jp1,
    };
    let terms = task::reward_terms(cfg, sh.power_scale, &inputs);
    let e6 = [ep.x, ep.y, ep.z, er.x, er.y, er.z];
    let nf = model.nfree_vehicle();
    let n = model.njoints();
    let mut at = 0;
    let mut put = |x: f64, noisy: bool, rng: &mut Pcg64Mcg| {
        let noise = if noisy && cfg.obs_noise > 0.0 {
            cfg.obs_noise * task::normal(rng)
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
        env.slots.meta.payload,
        env.slots.meta.time,
        0.0,
        if flags.diverged { 1.0 } else { 0.0 },
        if flags.speed_exceeded { 1.0 } else { 0.0 },
    ];
    info.copy_from_slice(&values);
    terms.iter().sum()
}
