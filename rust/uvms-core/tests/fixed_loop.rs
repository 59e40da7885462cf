//! The fixed-size closed loop (`uvms_core::control::fixed`) against the general one it compiles:
//! the same ζ_d, ζ̇_d, thrusts and torques to rounding, step after step, on both backends
//! (in-plane for `paper-planar`, spatial for `paper-6dof`), with a payload the controller
//! does not know, a current, null-space actions, forced damped least squares and random
//! starts.

use nalgebra::{DVector, UnitQuaternion, Vector3};
use uvms_core::control::builder::Method;
use uvms_core::control::fixed::{self, planar::Planar, spatial::Spatial, FixedLoop};
use uvms_core::control::trajectory::{TimeScaling, TipTrajectory};
use uvms_core::control::{ClosedLoop, Controller};
use uvms_core::env::controller::general as controller_loop;
use uvms_core::env::{ActionMode, TaskConfig};
use uvms_core::{dynamics::kinematics, Data, Model, State};

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// Largest |a − b| relative to max(1, |b|) over the entries.
fn rel(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / y.abs().max(1.0))
        .fold(0.0, f64::max)
}

#[derive(Clone, Copy)]
struct Case {
    payload: f64,
    current: [f64; 3],
    /// Null-space action γ (same on every DOF), per unit.
    gamma: f64,
    /// Force the damped least squares (σ₀ above the task Jacobian's σ_min).
    damped: bool,
    /// Start the joints at this fraction of their half range from the middle (alternating
    /// sides; inside the joint-limit buffer above 0.8), or at random within 0.6 when 0.
    joints_at: f64,
    seed: u64,
}

/// The general loop of the batch's controller for `model`, with σ₀ raised when `damped`.
fn general(model: &Model, damped: bool) -> ClosedLoop {
    general_with(model, damped, Method::Proposed)
}

/// As [`general`], with the redundancy resolution's index `method`.
fn general_with(model: &Model, damped: bool, method: Method) -> ClosedLoop {
    let cfg = TaskConfig {
        action_mode: ActionMode::Residual,
        controller_index: method,
        ..TaskConfig::default()
    };
    let mut cl = controller_loop(model, &cfg).unwrap();
    if damped {
        cl.reference.resolver.config.dls.threshold = 3.0;
    }
    cl
}

/// Run both loops side by side from the same start for `periods` control periods; the
/// plant state of the general run drives both controllers (so that only the controllers
/// are compared). The reference of `fast` starts with its joint angles scaled by
/// 1 + `perturb`. Returns the worst relative differences of (ζ_d, ζ̇_d, thrust, τ).
fn compare(
    model: &Model,
    fast: &mut dyn Controller,
    slow: &mut ClosedLoop,
    case: Case,
    periods: usize,
    perturb: f64,
) -> [f64; 4] {
    let mut rng = Rng(case.seed);
    let mut plant = model
        .with_payload(case.payload, case.payload / 5000.0)
        .unwrap();
    plant.env.current = Vector3::from(case.current);
    let nominal = model.with_payload(0.0, 0.0).unwrap();
    let (nj, nd) = (model.njoints(), model.ndof());
    let mut state = State::zeros(model);
    for (k, (q, j)) in state.q.iter_mut().zip(model.joints.iter()).enumerate() {
        let (mid, half) = (0.5 * (j.lower + j.upper), 0.5 * (j.upper - j.lower));
        let side = if k % 2 == 0 { 1.0 } else { -1.0 };
        let r = rng.next();
        *q = if case.joints_at > 0.0 {
            mid + side * case.joints_at * half
        } else {
            mid + 0.6 * half * r
        };
    }
    if model.nfree_vehicle() == 6 {
        state.attitude = UnitQuaternion::from_euler_angles(0.1 * rng.next(), 0.1 * rng.next(), 0.0);
    }
    let mut data = Data::new(model);
    let rot = state.attitude.to_rotation_matrix().into_inner();
    kinematics::update(model, &mut data, &state.position, &rot, state.q.as_slice());
    let start = kinematics::end_effector(model, &data);
    let offset = Vector3::new(2.0 * rng.next(), 0.5 * rng.next(), 1.5 * rng.next());
    let turn = Vector3::new(0.0, 0.3 * rng.next(), 0.0);
    let line = TipTrajectory::line_by(start, offset, turn, 0.0, 3.0, TimeScaling::Cubic).unwrap();
    let gamma = DVector::from_fn(nd, |k, _| case.gamma * (1.0 + 0.1 * k as f64));
    let mut start = state.clone();
    start.q *= 1.0 + perturb;
    for (c, s) in [
        (&mut *fast as &mut dyn Controller, &start),
        (slow as &mut dyn Controller, &state),
    ] {
        c.set_gamma(gamma.as_slice());
        c.reset(&nominal, s, &line, 0.0).unwrap();
    }
    let mut worst = [0.0f64; 4];
    let mut shadow = state.clone();
    for _ in 0..periods {
        let (zd, zdd) = fast.desired_zeta();
        let (gzd, gzdd) = Controller::desired_zeta(slow);
        worst[0] = worst[0].max(rel(zd, gzd));
        worst[1] = worst[1].max(rel(zdd, gzdd));
        fast.control(&nominal, &state).unwrap();
        Controller::control(slow, &nominal, &state).unwrap();
        let (ft, fa) = fast.actuators();
        let (st, sa) = Controller::actuators(slow);
        worst[2] = worst[2].max(rel(ft, st));
        worst[3] = worst[3].max(rel(&fa[..nd - nj], &sa[..nd - nj]).max(rel(fa, sa)));
        shadow.copy_from(&state);
        fast.advance(&plant, &nominal, &mut shadow, &line).unwrap();
        Controller::advance(slow, &plant, &nominal, &mut state, &line).unwrap();
    }
    // The fast loop integrated its own copy of the plant from the same states: equal too.
    assert!(
        rel(shadow.zeta.as_slice(), state.zeta.as_slice()) < 1e-9,
        "plant step"
    );
    worst
}

fn cases() -> Vec<Case> {
    let base = Case {
        payload: 0.0,
        current: [0.0; 3],
        gamma: 0.0,
        damped: false,
        joints_at: 0.0,
        seed: 1,
    };
    vec![
        base,
        Case {
            payload: 10.0,
            seed: 2,
            ..base
        },
        Case {
            payload: 6.0,
            current: [0.3, 0.0, -0.2],
            seed: 3,
            ..base
        },
        Case {
            payload: 3.0,
            gamma: 0.2,
            seed: 4,
            ..base
        },
        Case {
            payload: 8.0,
            damped: true,
            seed: 5,
            ..base
        },
        Case {
            payload: 5.0,
            joints_at: 0.9,
            seed: 6,
            ..base
        },
    ]
}

fn check(name: &str, backend_planar: bool) {
    check_with(name, Method::Proposed, cases(), |slow, nominal| {
        if backend_planar {
            Box::new(
                FixedLoop::<Planar, 6, 3, 3, 3>::new(slow, nominal, Planar::new(nominal)).unwrap(),
            )
        } else {
            Box::new(
                FixedLoop::<Spatial, 9, 6, 6, 3>::new(slow, nominal, Spatial::new(nominal))
                    .unwrap(),
            )
        }
    });
}

/// The fixed loop made by `fast` against the general loop with index `method`, for every
/// case in `cases`.
fn check_with(
    name: &str,
    method: Method,
    cases: Vec<Case>,
    fast: impl Fn(&ClosedLoop, &Model) -> Box<dyn Controller>,
) {
    let model = Model::preset(name).unwrap();
    let nominal = model.with_payload(0.0, 0.0).unwrap();
    for case in cases {
        let mut slow = general_with(&model, case.damped, method);
        let mut fast = fast(&slow, &nominal);
        // Two seconds of the task (1000 controller periods).
        let worst = compare(&model, fast.as_mut(), &mut slow, case, 1000, 0.0);
        // The rounding floor: the general loop against itself with its reference started
        // one or two rounding errors away (joints × (1 ± 2⁻⁵²), (1 ± 2⁻⁵¹)). The sliding-mode gains amplify
        // rounding (K2/Φ is large inside the thin boundary layer, and ζ̇_d is a central
        // difference over 0.1 ms), so "equal to rounding" means within this floor.
        let mut floor = [0.0f64; 4];
        for eps in [1.0, -1.0, 2.0, -2.0] {
            let mut twin = general_with(&model, case.damped, method);
            let mut slow2 = general_with(&model, case.damped, method);
            let f = compare(
                &model,
                &mut twin,
                &mut slow2,
                case,
                1000,
                eps * f64::EPSILON,
            );
            for k in 0..4 {
                floor[k] = floor[k].max(f[k]);
            }
        }
        println!(
            "{name} payload {} current {:?} gamma {} damped {}: fixed vs general {:.1e} {:.1e} {:.1e} {:.1e}; floor {:.1e} {:.1e} {:.1e} {:.1e} (ζ_d, ζ̇_d, thrust, τ)",
            case.payload, case.current, case.gamma, case.damped,
            worst[0], worst[1], worst[2], worst[3], floor[0], floor[1], floor[2], floor[3]
        );
        assert!(worst[0] < 1e-12, "{name}: ζ_d {worst:?}");
        for k in 0..4 {
            assert!(
                worst[k] <= 10.0 * floor[k].max(1e-14),
                "{name}: entry {k} of {worst:?} beyond 10x the rounding floor {floor:?}"
            );
        }
    }
}

#[test]
fn planar_fixed_loop_equals_the_general_loop() {
    check("paper-planar", true);
}

#[test]
fn spatial_fixed_loop_equals_the_general_loop() {
    check("paper-6dof", false);
}

/// Han's index has no roll-pitch term, so the fixed loop skips the attitude terms; and a
/// 4-joint arm takes the LDLᵀ path for the SMC's joint block (3 x 3 blocks use the
/// adjugate).
#[test]
fn fixed_loop_equals_the_general_loop_without_attitude_terms_and_with_four_joints() {
    let some: Vec<Case> = cases().into_iter().step_by(2).collect();
    check_with(
        "paper-planar",
        Method::Han,
        some.clone(),
        |slow, nominal| {
            Box::new(
                FixedLoop::<Planar, 6, 3, 3, 3>::new(slow, nominal, Planar::new(nominal)).unwrap(),
            )
        },
    );
    check_with(
        "bluerov2-heavy-alpha5",
        Method::Proposed,
        some,
        |slow, nominal| {
            Box::new(
                FixedLoop::<Spatial, 10, 6, 6, 4>::new(slow, nominal, Spatial::new(nominal))
                    .unwrap(),
            )
        },
    );
}

#[test]
fn compile_picks_the_fixed_loop_for_the_presets_and_falls_back_otherwise() {
    for (name, fixed_expected) in [("paper-planar", true), ("paper-6dof", true)] {
        let model = Model::preset(name).unwrap();
        let nominal = model.with_payload(0.0, 0.0).unwrap();
        let c = fixed::compile(general(&model, false), &nominal);
        let is_general = format!("{c:?}").starts_with("ClosedLoop");
        assert_eq!(!is_general, fixed_expected, "{name}");
    }
    // The paper's scalar Eq. 34 is not compiled: the general loop runs it.
    let model = Model::preset("paper-planar").unwrap();
    let nominal = model.with_payload(0.0, 0.0).unwrap();
    let mut cl = general(&model, false);
    cl.smc.config.k2_rule = uvms_core::control::smc::K2Rule::Eq34;
    let c = fixed::compile(cl, &nominal);
    assert!(format!("{c:?}").starts_with("ClosedLoop"));
}

#[test]
fn fixed_and_general_loops_run_the_same_whole_episode() {
    // The paper's task (3 m, 2 m, +20° in 6 s, then hold) with the unknown 10 kg object,
    // 10 s, each loop driving its own plant: no drift apart over a whole episode.
    let model = Model::preset("paper-planar").unwrap();
    let nominal = model.with_payload(0.0, 0.0).unwrap();
    let plant = model.with_payload(10.0, 0.002).unwrap();
    let mut state = State::zeros(&model);
    for (q, v) in state.q.iter_mut().zip([0.35, 1.2, -1.0]) {
        *q = v;
    }
    let mut data = Data::new(&model);
    let rot = state.attitude.to_rotation_matrix().into_inner();
    kinematics::update(&model, &mut data, &state.position, &rot, state.q.as_slice());
    let start = kinematics::end_effector(&model, &data);
    let line = TipTrajectory::line_by(
        start,
        Vector3::new(3.0, 0.0, 2.0),
        Vector3::new(0.0, 20f64.to_radians(), 0.0),
        0.0,
        6.0,
        TimeScaling::Cubic,
    )
    .unwrap();
    let mut fast = fixed::compile(general(&model, false), &nominal);
    let mut slow = general(&model, false);
    let (mut sf, mut ss) = (state.clone(), state.clone());
    fast.reset(&nominal, &sf, &line, 0.0).unwrap();
    Controller::reset(&mut slow, &nominal, &ss, &line, 0.0).unwrap();
    for _ in 0..5000 {
        fast.control(&nominal, &sf).unwrap();
        Controller::control(&mut slow, &nominal, &ss).unwrap();
        fast.advance(&plant, &nominal, &mut sf, &line).unwrap();
        Controller::advance(&mut slow, &plant, &nominal, &mut ss, &line).unwrap();
    }
    assert!(
        (&sf.q - &ss.q).norm() < 1e-12,
        "joints apart by {}",
        (&sf.q - &ss.q).norm()
    );
    assert!((sf.position - ss.position).norm() < 1e-12);
    let (ef, es) = (
        fast.energy().total_energy(),
        Controller::energy(&slow).total_energy(),
    );
    assert!((ef - es).abs() < 1e-9 * es, "energy {ef} vs {es}");
}

/// One controller run from a start on `model` for `periods` control periods with γ set.
fn drive(model: &Model, c: &mut dyn Controller, periods: usize, plant_state: &mut State) {
    let plant = model.with_payload(1.5, 3e-4).unwrap();
    let nominal = model.with_payload(0.0, 0.0).unwrap();
    let mut data = Data::new(model);
    let rot = plant_state.attitude.to_rotation_matrix().into_inner();
    kinematics::update(
        model,
        &mut data,
        &plant_state.position,
        &rot,
        plant_state.q.as_slice(),
    );
    let start = kinematics::end_effector(model, &data);
    let line = TipTrajectory::line_by(
        start,
        Vector3::new(0.4, 0.1, 0.2),
        Vector3::new(0.0, 0.1, 0.0),
        0.0,
        3.0,
        TimeScaling::Cubic,
    )
    .unwrap();
    let gamma = vec![0.05; model.ndof()];
    for k in 0..periods {
        if k % 7 == 3 {
            c.set_gamma(&gamma);
        }
        c.control(&nominal, plant_state).unwrap();
        c.advance(&plant, &nominal, plant_state, &line).unwrap();
    }
}

/// `save` then `load` into a controller built the same way gives an identical controller
/// (every saved field, caches included, bit for bit; the plant stepper's scratch is saved
/// cleared), and both then produce the same outputs bit for bit: for the general loop and
/// both fixed backends.
#[test]
fn a_loaded_controller_continues_bit_identically() {
    for name in ["paper-planar", "paper-6dof"] {
        let model = Model::preset(name).unwrap();
        let nominal = model.with_payload(0.0, 0.0).unwrap();
        let make = |fixed_form: bool| -> Box<dyn Controller> {
            let g = general(&model, false);
            if fixed_form {
                fixed::compile(g, &nominal)
            } else {
                Box::new(g)
            }
        };
        for fixed_form in [false, true] {
            let mut a = make(fixed_form);
            let mut s = State::zeros(&model);
            s.q = DVector::from_fn(model.njoints(), |k, _| 0.2 - 0.1 * k as f64);
            let line = TipTrajectory::hold(uvms_core::spatial::Pose::identity());
            a.reset(&nominal, &s, &line, 0.0).unwrap();
            drive(&model, a.as_mut(), 25, &mut s);
            let bytes = a.save().unwrap();
            let mut b = make(fixed_form);
            assert_ne!(
                format!("{a:?}"),
                format!("{b:?}"),
                "{name}: a fresh one differs"
            );
            b.load(&bytes).unwrap();
            // Every saved field (all but the plant stepper's scratch) the same, exactly.
            assert_eq!(bytes, b.save().unwrap(), "{name} fixed={fixed_form}");
            let mut s2 = s.clone();
            drive(&model, a.as_mut(), 30, &mut s);
            drive(&model, b.as_mut(), 30, &mut s2);
            assert_eq!(s, s2, "{name} fixed={fixed_form}: plant states");
            assert_eq!(a.actuators(), b.actuators());
            assert_eq!(a.desired_zeta(), b.desired_zeta());
            assert_eq!(a.energy(), b.energy());
            // Damaged bytes are an error, never a panic; the controller is unchanged.
            let before = format!("{b:?}");
            assert!(b.load(&bytes[..bytes.len() / 2]).is_err());
            assert_eq!(format!("{b:?}"), before);
        }
    }
}

/// A reset starts an episode that does not depend on the episodes before it: a controller
/// that ran another episode first then gives, after a reset, the same outputs bit for bit
/// as a fresh one (the trigonometry caches are cleared): for the general loop and both
/// fixed backends.
#[test]
fn a_reset_episode_does_not_depend_on_the_last() {
    for name in ["paper-planar", "paper-6dof"] {
        let model = Model::preset(name).unwrap();
        let nominal = model.with_payload(0.0, 0.0).unwrap();
        for fixed_form in [false, true] {
            let make = || -> Box<dyn Controller> {
                let g = general(&model, false);
                if fixed_form {
                    fixed::compile(g, &nominal)
                } else {
                    Box::new(g)
                }
            };
            let start = |shift: f64| {
                let mut s = State::zeros(&model);
                s.q = DVector::from_fn(model.njoints(), |k, _| 0.2 - 0.1 * k as f64 + shift);
                s
            };
            let line = TipTrajectory::hold(uvms_core::spatial::Pose::identity());
            let episode = |c: &mut dyn Controller| {
                let mut s = start(0.0);
                // As the environments do: no null-space action carried over.
                c.set_gamma(&vec![0.0; model.ndof()]);
                c.reset(&nominal, &s, &line, 0.0).unwrap();
                drive(&model, c, 40, &mut s);
                (s, c.actuators().0.to_vec(), c.desired_zeta().0.to_vec())
            };
            let mut fresh = make();
            let want = episode(fresh.as_mut());
            let mut used = make();
            let mut other = start(0.03);
            used.reset(&nominal, &other, &line, 0.0).unwrap();
            drive(&model, used.as_mut(), 40, &mut other);
            assert_eq!(episode(used.as_mut()), want, "{name} fixed={fixed_form}");
        }
    }
}
