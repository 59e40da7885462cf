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
//! controller ([`ClosedLoop`](crate::control::ClosedLoop): redundancy resolution, reference, SMC), which runs as an
//! inner loop at `controller_dt` inside each control step; it plans and controls with the
//! nominal model (it does not know the payload).

use crate::control::trajectory::TipTrajectory;
use crate::env::{self, ActionMode, TaskConfig};
use crate::error::TaskError;
use crate::integrate::State;
use crate::model::Model;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

mod par;
mod schedule;
mod storage;
use crate::env::step::*;
#[allow(unused_imports)]
use par::{IndexedParallelIterator, SliceMut};
use schedule::*;
use storage::*;

pub use crate::env::{Autoreset, NINFO};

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
    nominal: Model,
    arrays: Arrays,
    /// The threads and their scratch.
    sched: Scheduler,
    obs_dim: usize,
    action_dim: usize,
    obs_low: Vec<f32>,
    obs_high: Vec<f32>,
    power_scale: f64,
    /// Whether the plant steps run in lane groups where they can ([`Batch::set_lanes`]).
    lanes: bool,
    /// Whether the model's environments can run in lane groups at all (planar, in still
    /// water: the workers then have lane scratch).
    lanes_apply: bool,
    lane_groups: std::sync::atomic::AtomicU64,
}

/// A saved copy of a batch's state ([`Batch::state`]): every environment's physics,
/// model variation, controller (reference, caches), RNG stream and episode bookkeeping.
/// [`BatchState::to_bytes`] encodes it for another process ([`Batch::state_from_bytes`]).
#[derive(Clone)]
pub struct BatchState {
    arrays: Arrays,
    header: StateHeader,
}

/// What a state must match to be restored into a batch: the nominal model's description,
/// the task settings, the sizes and the action mode.
#[derive(Clone, PartialEq, serde::Serialize, serde::Deserialize)]
struct StateHeader {
    /// The nominal model's name and exact description (`to_toml`).
    model: String,
    model_toml: String,
    /// The task settings, as their `Debug` text (shortest round-trip floats).
    task: String,
    /// (num_envs, obs_dim, action_dim), the action mode and the autoreset mode.
    dims: (usize, usize, usize),
    mode: ActionMode,
    autoreset: Autoreset,
}

/// The encoded form of a [`BatchState`] (postcard): the arrays as they are, each
/// environment's model as its variation of the nominal one, each controller as its own
/// bytes ([`crate::control::Controller::save`]).
#[derive(serde::Serialize, serde::Deserialize)]
struct EncodedState {
    format: u32,
    header: StateHeader,
    pos: Vec<f64>,
    att: Vec<f64>,
    q: Vec<f64>,
    zeta: Vec<f64>,
    prev_action: Vec<f64>,
    thrust: Vec<f64>,
    meta: Vec<Meta>,
    controllers: Vec<Option<Vec<u8>>>,
}

/// The version of [`EncodedState`]'s layout; bytes of another version are refused.
/// 2: the fixed-size loop's task kinematics carry whether they need the attitude terms.
/// 3: a line trajectory carries its turn's Rodrigues terms.
/// 4: the in-plane backend carries one centre point and weight per body.
const STATE_FORMAT: u32 = 4;
/// The first bytes of an encoded state; then the FNV-1a hash of the body (8 bytes, little
/// endian), then the body.
const STATE_MAGIC: &[u8; 8] = b"uvmsstat";

/// `value`'s `Debug` text with every floating-point number and every `true`/`false`
/// replaced by `#`: what must not differ between a controller built for a batch and one
/// loaded from a state (integers: sizes, indices, counts; the shape of every field).
fn structure(value: &dyn std::fmt::Debug) -> String {
    let text = format!("{value:?}");
    let mut out = String::with_capacity(text.len());
    let mut token = String::new();
    let flush = |token: &mut String, out: &mut String| {
        let is_float = token.parse::<f64>().is_ok() && token.parse::<i128>().is_err();
        if is_float || token == "true" || token == "false" {
            out.push('#');
        } else {
            out.push_str(token);
        }
        token.clear();
    };
    for ch in text.chars() {
        if ch.is_ascii_alphanumeric() || matches!(ch, '.' | '-' | '+' | '_') {
            token.push(ch);
        } else {
            flush(&mut token, &mut out);
            out.push(ch);
        }
    }
    flush(&mut token, &mut out);
    out
}

/// 64-bit FNV-1a of `bytes`: catches damaged state bytes before they are decoded. (Not a
/// defence against crafted bytes: like any pickle, a state is trusted input.) Written out
/// because the std hasher's algorithm may change between Rust releases, and a state must
/// read back in a build of another toolchain.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3)
    })
}

impl std::fmt::Debug for BatchState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "BatchState({} envs of `{}`)",
            self.header.dims.0, self.header.model
        )
    }
}

impl BatchState {
    /// The state as bytes (for pickling): [`Batch::state_from_bytes`] of a batch made
    /// with the same model, size and task settings, in any process, decodes it.
    pub fn to_bytes(&self) -> Result<Vec<u8>, TaskError> {
        let a = &self.arrays;
        let controllers = a
            .controllers
            .iter()
            .map(|c| c.as_ref().map(|c| c.save()).transpose())
            .collect::<Result<Vec<_>, String>>()
            .map_err(|e| TaskError::invalid("state", format!("cannot encode a controller: {e}")))?;
        let enc = EncodedState {
            format: STATE_FORMAT,
            header: self.header.clone(),
            pos: a.pos.clone(),
            att: a.att.clone(),
            q: a.q.clone(),
            zeta: a.zeta.clone(),
            prev_action: a.prev_action.clone(),
            thrust: a.thrust.clone(),
            meta: a.meta.clone(),
            controllers,
        };
        let body = postcard::to_allocvec(&enc)
            .map_err(|e| TaskError::invalid("state", format!("cannot encode: {e}")))?;
        let mut out = STATE_MAGIC.to_vec();
        out.extend_from_slice(&fnv1a(&body).to_le_bytes());
        out.extend_from_slice(&body);
        Ok(out)
    }
}

/// Largest batch: 2²⁰ environments (each carries its own model clone, controller and
/// buffers, tens of kB; a million of them is already tens of GB).
pub const MAX_ENVS: usize = 1 << 20;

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
        if !(1..=MAX_ENVS).contains(&num_envs) {
            return Err(TaskError::invalid(
                "num_envs",
                format!("expected an integer in [1, {MAX_ENVS}], got {num_envs}"),
            ));
        }
        if model.njoints() == 0 || model.thrusters.is_empty() {
            return Err(TaskError::Model {
                model: model.spec.name.clone(),
                message: "the task needs an arm and thrusters".into(),
            });
        }

        let sched = Scheduler::new(num_threads, &model)?;
        let (n, nd) = (model.njoints(), model.ndof());
        let action_dim = cfg.action_dim(&model);
        let controllers = if cfg.uses_controller() {
            let c =
                crate::env::controller::compiled(&model, &cfg).map_err(TaskError::Controller)?;
            vec![Some(c); num_envs]
        } else {
            vec![None; num_envs]
        };
        let obs_dim = env::obs_layout(&model, action_dim)
            .last()
            .map_or(0, |(_, at, len)| at + len);
        let (obs_low, obs_high) = env::obs_bounds(&model, &cfg, action_dim);
        let power_scale = cfg
            .power_scale
            .unwrap_or_else(|| env::default_power_scale(&model));
        let meta = Meta {
            time: 0.0,
            steps: 0,
            line: TipTrajectory::hold(crate::spatial::Pose::identity()),
            rng: Pcg64Mcg::seed_from_u64(0),
            needs_reset: true,
            variation: None,
        };
        let mut meta = vec![meta; num_envs];
        for (i, m) in meta.iter_mut().enumerate() {
            m.rng = Pcg64Mcg::seed_from_u64(i as u64);
        }
        // As `Worker::new` decides whether a worker has lane scratch.
        let lanes_apply =
            crate::dynamics::planar_lanes::LaneModel::pack([&model; crate::lanes::LANES]).is_some();
        Ok(Batch {
            sched,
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
            nominal: model,
            cfg,
            autoreset,
            obs_dim,
            action_dim,
            obs_low,
            obs_high,
            power_scale,
            lanes: true,
            lanes_apply,
            lane_groups: std::sync::atomic::AtomicU64::new(0),
        })
    }

    /// How many lane groups of [`crate::lanes::LANES`] environments this batch has stepped
    /// (each environment of a group counts once per step): a check that the lanes run.
    pub fn lane_groups(&self) -> u64 {
        self.lane_groups.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Whether the plant integration runs [`crate::lanes::LANES`] environments at once
    /// where it can (planar models in still water; on by default): a `torque`-mode step's
    /// RK4 substeps, and in the controller modes each controller period's plant steps (the
    /// controllers themselves still run one environment at a time). Every environment's result
    /// is the same bit for bit either way: this switch exists for the tests that check so
    /// and for benchmarks.
    pub fn set_lanes(&mut self, on: bool) {
        self.lanes = on;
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
    /// A copy of the state of every environment ([`BatchState::to_bytes`] encodes it).
    pub fn state(&self) -> BatchState {
        BatchState {
            arrays: self.arrays.clone(),
            header: self.state_header(),
        }
    }

    fn state_header(&self) -> StateHeader {
        StateHeader {
            model: self.nominal.spec().name.clone(),
            model_toml: self.nominal.to_toml(),
            task: format!("{:?}", self.cfg),
            dims: (self.num_envs(), self.obs_dim, self.action_dim),
            mode: self.cfg.action_mode,
            autoreset: self.autoreset,
        }
    }

    /// Why `state` (of `header`) does not fit this batch, if it does not.
    fn check_header(&self, header: &StateHeader) -> Result<(), TaskError> {
        let here = self.state_header();
        let mismatch = |what: &str| {
            Err(TaskError::invalid(
                "state",
                format!(
                    "saved from {} envs of `{}` in {:?} mode (obs_dim {}, action_dim {}); this \
                     batch is {} envs of `{}` in {:?} mode (obs_dim {}, action_dim {}){what}",
                    header.dims.0,
                    header.model,
                    header.mode,
                    header.dims.1,
                    header.dims.2,
                    here.dims.0,
                    here.model,
                    here.mode,
                    here.dims.1,
                    here.dims.2
                ),
            ))
        };
        if header.dims != here.dims || header.model != here.model || header.mode != here.mode {
            return mismatch("");
        }
        if header.autoreset != here.autoreset {
            return mismatch(&format!(
                ": saved with autoreset {:?}, this batch has {:?}",
                header.autoreset, here.autoreset
            ));
        }
        if header.model_toml != here.model_toml {
            return mismatch(": the models' descriptions differ");
        }
        if header.task != here.task {
            return mismatch(": the task settings differ");
        }
        Ok(())
    }

    /// Restore a state saved by [`Batch::state`] of a batch of the same model, size and
    /// task; stepping then continues exactly as from the saved moment.
    pub fn set_state(&mut self, state: &BatchState) -> Result<(), TaskError> {
        self.check_header(&state.header)?;
        self.arrays = state.arrays.clone();
        Ok(())
    }

    /// Decode bytes of [`BatchState::to_bytes`] for this batch (same model, size and task
    /// settings): each environment's model is the nominal one with its saved variation,
    /// each controller one built for this batch with its saved state loaded.
    pub fn state_from_bytes(&self, bytes: &[u8]) -> Result<BatchState, TaskError> {
        let bad = |why: String| TaskError::invalid("state", why);
        let rest = bytes
            .strip_prefix(STATE_MAGIC.as_slice())
            .filter(|r| r.len() >= 8)
            .ok_or_else(|| bad("expected bytes of BatchState.to_bytes (no state header)".into()))?;
        let (hash, body) = rest.split_at(8);
        if hash != fnv1a(body).to_le_bytes() {
            return Err(bad(format!(
                "damaged bytes: their checksum does not match ({} bytes)",
                bytes.len()
            )));
        }
        // The format is the first field: read it before the rest.
        let format = postcard::take_from_bytes::<u32>(body).map(|(f, _)| f);
        if format != Ok(STATE_FORMAT) {
            return Err(bad(format!(
                "encoded in format {format:?}, this build reads format {STATE_FORMAT}"
            )));
        }
        let (enc, rest): (EncodedState, _) =
            postcard::take_from_bytes(body).map_err(|e| bad(format!("corrupt bytes ({e})")))?;
        if !rest.is_empty() {
            return Err(bad(format!(
                "{} bytes left over after the state",
                rest.len()
            )));
        }
        self.check_header(&enc.header)?;
        let n = self.num_envs();
        let (nj, nd, nt) = (
            self.nominal.njoints(),
            self.nominal.ndof(),
            self.nominal.thrusters.len(),
        );
        let lens = [
            (enc.pos.len(), 3 * n, "pos"),
            (enc.att.len(), 4 * n, "att"),
            (enc.q.len(), nj * n, "q"),
            (enc.zeta.len(), nd * n, "zeta"),
            (enc.prev_action.len(), self.action_dim * n, "prev_action"),
            (enc.thrust.len(), nt * n, "thrust"),
            (enc.meta.len(), n, "meta"),
            (enc.controllers.len(), n, "controllers"),
        ];
        if let Some((got, want, what)) = lens.iter().find(|(g, w, _)| g != w) {
            return Err(bad(format!("{what}: {got} entries, expected {want}")));
        }
        let models = enc
            .meta
            .iter()
            .map(|m| {
                let mut model = self.nominal.clone();
                if let Some(v) = &m.variation {
                    model.apply_variation(&self.nominal, v);
                }
                model
            })
            .collect();
        let template = &self.arrays.controllers[0];
        let controllers = enc
            .controllers
            .iter()
            .map(|saved| match (saved, template) {
                (None, None) => Ok(None),
                (Some(b), Some(t)) => {
                    let mut c = t.boxed_clone();
                    c.load(b).map_err(|e| bad(format!("a controller: {e}")))?;
                    // Its sizes, indices and settings must be those of the controller this
                    // batch builds: only its numbers and flags may differ.
                    if structure(&*c) != structure(&**t) {
                        return Err(bad("a controller of another structure".into()));
                    }
                    Ok(Some(c))
                }
                _ => Err(bad("controllers do not match the action mode".into())),
            })
            .collect::<Result<Vec<_>, TaskError>>()?;
        Ok(BatchState {
            arrays: Arrays {
                models,
                pos: enc.pos,
                att: enc.att,
                q: enc.q,
                zeta: enc.zeta,
                prev_action: enc.prev_action,
                thrust: enc.thrust,
                controllers,
                meta: enc.meta,
            },
            header: enc.header,
        })
    }

    pub fn num_threads(&self) -> usize {
        self.sched.num_threads()
    }
    pub fn config(&self) -> &TaskConfig {
        &self.cfg
    }
    pub fn model(&self) -> &Model {
        &self.nominal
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
        let (n, nd) = (self.nominal.njoints(), self.nominal.ndof());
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
        let k = self.nominal.thrusters.len();
        &self.arrays.thrust[k * i..k * (i + 1)]
    }

    /// The random payload mass (kg) of environment `i`'s episode.
    pub fn env_payload(&self, i: usize) -> f64 {
        self.arrays.meta[i].payload()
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
            nominal: &self.nominal,
            autoreset: self.autoreset,
            obs_low: &self.obs_low,
            obs_high: &self.obs_high,
            power_scale: self.power_scale,
            lanes: self.lanes && self.lanes_apply,
            lane_groups: &self.lane_groups,
        };
        let od = self.obs_dim;
        let (n, nd, na) = (self.nominal.njoints(), self.nominal.ndof(), self.action_dim);
        let envs = self.arrays.views(n, nd, na, self.nominal.thrusters.len());
        let items = envs
            .zip(obs.par_chunks_mut(od))
            .zip(info.par_chunks_mut(NINFO))
            .enumerate();
        self.sched
            .for_each(items, |(i, ((mut env, obs), info)), w| {
                if mask.is_some_and(|m| !m[i]) {
                    return;
                }
                if let Some(Some(s)) = seeds.get(i) {
                    env.slots.meta.rng = Pcg64Mcg::seed_from_u64(*s);
                }
                reset_env(sh.cfg, sh.nominal, w, &mut env);
                let mut reward = observe(
                    &sh,
                    w,
                    &mut env,
                    obs,
                    info,
                    Energy::default(),
                    Flags::default(),
                );
                sanitize(obs, info, &mut reward);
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
            nominal: &self.nominal,
            autoreset: self.autoreset,
            obs_low: &self.obs_low,
            obs_high: &self.obs_high,
            power_scale: self.power_scale,
            lanes: self.lanes && self.lanes_apply,
            lane_groups: &self.lane_groups,
        };
        let (nj, nd, nt) = (
            self.nominal.njoints(),
            self.nominal.ndof(),
            self.nominal.thrusters.len(),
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
        self.sched.step(whole, &sh, dims);
        Ok(())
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
        let nominal = &self.nominal;
        let (nj, nd, nt) = (nominal.njoints(), nominal.ndof(), nominal.thrusters.len());
        let envs = self.arrays.views(nj, nd, na, nt);
        self.sched
            .for_each(envs.zip(out.par_chunks_mut(na)), |(mut env, row), w| {
                controller_action(nominal, w, &mut env, row)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn structure_masks_floats_and_flags_only() {
        #[derive(Debug)]
        #[allow(dead_code)]
        struct S {
            x: f64,
            on: bool,
            rows: [usize; 3],
            v: Vec<f64>,
        }
        let a = S {
            x: 1.5,
            on: true,
            rows: [0, 1, 2],
            v: vec![1.0, f64::NAN],
        };
        let floats = S {
            x: -2e-7,
            on: false,
            rows: [0, 1, 2],
            v: vec![f64::INFINITY, 3.0],
        };
        assert_eq!(structure(&a), structure(&floats));
        let index = S {
            rows: [0, 1, 99],
            ..floats
        };
        assert_ne!(structure(&a), structure(&index));
        let len = S {
            v: vec![1.0],
            rows: [0, 1, 2],
            ..index
        };
        assert_ne!(structure(&a), structure(&len));
    }

    /// Bytes changed one at a time (with the checksum made to fit, as a crafted state
    /// would) are refused or decode to a state that steps without a panic: the structure
    /// check refuses changed sizes and indices.
    #[test]
    fn changed_state_bytes_never_panic() {
        let cfg = TaskConfig {
            action_mode: ActionMode::Residual,
            ..TaskConfig::default()
        };
        let model = Model::preset("paper-planar").unwrap();
        let mut b = Batch::new(model, cfg, 2, 1, Autoreset::NextStep).unwrap();
        let (od, na) = (b.obs_dim(), b.action_dim());
        let (mut obs, mut info) = (vec![0.0; 2 * od], vec![0.0; 2 * NINFO]);
        b.reset(&[Some(1), Some(2)], None, &mut obs, &mut info)
            .unwrap();
        let bytes = b.state().to_bytes().unwrap();
        let body_at = STATE_MAGIC.len() + 8;
        let mut rng = Pcg64Mcg::seed_from_u64(5);
        let (mut accepted, mut refused) = (0, 0);
        for _ in 0..1500 {
            let mut m = bytes.clone();
            let k =
                body_at + (rand::RngExt::random::<u64>(&mut rng) as usize) % (m.len() - body_at);
            m[k] = rand::RngExt::random::<u8>(&mut rng);
            let hash = fnv1a(&m[body_at..]).to_le_bytes();
            m[STATE_MAGIC.len()..body_at].copy_from_slice(&hash);
            let Ok(state) = b.state_from_bytes(&m) else {
                refused += 1;
                continue;
            };
            accepted += 1;
            let mut c = Batch::new(
                Model::preset("paper-planar").unwrap(),
                b.config().clone(),
                2,
                1,
                Autoreset::NextStep,
            )
            .unwrap();
            c.set_state(&state).unwrap();
            let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                let acts = vec![0.0f32; 2 * na];
                let (mut o, mut r, mut te, mut tr) = (
                    vec![0.0; 2 * od],
                    vec![0.0; 2],
                    vec![false; 2],
                    vec![false; 2],
                );
                let (mut i, mut fo, mut fi, mut e) = (
                    vec![0.0; 2 * NINFO],
                    vec![0.0; 2 * od],
                    vec![0.0; 2 * NINFO],
                    vec![false; 2],
                );
                for _ in 0..3 {
                    let out = StepBuffers {
                        obs: &mut o,
                        reward: &mut r,
                        terminated: &mut te,
                        truncated: &mut tr,
                        info: &mut i,
                        final_obs: &mut fo,
                        final_info: &mut fi,
                        ended: &mut e,
                    };
                    let _ = c.step(&acts, out);
                }
            }));
            if let Err(p) = run {
                let msg = p
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                // A changed reference attitude can break the planar backend's pure-pitch
                // invariant, which only a debug build asserts (release builds go on with
                // its pitch part). Any other panic is a failure.
                let debug_only = cfg!(debug_assertions) && msg.contains("pure-pitch attitude");
                assert!(debug_only, "byte {k} changed: the step panicked: {msg}");
            }
        }
        assert!(
            accepted > 100 && refused > 100,
            "{accepted} accepted, {refused} refused"
        );
    }
}
