//! The lane kernels equal the scalar code bit for bit, lane by lane, on every instruction
//! set this machine has (`uvms_core::lanes`, `dynamics::planar_lanes`).

use nalgebra::{UnitQuaternion, Vector3};
use uvms_core::dynamics::planar;
use uvms_core::dynamics::planar_lanes::{self, LaneData, LaneModel, LaneVehicle};
use uvms_core::lanes::{self, F64s, LANES};
use uvms_core::model::Variation;
use uvms_core::{Data, Model};

/// Small deterministic generator (tests must be reproducible).
struct Rng(u64);
impl Rng {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        lo + (hi - lo) * ((self.0 >> 11) as f64 / (1u64 << 53) as f64)
    }
}

/// A planar structure: the paper's arm with its joint origins, axes and link directions
/// varied (rotated origins too, which take the general composition), in still water.
fn random_structure(rng: &mut Rng) -> Model {
    let mut spec = Model::preset("paper-planar").unwrap().spec().clone();
    for (k, l) in spec.links.iter_mut().enumerate() {
        let pitch = if k == 1 { rng.uniform(-1.0, 1.0) } else { 0.0 };
        l.joint_origin_rpy = [0.0, pitch, 0.0];
        l.joint_origin_xyz = [rng.uniform(-0.3, 0.3), 0.0, rng.uniform(0.0, 0.5)];
        l.joint_axis = [
            0.0,
            if rng.uniform(-1.0, 1.0) > 0.0 {
                1.0
            } else {
                -1.0
            },
            0.0,
        ];
        let a: f64 = rng.uniform(-3.0, 3.0);
        l.direction = [a.sin(), 0.0, a.cos()];
        l.skin_friction_coefficient = 0.01;
        l.joint_damping = rng.uniform(0.0, 3.0);
    }
    Model::from_spec(spec).unwrap()
}

/// Eight variations of `base` (payload, damping, added mass, drag), one per lane.
fn lane_models(base: &Model, rng: &mut Rng) -> Vec<Model> {
    (0..LANES)
        .map(|_| {
            let mass = rng.uniform(0.0, 10.0);
            let v = Variation {
                payload_mass: mass,
                payload_volume: mass / 4000.0,
                damping_scale: rng.uniform(0.5, 2.0),
                added_mass_scale: rng.uniform(0.5, 2.0),
                link_drag_scale: rng.uniform(0.5, 2.0),
                current: Vector3::zeros(),
            };
            let mut m = base.clone();
            m.apply_variation(base, &v);
            m
        })
        .collect()
}

/// One lane's inputs: vehicle position and pitch, q, ζ, τ.
struct Input {
    pos: Vector3<f64>,
    pitch: f64,
    q: Vec<f64>,
    zeta: Vec<f64>,
    tau: Vec<f64>,
}

fn random_input(model: &Model, rng: &mut Rng, lane: usize) -> Input {
    let nj = model.njoints();
    let mut zeta: Vec<f64> = (0..3 + nj).map(|_| rng.uniform(-2.0, 2.0)).collect();
    match lane % 4 {
        // At rest in turn (ω = 0: no split of the drag quadrature; v = 0: zeros).
        0 => zeta[2] = 0.0,
        1 => zeta.iter_mut().for_each(|z| *z = 0.0),
        // Fast joints: the normal speed changes sign along the links.
        2 => zeta[3..].iter_mut().for_each(|z| *z *= 5.0),
        _ => {}
    }
    Input {
        pos: Vector3::new(rng.uniform(-5.0, 5.0), 0.0, rng.uniform(0.0, 20.0)),
        pitch: rng.uniform(-1.2, 1.2),
        q: (0..nj).map(|_| rng.uniform(-2.5, 2.5)).collect(),
        zeta,
        tau: (0..3 + nj).map(|_| rng.uniform(-300.0, 300.0)).collect(),
    }
}

fn rotation(pitch: f64) -> nalgebra::Matrix3<f64> {
    UnitQuaternion::from_euler_angles(0.0, pitch, 0.0)
        .to_rotation_matrix()
        .into_inner()
}

/// The scalar result of one lane: `planar::update` then `planar::forward`.
fn scalar(model: &Model, input: &Input) -> Result<Vec<f64>, uvms_core::DynamicsError> {
    let mut data = Data::new(model);
    let rot = rotation(input.pitch);
    planar::update(model, &mut data, &input.pos, &rot, &input.q);
    let mut out = vec![0.0; model.ndof()];
    planar::forward(model, &mut data, &input.zeta, &input.tau, &mut out)?;
    Ok(out)
}

/// The lane result of eight inputs on `isa`: per lane, ζ̇ and whether it failed.
fn laned(isa: &str, models: &[Model], inputs: &[Input]) -> Vec<(Vec<f64>, bool)> {
    let lm = LaneModel::pack(refs(models)).expect("a packable group");
    let n = models[0].ndof();
    let nj = models[0].njoints();
    let lane = |f: &dyn Fn(&Input) -> f64| F64s::from_fn(|l| f(&inputs[l]));
    let rots: Vec<_> = inputs.iter().map(|i| rotation(i.pitch)).collect();
    let entry = |r: usize, c: usize| F64s::from_fn(|l| rots[l][(r, c)]);
    let vehicle = LaneVehicle {
        px: lane(&|i| i.pos.x),
        pz: lane(&|i| i.pos.z),
        r00: entry(0, 0),
        r02: entry(0, 2),
        r20: entry(2, 0),
        r22: entry(2, 2),
    };
    let q: Vec<F64s> = (0..nj).map(|k| lane(&|i| i.q[k])).collect();
    let zeta: Vec<F64s> = (0..n).map(|k| lane(&|i| i.zeta[k])).collect();
    let tau: Vec<F64s> = (0..n).map(|k| lane(&|i| i.tau[k])).collect();
    let mut data = LaneData::new(&lm);
    let mut out = vec![F64s::splat(0.0); n];
    let op = planar_lanes::Evaluate {
        model: &lm,
        data: &mut data,
        vehicle: &vehicle,
        q: &q,
        zeta: &zeta,
        tau: &tau,
        out: &mut out,
    };
    let failed = lanes::dispatch_as(isa, op).unwrap();
    (0..LANES)
        .map(|l| (out.iter().map(|x| x.0[l]).collect(), failed.0[l]))
        .collect()
}

#[test]
fn lane_forward_dynamics_equal_the_scalar_code_bit_for_bit() {
    let isas = lanes::instruction_sets();
    assert!(isas.contains(&"scalar"));
    let mut rng = Rng(7);
    let mut splits = 0;
    for trial in 0..30 {
        let base = if trial == 0 {
            Model::preset("paper-planar").unwrap()
        } else {
            random_structure(&mut rng)
        };
        let models = lane_models(&base, &mut rng);
        let inputs: Vec<Input> = (0..LANES)
            .map(|l| random_input(&models[l], &mut rng, l))
            .collect();
        let want: Vec<_> = models
            .iter()
            .zip(&inputs)
            .map(|(m, i)| scalar(m, i))
            .collect();
        for isa in &isas {
            for (l, (got, failed)) in laned(isa, &models, &inputs).into_iter().enumerate() {
                let w = want[l].as_ref().expect("the scalar step succeeds");
                assert!(!failed, "trial {trial} lane {l} on {isa}: flagged");
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&got), bits(w), "trial {trial} lane {l} on {isa}");
            }
        }
        // How many lanes took the split quadrature somewhere (the branch is exercised).
        splits += inputs
            .iter()
            .filter(|i| i.zeta[3..].iter().any(|z| z.abs() > 2.0))
            .count();
    }
    assert!(splits > 0);
}

#[test]
fn a_failing_lane_is_flagged_alone() {
    let mut rng = Rng(11);
    let base = Model::preset("paper-planar").unwrap();
    let models = lane_models(&base, &mut rng);
    let mut inputs: Vec<Input> = (0..LANES)
        .map(|l| random_input(&models[l], &mut rng, l))
        .collect();
    inputs[3].zeta[1] = f64::NAN;
    inputs[6].tau[4] = f64::INFINITY;
    for isa in lanes::instruction_sets() {
        for (l, (got, failed)) in laned(isa, &models, &inputs).into_iter().enumerate() {
            let want = scalar(&models[l], &inputs[l]);
            assert_eq!(failed, want.is_err(), "lane {l} on {isa}");
            assert_eq!(failed, l == 3 || l == 6, "lane {l} on {isa}");
            if let Ok(w) = want {
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&got), bits(&w), "lane {l} on {isa}");
            }
        }
    }
}

fn refs(m: &[Model]) -> [&Model; LANES] {
    std::array::from_fn(|l| &m[l])
}

#[test]
fn packing_refuses_what_the_kernel_does_not_cover() {
    let base = Model::preset("paper-planar").unwrap();
    let mut models: Vec<Model> = (0..LANES).map(|_| base.clone()).collect();
    assert!(LaneModel::pack(refs(&models)).is_some());
    models[5].env.current = Vector3::new(0.3, 0.0, 0.0);
    assert!(LaneModel::pack(refs(&models)).is_none(), "a current flows");
    models[5] = random_structure(&mut Rng(3));
    assert!(
        LaneModel::pack(refs(&models)).is_none(),
        "another structure"
    );
    let six = Model::preset("paper-6dof").unwrap();
    let all6: Vec<Model> = (0..LANES).map(|_| six.clone()).collect();
    assert!(LaneModel::pack(refs(&all6)).is_none(), "not planar");
}

/// A random state of `model` for lane `lane`: a pure pitch, except in lane 5 (a small roll:
/// the scalar stepper then takes the spatial algorithms, and so must the lane stepper).
fn random_state(model: &Model, rng: &mut Rng, lane: usize) -> uvms_core::State {
    let input = random_input(model, rng, lane);
    let roll = if lane == 5 { 0.01 } else { 0.0 };
    let mut s = uvms_core::State::zeros(model);
    s.position = input.pos;
    s.attitude = UnitQuaternion::from_euler_angles(roll, input.pitch, 0.0);
    s.q.copy_from_slice(&input.q);
    s.zeta.copy_from_slice(&input.zeta);
    s
}

#[test]
fn the_lane_stepper_equals_the_scalar_stepper_bit_for_bit() {
    use uvms_core::lanes::stepper::LaneStepper;
    use uvms_core::{Integrator, Stepper};
    let mut rng = Rng(23);
    for trial in 0..12 {
        let base = if trial == 0 {
            Model::preset("paper-planar").unwrap()
        } else {
            random_structure(&mut rng)
        };
        let models = lane_models(&base, &mut rng);
        let mut states: Vec<_> = (0..LANES)
            .map(|l| random_state(&models[l], &mut rng, l))
            .collect();
        let taus: Vec<Vec<f64>> = (0..LANES)
            .map(|_| {
                (0..base.ndof())
                    .map(|_| rng.uniform(-300.0, 300.0))
                    .collect()
            })
            .collect();
        if trial == 3 {
            states[2].zeta[0] = f64::NAN; // a failing lane
        }
        let (dt, substeps) = (0.02, 2);
        let want: Vec<_> = (0..LANES)
            .map(|l| {
                let mut s = states[l].clone();
                let mut st = Stepper::new(&models[l]);
                let r = st.advance(&models[l], &mut s, &taus[l], dt, substeps, Integrator::Rk4);
                (s, r.is_err())
            })
            .collect();
        let lm = LaneModel::pack(refs(&models)).unwrap();
        for isa in lanes::instruction_sets() {
            let mut st = LaneStepper::new(&models[0], &lm).on_instruction_set(isa);
            let mut got = states.clone();
            let failed = {
                let mut it = got.iter_mut();
                let ss: [&mut uvms_core::State; LANES] =
                    std::array::from_fn(|_| it.next().unwrap());
                let ts: [&[f64]; LANES] = std::array::from_fn(|l| taus[l].as_slice());
                st.advance(refs(&models), &lm, ss, ts, dt, substeps)
            };
            for l in 0..LANES {
                let (w, w_failed) = &want[l];
                assert_eq!(
                    failed.0[l], *w_failed,
                    "trial {trial} lane {l} on {isa}: failure flag"
                );
                assert_eq!(*w_failed, trial == 3 && l == 2, "trial {trial} lane {l}");
                if *w_failed {
                    continue;
                }
                let bits = |s: &uvms_core::State| {
                    s.position
                        .iter()
                        .chain(s.attitude.coords.iter())
                        .chain(s.q.iter())
                        .chain(s.zeta.iter())
                        .map(|x| x.to_bits())
                        .collect::<Vec<_>>()
                };
                assert_eq!(bits(&got[l]), bits(w), "trial {trial} lane {l} on {isa}");
            }
        }
    }
}
