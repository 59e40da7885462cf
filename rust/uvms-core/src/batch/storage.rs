//! The batch's storage: the per-environment arrays (structure of arrays), their views, and
//! contiguous runs of environments with their output rows (what one thread steps).

#[allow(unused_imports)]
use super::par::{IndexedParallelIterator, IterMut, ParallelIterator, SliceMut};
use crate::control::Controller;
use crate::model::Model;

use super::*;

/// Row lengths of the per-environment arrays: (joints n, DOFs nd, actions na, thrusters
/// nt, observation od).
pub(crate) type Dims = (usize, usize, usize, usize, usize);
use crate::env::step::*;
use crate::env::ActionMode;
use crate::integrate::Integrator;
use crate::lanes::LANES;
/// The per-environment arrays (structure of arrays).
pub(crate) struct Arrays {
    pub(crate) models: Vec<Model>,
    /// (N, 3) positions, (N, 4) attitude quaternions [w, x, y, z], (N, n) joints,
    /// (N, ndof) velocities, (N, action_dim) previous actions.
    pub(crate) pos: Vec<f64>,
    pub(crate) att: Vec<f64>,
    pub(crate) q: Vec<f64>,
    pub(crate) zeta: Vec<f64>,
    pub(crate) prev_action: Vec<f64>,
    /// (N, k) thrusts applied in the last step, N.
    pub(crate) thrust: Vec<f64>,
    /// The paper's controller per environment (controller modes only): its fixed-size
    /// form where the model's size is compiled ([`crate::control::fixed::compile`]). Boxed: a `None`
    /// slot is one word, so the torque-mode step does not stride over it.
    pub(crate) controllers: Vec<Option<Box<dyn Controller>>>,
    pub(crate) meta: Vec<Meta>,
}

/// One environment's slices of every array, as the zip of `models`, `pos`, `att`, `q`,
/// `zeta`, `prev_action`, `thrust`, `controllers` and `meta` yields them.
type Zipped<'a> = (
    (
        (
            (
                (
                    (
                        ((&'a mut Model, &'a mut [f64]), &'a mut [f64]),
                        &'a mut [f64],
                    ),
                    &'a mut [f64],
                ),
                &'a mut [f64],
            ),
            &'a mut [f64],
        ),
        &'a mut Option<Box<dyn Controller>>,
    ),
    &'a mut Meta,
);

/// The view of one environment from its zipped slices ([`Arrays::views`], [`Chunk::step`]).
fn env_mut(z: Zipped<'_>) -> EnvMut<'_> {
    let ((((((((model, pos), att), q), zeta), prev_action), thrust), controller), meta) = z;
    EnvMut {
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
    }
}

impl Clone for Arrays {
    /// Every environment's state, controllers included (each by its `boxed_clone`, with
    /// its caches: a restored copy continues bit-identically).
    fn clone(&self) -> Self {
        Self {
            models: self.models.clone(),
            pos: self.pos.clone(),
            att: self.att.clone(),
            q: self.q.clone(),
            zeta: self.zeta.clone(),
            prev_action: self.prev_action.clone(),
            thrust: self.thrust.clone(),
            controllers: self
                .controllers
                .iter()
                .map(|c| c.as_ref().map(|c| c.boxed_clone()))
                .collect(),
            meta: self.meta.clone(),
        }
    }
}

impl Arrays {
    /// Parallel mutable views, one per environment (no allocation).
    pub(crate) fn views(
        &mut self,
        n: usize,
        nd: usize,
        na: usize,
        nt: usize,
    ) -> impl IndexedParallelIterator<Item = EnvMut<'_>> {
        self.models
            .par_iter_mut()
            .zip(self.pos.par_chunks_mut(3))
            .zip(self.att.par_chunks_mut(4))
            .zip(self.q.par_chunks_mut(n))
            .zip(self.zeta.par_chunks_mut(nd))
            .zip(self.prev_action.par_chunks_mut(na))
            .zip(self.thrust.par_chunks_mut(nt))
            .zip(self.controllers.par_iter_mut())
            .zip(self.meta.par_iter_mut())
            .map(env_mut)
    }
}

/// A contiguous run of environments: their slices of every array, their actions and
/// their output rows. One thread steps a chunk with one sequential loop.
pub(crate) struct Chunk<'a> {
    pub(crate) models: &'a mut [Model],
    pub(crate) pos: &'a mut [f64],
    pub(crate) att: &'a mut [f64],
    pub(crate) q: &'a mut [f64],
    pub(crate) zeta: &'a mut [f64],
    pub(crate) prev_action: &'a mut [f64],
    pub(crate) thrust: &'a mut [f64],
    pub(crate) controllers: &'a mut [Option<Box<dyn Controller>>],
    pub(crate) meta: &'a mut [Meta],
    pub(crate) actions: &'a [f32],
    pub(crate) out: StepBuffers<'a>,
}

impl<'a> Chunk<'a> {
    /// The first `k` environments and the rest (`dims` as in [`Chunk::step`]).
    #[cfg_attr(not(feature = "parallel"), allow(dead_code))]
    pub(crate) fn split_at(self, k: usize, dims: Dims) -> (Self, Self) {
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

    #[cfg_attr(not(feature = "parallel"), allow(dead_code))]
    pub(crate) fn len(&self) -> usize {
        self.models.len()
    }

    /// Step every environment of the chunk with worker scratch `w`.
    pub(crate) fn step(self, sh: &Shared<'_>, w: &mut Worker, dims: Dims) {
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
        // Steps go by lane groups of consecutive environments where they can
        // (`step_group`); the others, and a last group shorter than LANES, one by one.
        let lanes = sh.lanes && w.lanes.is_some();
        let mut group: [Option<Item<'_>>; LANES] = std::array::from_fn(|_| None);
        let mut len = 0;
        for ((env, act), row) in envs.zip(self.actions.chunks(na)).zip(rows) {
            let mut env = env_mut(env);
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
            if !lanes {
                step_env(sh, w, &mut env, act, &mut row);
                continue;
            }
            group[len] = Some((env, act, row));
            len += 1;
            if len == LANES {
                step_group(sh, w, &mut group);
                len = 0;
            }
        }
        for item in group[..len].iter_mut() {
            let (env, act, row) = item.as_mut().expect("a queued environment");
            step_env(sh, w, env, act, row);
        }
    }
}

/// One environment of a lane group: its view, action and output row.
type Item<'a> = (EnvMut<'a>, &'a [f32], RowOut<'a>);

/// Step the [`LANES`] environments of `group`: the per-environment parts of the step
/// (`begin_step`, the action's command or the controller's output, the energy,
/// `finish_step`) as the scalar step runs them, each on its own lane worker, and the plant
/// integration of all of them at once on lanes: in `torque` mode the control step's
/// substeps, in the controller modes each controller period's (`controlled_group`). A
/// group with a pending reset, a model the lanes do not cover or a controller that does
/// not step by RK4 is stepped one by one instead. Either way each environment's result is
/// the scalar one.
fn step_group(sh: &Shared<'_>, w: &mut Worker, group: &mut [Option<Item<'_>>; LANES]) {
    let mut items: [&mut Item<'_>; LANES] = {
        let mut it = group.iter_mut();
        std::array::from_fn(|_| it.next().and_then(Option::as_mut).expect("a full group"))
    };
    let cfg = sh.cfg;
    let torque = cfg.action_mode == ActionMode::Torque;
    let ls = w.lanes.as_mut().expect("lane scratch");
    // In the controller modes every controller must step its plant by RK4 with lane 0's
    // timing (they are all built from one task, so they do).
    let timing = items[0]
        .0
        .slots
        .controller
        .as_ref()
        .map(|c| c.loop_config());
    let ready = items.iter().all(|(env, ..)| {
        !env.slots.meta.needs_reset
            && (torque
                || env.slots.controller.as_ref().is_some_and(|c| {
                    let lc = c.loop_config();
                    lc.integrator == Integrator::Rk4 && Some(lc) == timing
                }))
    }) && ls.model.refill(std::array::from_fn(|l| &*items[l].0.model));
    if !ready {
        for (env, act, row) in items {
            step_env(sh, w, env, act, row);
        }
        return;
    }
    sh.lane_groups
        .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    for ((env, act, row), lw) in items.iter_mut().zip(ls.workers.iter_mut()) {
        let started = begin_step(sh, lw, env, act, row);
        debug_assert!(started, "no reset is pending");
    }
    let (integrated, energy) = if torque {
        torque_group(cfg, ls, &mut items)
    } else {
        controlled_group(sh, ls, &mut items)
    };
    for (l, ((env, _, row), lw)) in items.into_iter().zip(ls.workers.iter_mut()).enumerate() {
        finish_step(sh, lw, env, row, integrated[l], energy[l]);
    }
}

/// `torque_step` for a lane group whose steps have begun: (integrated, energy) per lane.
fn torque_group(
    cfg: &crate::env::TaskConfig,
    ls: &mut LaneScratch,
    items: &mut [&mut Item<'_>; LANES],
) -> ([bool; LANES], [Energy; LANES]) {
    for ((env, act, _), lw) in items.iter_mut().zip(ls.workers.iter_mut()) {
        torque_command(lw, env.model, act, env.slots.thrust);
    }
    let LaneScratch {
        workers,
        stepper,
        model,
    } = ls;
    let failed = {
        let (states, taus) = lane_parts(workers);
        stepper.advance(
            std::array::from_fn(|l| &*items[l].0.model),
            model,
            states,
            taus,
            cfg.control_dt,
            cfg.substeps,
        )
    };
    let energy = {
        let mut it = workers.iter();
        std::array::from_fn(|l| {
            torque_energy(cfg, it.next().expect("a lane worker"), items[l].0.model)
        })
    };
    (failed.0.map(|f| !f), energy)
}

/// `controlled_step` for a lane group whose steps have begun: per controller period, each
/// environment's controller output, then the plant's RK4 steps of all of them on lanes
/// (each metered by its controller), then each reference's advance ([`Controller::meter`]
/// and [`Controller::end_period`]: the calls of [`Controller::advance`] in its order). An
/// environment whose controller or integration fails stops there, as in the scalar step
/// (its lane goes on being integrated, unread: `finish_step` restores its state).
/// Returns (integrated, energy) per lane.
fn controlled_group(
    sh: &Shared<'_>,
    ls: &mut LaneScratch,
    items: &mut [&mut Item<'_>; LANES],
) -> ([bool; LANES], [Energy; LANES]) {
    let LaneScratch {
        workers,
        stepper,
        model,
    } = ls;
    let mut e0 = [crate::energy::EnergyMeter::default(); LANES];
    for (((env, act, _), lw), e) in items.iter_mut().zip(workers.iter_mut()).zip(&mut e0) {
        let cl = env.slots.controller.as_mut().expect("a controller");
        *e = *cl.energy();
        controlled_begin(sh.cfg, lw, env.model, act);
    }
    let lc = items[0]
        .0
        .slots
        .controller
        .as_ref()
        .expect("a controller")
        .loop_config();
    let n = lc.physics_substeps;
    let h = lc.control_dt / n as f64;
    let mut ok = [true; LANES];
    for period in 0..sh.cfg.inner_steps() {
        if !ok.contains(&true) {
            // Every lane has failed: the rest of the step would not be read.
            break;
        }
        // The SMC, on lanes where the controllers allow it.
        for (l, ((env, act, _), lw)) in items.iter_mut().zip(workers.iter_mut()).enumerate() {
            if ok[l] {
                let cl = env.slots.controller.as_mut().expect("a controller");
                controller_gamma(sh.cfg, lw, cl.as_mut(), act, period);
            }
        }
        {
            let mut it = items.iter_mut().zip(workers.iter());
            let lanes = std::array::from_fn(|_| {
                let ((env, ..), lw) = it.next().expect("a lane");
                let cl = env.slots.controller.as_mut().expect("a controller");
                (cl.as_mut(), &lw.state)
            });
            let _rare = crate::control::fixed::control_group(sh.nominal, lanes, &mut ok);
        }
        for (l, ((env, ..), lw)) in items.iter_mut().zip(workers.iter_mut()).enumerate() {
            if ok[l] {
                let cl = env.slots.controller.as_mut().expect("a controller");
                add_residual(sh.cfg, lw, env.model, cl.as_mut());
            }
        }
        for _ in 0..n {
            for lw in workers.iter_mut() {
                let nf = lw.state.zeta.len() - lw.qdot0.len();
                lw.qdot0.copy_from_slice(&lw.state.zeta.as_slice()[nf..]);
            }
            let failed = {
                let mut it = workers.iter_mut();
                let states = std::array::from_fn(|_| &mut it.next().expect("a lane worker").state);
                let taus = std::array::from_fn(|l| {
                    items[l]
                        .0
                        .slots
                        .controller
                        .as_ref()
                        .expect("a controller")
                        .actuators()
                        .1
                });
                stepper.advance(
                    std::array::from_fn(|l| &*items[l].0.model),
                    model,
                    states,
                    taus,
                    h,
                    1,
                )
            };
            for (l, ((env, ..), lw)) in items.iter_mut().zip(workers.iter()).enumerate() {
                if ok[l] {
                    ok[l] = !failed.0[l];
                }
                if ok[l] {
                    let nf = lw.state.zeta.len() - lw.qdot0.len();
                    let cl = env.slots.controller.as_mut().expect("a controller");
                    cl.meter(env.model, &lw.qdot0, &lw.state.zeta.as_slice()[nf..], h);
                }
            }
        }
        {
            // The reference advance, on lanes where the controllers allow it.
            let mut it = items.iter_mut();
            let lanes = std::array::from_fn(|_| {
                let slots = &mut it.next().expect("a lane").0.slots;
                let cl = slots.controller.as_mut().expect("a controller");
                (cl.as_mut(), &slots.meta.line)
            });
            let _rare = crate::control::fixed::end_periods(sh.nominal, lanes, &mut ok);
        }
    }
    let energy = {
        let mut it = items.iter_mut().zip(e0.iter());
        std::array::from_fn(|_| {
            let ((env, ..), e0) = it.next().expect("a lane");
            let cl = env.slots.controller.as_ref().expect("a controller");
            controlled_end(env.model, cl.as_ref(), e0, env.slots.thrust)
        })
    };
    (ok, energy)
}

/// The lane workers' states (mutable) and generalised forces.
fn lane_parts(workers: &mut [Worker]) -> ([&mut crate::integrate::State; LANES], [&[f64]; LANES]) {
    let mut it = workers.iter_mut();
    let parts: [(&mut crate::integrate::State, &[f64]); LANES] = std::array::from_fn(|_| {
        let lw = it.next().expect("a lane worker");
        (&mut lw.state, lw.tau.as_slice())
    });
    crate::lanes::unzip(parts)
}

impl<'a> StepBuffers<'a> {
    /// The rows of the first `k` environments and the rest (`od` = obs_dim).
    #[cfg_attr(not(feature = "parallel"), allow(dead_code))]
    pub(crate) fn split_at(self, k: usize, od: usize) -> (Self, Self) {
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
