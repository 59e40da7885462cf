//! The batch: determinism across batch sizes and thread counts,
//! divergence confined to one environment, autoreset semantics.

use uvms_core::batch::{Autoreset, Batch, StepBuffers, NINFO};
use uvms_core::env::TaskConfig;
use uvms_core::Model;

struct Bufs {
    obs: Vec<f32>,
    reward: Vec<f64>,
    te: Vec<bool>,
    tr: Vec<bool>,
    info: Vec<f64>,
    fobs: Vec<f32>,
    finfo: Vec<f64>,
    ended: Vec<bool>,
}

impl Bufs {
    fn new(b: &Batch) -> Self {
        let (n, od) = (b.num_envs(), b.obs_dim());
        Self {
            obs: vec![0.0; n * od],
            reward: vec![0.0; n],
            te: vec![false; n],
            tr: vec![false; n],
            info: vec![0.0; n * NINFO],
            fobs: vec![0.0; n * od],
            finfo: vec![0.0; n * NINFO],
            ended: vec![false; n],
        }
    }
    fn step(&mut self, b: &mut Batch, actions: &[f32]) {
        b.step(
            actions,
            StepBuffers {
                obs: &mut self.obs,
                reward: &mut self.reward,
                terminated: &mut self.te,
                truncated: &mut self.tr,
                info: &mut self.info,
                final_obs: &mut self.fobs,
                final_info: &mut self.finfo,
                ended: &mut self.ended,
            },
        )
        .unwrap();
    }
}

fn batch(n: usize, threads: usize, cfg: TaskConfig) -> Batch {
    Batch::new(
        Model::preset("paper-planar").unwrap(),
        cfg,
        n,
        threads,
        Autoreset::SameStep,
    )
    .unwrap()
}

/// Deterministic actions for env i at step k.
fn action(i: usize, k: usize, na: usize) -> Vec<f32> {
    (0..na)
        .map(|j| (((i * 31 + k * 7 + j * 13) % 17) as f32 / 8.0 - 1.0) * 0.3)
        .collect()
}

fn run(n: usize, threads: usize, steps: usize) -> Vec<Vec<f32>> {
    // Short episodes (autoresets inside the run), noise and randomisation: every source of
    // randomness in play.
    let cfg = TaskConfig {
        episode_seconds: 0.3,
        obs_noise: 0.01,
        randomize_hydrodynamics: true,
        max_current: 0.3,
        ..TaskConfig::default()
    };
    let mut b = batch(n, threads, cfg);
    let mut bufs = Bufs::new(&b);
    let seeds: Vec<Option<u64>> = (0..n).map(|i| Some(100 + i as u64)).collect();
    b.reset(&seeds, None, &mut bufs.obs, &mut bufs.info)
        .unwrap();
    let na = b.action_dim();
    let mut trace = vec![Vec::new(); n];
    for k in 0..steps {
        let acts: Vec<f32> = (0..n).flat_map(|i| action(i, k, na)).collect();
        bufs.step(&mut b, &acts);
        for (i, t) in trace.iter_mut().enumerate() {
            t.extend_from_slice(&bufs.obs[i * b.obs_dim()..(i + 1) * b.obs_dim()]);
            t.push(bufs.reward[i] as f32);
        }
    }
    trace
}

#[test]
fn trajectories_do_not_depend_on_batch_size_or_threads() {
    let reference = run(100, 1, 60);
    // With 2+ threads the calling thread steps the first chunks and the pool workers the
    // last ones; 7 envs step on the calling thread alone. Every env is compared.
    for (n, threads) in [(64, 2), (100, 2), (100, 3), (7, 2), (64, 1)] {
        if threads > 1 && !cfg!(feature = "parallel") {
            continue;
        }
        let t = run(n, threads, 60);
        for i in 0..n {
            // Env i's actions depend on i only, seeds are 100 + i: identical bits.
            assert_eq!(
                t[i], reference[i],
                "env {i} differs with n = {n}, threads = {threads}"
            );
        }
    }
}

#[test]
fn rejects_non_finite_actions_without_changing_state() {
    let mut b = batch(4, 1, TaskConfig::default());
    let mut bufs = Bufs::new(&b);
    b.reset(&[], None, &mut bufs.obs, &mut bufs.info).unwrap();
    let before = b.env_state(2);
    let mut acts = vec![0.0f32; 4 * b.action_dim()];
    acts[2 * b.action_dim() + 1] = f32::NAN;
    let err = b
        .step(
            &acts,
            StepBuffers {
                obs: &mut bufs.obs,
                reward: &mut bufs.reward,
                terminated: &mut bufs.te,
                truncated: &mut bufs.tr,
                info: &mut bufs.info,
                final_obs: &mut bufs.fobs,
                final_info: &mut bufs.finfo,
                ended: &mut bufs.ended,
            },
        )
        .unwrap_err();
    let text = err.to_string();
    assert!(text.contains("[2, 1]") && text.contains("NaN"), "{err}");
    // Typed: the field is named.
    assert!(
        matches!(&err, uvms_core::error::TaskError::Invalid { field, .. } if field == "actions"),
        "{err:?}"
    );
    assert_eq!(b.env_state(2).0, before.0);
}

/// Without the `parallel` feature, more than one thread is a clear error naming the field.
#[cfg(not(feature = "parallel"))]
#[test]
fn a_sequential_build_rejects_threads() {
    let err = Batch::new(
        Model::preset("paper-planar").unwrap(),
        TaskConfig::default(),
        4,
        2,
        Autoreset::SameStep,
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        err.contains("num_threads") && err.contains("parallel"),
        "{err}"
    );
    assert!(Batch::new(
        Model::preset("paper-planar").unwrap(),
        TaskConfig::default(),
        4,
        1,
        Autoreset::SameStep,
    )
    .is_ok());
}

/// A state encoded to bytes and decoded by a new batch (made the same way, another thread
/// count) continues bit-identically: every output of every later step, through autoresets,
/// in every action mode, on both backends. Mismatched batches and damaged bytes are
/// refused with an error naming `state`.
#[test]
fn an_encoded_state_continues_bit_identically_in_a_new_batch() {
    use uvms_core::env::ActionMode;
    for (name, mode, n, steps) in [
        ("paper-planar", ActionMode::Torque, 9, 40),
        ("paper-planar", ActionMode::Residual, 5, 25),
        ("paper-planar", ActionMode::Nullspace, 5, 25),
        ("paper-6dof", ActionMode::Residual, 3, 8),
    ] {
        let cfg = TaskConfig {
            episode_seconds: 0.2,
            obs_noise: 0.01,
            randomize_hydrodynamics: true,
            max_current: 0.3,
            action_mode: mode,
            ..TaskConfig::default()
        };
        let make = |threads| {
            let model = Model::preset(name).unwrap();
            Batch::new(model, cfg.clone(), n, threads, Autoreset::SameStep).unwrap()
        };
        // Another thread count for the decoding batch, where the build has threads.
        let mut a = make(if cfg!(feature = "parallel") { 2 } else { 1 });
        let mut bufs = Bufs::new(&a);
        let seeds: Vec<Option<u64>> = (0..n).map(|i| Some(7 + i as u64)).collect();
        a.reset(&seeds, None, &mut bufs.obs, &mut bufs.info)
            .unwrap();
        let na = a.action_dim();
        let acts = |k: usize| -> Vec<f32> { (0..n).flat_map(|i| action(i, k, na)).collect() };
        for k in 0..steps {
            bufs.step(&mut a, &acts(k));
        }
        let bytes = a.state().to_bytes().unwrap();
        let mut b = make(1);
        let decoded = b.state_from_bytes(&bytes).unwrap();
        b.set_state(&decoded).unwrap();
        let mut bufs_b = Bufs::new(&b);
        let mut ended = 0;
        for k in steps..3 * steps {
            bufs.step(&mut a, &acts(k));
            bufs_b.step(&mut b, &acts(k));
            assert_eq!(bufs.obs, bufs_b.obs, "{name} {mode:?} step {k}");
            assert_eq!(bufs.reward, bufs_b.reward);
            assert_eq!((&bufs.te, &bufs.tr), (&bufs_b.te, &bufs_b.tr));
            assert_eq!(bufs.info, bufs_b.info);
            assert_eq!(bufs.ended, bufs_b.ended);
            ended += bufs.ended.iter().filter(|e| **e).count();
        }
        assert!(ended > 0, "{name} {mode:?}: no autoreset in the run");

        // Refused: another size, another task setting, damaged or foreign bytes.
        let other = Batch::new(
            Model::preset(name).unwrap(),
            cfg.clone(),
            n + 1,
            1,
            Autoreset::SameStep,
        )
        .unwrap();
        let err = other.state_from_bytes(&bytes).unwrap_err().to_string();
        assert!(
            err.contains("state") && err.contains(&format!("{n} envs")),
            "{err}"
        );
        let cfg2 = TaskConfig {
            w_energy: cfg.w_energy + 0.01,
            ..cfg.clone()
        };
        let other = Batch::new(
            Model::preset(name).unwrap(),
            cfg2,
            n,
            1,
            Autoreset::SameStep,
        );
        let err = other
            .unwrap()
            .state_from_bytes(&bytes)
            .unwrap_err()
            .to_string();
        assert!(err.contains("task settings differ"), "{err}");
        for bad in [
            &bytes[..bytes.len() - 3],
            &bytes[..20],
            b"not a state".as_slice(),
        ] {
            let err = b.state_from_bytes(bad).unwrap_err().to_string();
            assert!(err.contains("state"), "{err}");
        }
    }
}

/// The paper's arm with a feather-light fourth link on a 1000 N m motor: full torque on
/// it blows RK4 up at 20 ms (as in `tests/test_env.py`).
fn fragile() -> Model {
    let text = Model::preset("paper-planar").unwrap().to_toml();
    let cut = text.find("[[thrusters]]").unwrap();
    let link = r#"
[[links]]
name = "feather"
joint_origin_xyz = [0.0, 0.0, 0.3]
joint_axis = [0.0, 1.0, 0.0]
joint_limits = [-3.0, 3.0]
max_torque = 1000.0
length = 0.05
mass = 1e-4
center_of_mass = [0.0, 0.0, 0.025]
inertia = [[1e-9, 0.0, 0.0], [0.0, 1e-9, 0.0], [0.0, 0.0, 1e-10]]
diameter = 0.001
drag_coefficient = 0.0
added_mass_coefficient = 0.0

"#;
    Model::from_toml_str(
        &format!("{}{link}{}", &text[..cut], &text[cut..]),
        "fragile",
    )
    .unwrap()
}

/// Every output of `steps` batched steps (observation, reward, flags and info of every
/// environment, final rows included), as bits, with lane groups on or off. Every fifth
/// environment drives its last joint at full torque.
fn outputs(
    model: &Model,
    n: usize,
    threads: usize,
    steps: usize,
    cfg: &TaskConfig,
    lanes: bool,
) -> Vec<Vec<u64>> {
    let mut b = Batch::new(model.clone(), cfg.clone(), n, threads, Autoreset::SameStep).unwrap();
    b.set_lanes(lanes);
    let groups_before = b.lane_groups();
    let mut bufs = Bufs::new(&b);
    let seeds: Vec<Option<u64>> = (0..n).map(|i| Some(500 + i as u64)).collect();
    b.reset(&seeds, None, &mut bufs.obs, &mut bufs.info)
        .unwrap();
    let (na, od) = (b.action_dim(), b.obs_dim());
    let mut trace = vec![Vec::new(); n];
    for k in 0..steps {
        let acts: Vec<f32> = (0..n)
            .flat_map(|i| {
                let mut a = action(i, k, na);
                if i % 5 == 0 {
                    a[na - 1] = 1.0;
                }
                a
            })
            .collect();
        bufs.step(&mut b, &acts);
        for (i, t) in trace.iter_mut().enumerate() {
            let rows = [
                &bufs.obs[i * od..(i + 1) * od],
                &bufs.fobs[i * od..(i + 1) * od],
            ];
            t.extend(
                rows.iter()
                    .flat_map(|r| r.iter().map(|x| x.to_bits() as u64)),
            );
            t.extend(
                bufs.info[i * NINFO..(i + 1) * NINFO]
                    .iter()
                    .map(|x| x.to_bits()),
            );
            t.extend(
                bufs.finfo[i * NINFO..(i + 1) * NINFO]
                    .iter()
                    .map(|x| x.to_bits()),
            );
            t.push(bufs.reward[i].to_bits());
            t.push(bufs.te[i] as u64 + 2 * bufs.tr[i] as u64 + 4 * bufs.ended[i] as u64);
        }
    }
    // The lane path ran where it can: every step of a batch of at least one group forms
    // groups (claims are whole groups), none without lanes.
    let groups = b.lane_groups() - groups_before;
    if lanes && n >= 8 {
        assert!(
            groups >= steps as u64,
            "{groups} lane groups in {steps} steps (n = {n})"
        );
    } else {
        assert_eq!(groups, 0);
    }
    trace
}

#[test]
fn lane_groups_give_the_scalar_results_bit_for_bit() {
    let diverged = uvms_core::env::INFO_FIELDS
        .iter()
        .position(|f| *f == "diverged")
        .unwrap();
    // Autoresets within the run, payloads, hydrodynamic variations and noise; on the paper's
    // model, and on a fragile one where the full-torque environments diverge.
    let cfg = TaskConfig {
        episode_seconds: 0.3,
        obs_noise: 0.01,
        randomize_hydrodynamics: true,
        payload_range: [0.0, 10.0],
        action_mode: uvms_core::ActionMode::Torque,
        ..TaskConfig::default()
    };
    // (No payload on the fragile link: it would steady it.)
    let light = TaskConfig {
        payload_range: [0.0, 0.0],
        ..cfg.clone()
    };
    // The torque-mode SMC policy's reference is kept in step after each integration.
    let smc = TaskConfig {
        controller: true,
        ..cfg.clone()
    };
    // The controller modes: the plant's steps on lanes, each controller on its own.
    let mode = |m: uvms_core::ActionMode, c: &TaskConfig| TaskConfig {
        action_mode: m,
        episode_seconds: 0.2,
        ..c.clone()
    };
    let residual = mode(uvms_core::ActionMode::Residual, &cfg);
    let nullspace = mode(uvms_core::ActionMode::Nullspace, &cfg);
    // Three plant steps per controller period, each metered.
    let residual3 = TaskConfig {
        controller_substeps: 3,
        ..residual.clone()
    };
    // A residual of 0.02 of the motor's 1000 N m: the full-torque environments diverge, the
    // others (|action| <= 0.3) do not.
    let fragile_residual = TaskConfig {
        residual_scale: 0.02,
        ..mode(uvms_core::ActionMode::Residual, &light)
    };
    let paper = Model::preset("paper-planar").unwrap();
    for (name, model, cfg) in [
        ("paper-planar", paper.clone(), &cfg),
        ("fragile", fragile(), &light),
        ("with the SMC's reference", paper.clone(), &smc),
        ("residual", paper.clone(), &residual),
        ("nullspace", paper.clone(), &nullspace),
        ("residual, 3 plant steps per period", paper, &residual3),
        ("fragile residual", fragile(), &fragile_residual),
    ] {
        let scalar = outputs(&model, 100, 1, 40, cfg, false);
        if name.starts_with("fragile") {
            let od = Batch::new(model.clone(), cfg.clone(), 1, 1, Autoreset::SameStep)
                .unwrap()
                .obs_dim();
            let per_step = 2 * od + 2 * NINFO + 2;
            let count = scalar
                .iter()
                .filter(|t| {
                    t.chunks(per_step)
                        // The terminal step's info is the final info (autoreset).
                        .any(|s| f64::from_bits(s[2 * od + NINFO + diverged]) != 0.0)
                })
                .count();
            assert!(
                count > 0 && count < 100,
                "{count} environments diverged: the failure path is not exercised alone"
            );
        }
        // 100 = 12 lane groups and 4 left over; 7 = none; with 2 threads the runs are
        // split wherever the claims fall.
        for (n, threads) in [(100, 1), (100, 2), (64, 2), (7, 1), (13, 2)] {
            if threads > 1 && !cfg!(feature = "parallel") {
                continue;
            }
            let laned = outputs(&model, n, threads, 40, cfg, true);
            for i in 0..n {
                assert!(
                    laned[i] == scalar[i],
                    "{name}: env {i} differs with lanes (n = {n}, threads = {threads})"
                );
            }
        }
    }
}

#[test]
fn a_saved_state_does_not_depend_on_the_lanes() {
    // The controllers' own plant-stepping scratch is left as it was by a step on lanes;
    // it is saved cleared, so the state's bytes are the same with lanes on or off.
    for mode in [
        uvms_core::ActionMode::Residual,
        uvms_core::ActionMode::Nullspace,
    ] {
        let cfg = TaskConfig {
            episode_seconds: 0.2,
            action_mode: mode,
            ..TaskConfig::default()
        };
        let bytes = |lanes: bool| {
            let model = Model::preset("paper-planar").unwrap();
            let mut b = Batch::new(model, cfg.clone(), 16, 1, Autoreset::SameStep).unwrap();
            b.set_lanes(lanes);
            let mut bufs = Bufs::new(&b);
            let seeds: Vec<Option<u64>> = (0..16).map(|i| Some(40 + i as u64)).collect();
            b.reset(&seeds, None, &mut bufs.obs, &mut bufs.info)
                .unwrap();
            let na = b.action_dim();
            for k in 0..12 {
                let acts: Vec<f32> = (0..16).flat_map(|i| action(i, k, na)).collect();
                bufs.step(&mut b, &acts);
            }
            assert_eq!(b.lane_groups() > 0, lanes);
            b.state().to_bytes().unwrap()
        };
        assert!(
            bytes(true) == bytes(false),
            "{mode:?}: the state bytes differ"
        );
    }
}
