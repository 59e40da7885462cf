//! The paper's simulations on the shipped `paper-planar` preset with the documented
//! parameters (`PaperSetup::new`): the claims of issue 3's "Must show" list.

use uvms_core::control::smc::K2Rule;
use uvms_core::paper::{run, Method, PaperRun, PaperSetup, Simulation};
use uvms_core::Model;

const DEG: f64 = std::f64::consts::PI / 180.0;

fn go(sim: Simulation, method: Method, edit: impl Fn(&mut PaperSetup)) -> PaperRun {
    let base = Model::preset("paper-planar").unwrap();
    let mut setup = PaperSetup::new(&base);
    edit(&mut setup);
    run(&base, sim, method, &setup).unwrap()
}

#[test]
fn simulation1_han_index_pitches_the_vehicle_and_overruns_the_joints() {
    let s = go(Simulation::HoldTip, Method::Han, |_| {}).summary;
    // The generated trajectory keeps the tool where it was.
    assert!(
        s.reference_tip_max_error < 1e-3,
        "{}",
        s.reference_tip_max_error
    );
    assert!(s.reference_tip_max_angle_error < 1e-3);
    // ... while the vehicle pitches past 20° within 5 s and a joint leaves ±90°.
    assert!(s.time_pitch_past_20deg < 5.0, "{}", s.time_pitch_past_20deg);
    assert!(s.time_joint_past_90deg < 5.0, "{}", s.time_joint_past_90deg);
    // The SMC follows it.
    assert!(s.max_abs_pitch > 20.0 * DEG);
    let over = s
        .joint_min
        .iter()
        .zip(&s.joint_max)
        .any(|(lo, hi)| *lo < -90.0 * DEG || *hi > 90.0 * DEG);
    assert!(over, "{:?} {:?}", s.joint_min, s.joint_max);
    // Han's index itself decreases (it is what the method minimises).
    assert!(s.own_index_max_increase <= 0.0 && s.own_index_end < 0.5 * s.own_index_start);
}

#[test]
fn simulation1_proposed_index_keeps_the_vehicle_level_and_the_joints_inside() {
    let s = go(Simulation::HoldTip, Method::Proposed, |_| {}).summary;
    assert!(s.max_abs_pitch <= 2.0 * DEG && s.max_abs_pitch_desired <= 2.0 * DEG);
    for (lo, hi) in s.joint_min.iter().zip(&s.joint_max) {
        assert!(*lo > -80.0 * DEG && *hi < 80.0 * DEG, "{lo} {hi}");
    }
    for (lo, hi) in s.joint_min_desired.iter().zip(&s.joint_max_desired) {
        assert!(*lo > -80.0 * DEG && *hi < 80.0 * DEG, "{lo} {hi}");
    }
    // J_p is non-increasing along the generated trajectory, at every control step.
    assert!(
        s.own_index_max_increase <= 0.0,
        "{}",
        s.own_index_max_increase
    );
    assert!(s.own_index_end < s.own_index_start);
    assert!(s.reference_tip_max_error < 1e-3);
}

#[test]
fn simulation2_tracks_with_the_unknown_payload_and_saves_thrust() {
    let p = go(Simulation::Track, Method::Proposed, |_| {}).summary;
    assert!(p.tip_rms_after_1s < 0.02, "RMS {}", p.tip_rms_after_1s);
    assert!(p.tip_final_error < 0.01, "final {}", p.tip_final_error);
    assert!(p.tip_final_angle_error < 1.0 * DEG);
    assert!(p.final_pitch.abs() < 5.0 * DEG);
    let model = Model::preset("paper-planar").unwrap();
    for (j, joint) in model.joints.iter().enumerate() {
        assert!(p.joint_min[j] > joint.lower && p.joint_max[j] < joint.upper);
        assert!(p.joint_min_desired[j] > joint.lower && p.joint_max_desired[j] < joint.upper);
    }
    let ik = go(Simulation::Track, Method::InverseKinematics, |_| {}).summary;
    assert!(
        p.thrust_effort < ik.thrust_effort,
        "proposed {} vs IK {}",
        p.thrust_effort,
        ik.thrust_effort
    );
    assert!(p.thruster_energy < ik.thruster_energy);
}

#[test]
fn lyapunov_function_decreases_into_the_boundary_layer() {
    // The plant starts off the reference (5 mm, 5 mm, 0.57°, joints ±2.9°) with the
    // unknown 10 kg object; K2 from Eq. 34 for the 10 kg bound.
    for rule in [K2Rule::Eq34, K2Rule::Eq34Componentwise] {
        let r = go(Simulation::Track, Method::Proposed, |s| {
            s.controller.k2_rule = rule;
            s.start_offset_eta = [0.005, 0.0, -0.005, 0.0, 0.01, 0.0];
            s.start_offset_q = vec![0.05, -0.05, 0.05];
            s.record_every = 1;
        });
        let s = &r.summary;
        assert!(
            s.max_ball_ratio > 1.2,
            "{rule:?}: must start outside the layer"
        );
        assert_eq!(s.lyapunov_increases_outside_ball, 0, "{rule:?}");
        assert!(s.time_into_ball < 0.05, "{rule:?}: {}", s.time_into_ball);
        assert!(s.max_ball_ratio_after_entry <= 1.0, "{rule:?}");
        assert!(
            s.final_layer_ratio <= 1.0,
            "{rule:?}: every |s_i| ≤ Φ_i at the end"
        );
        // V decreases monotonically over the approach.
        let v = r.trace.column("lyapunov").unwrap();
        let t = r.trace.column("t").unwrap();
        let entry = t.iter().position(|x| *x >= s.time_into_ball).unwrap();
        if rule == K2Rule::Eq34Componentwise {
            // The tighter bound has the smaller ball: a visible approach.
            assert!(entry > 5, "{entry}");
        }
        assert!(v[..=entry].windows(2).all(|w| w[1] < w[0]), "{rule:?}");
        // ‖s‖ ends far below where it started.
        let sn = r.trace.column("s_norm").unwrap();
        assert!(sn[sn.len() - 1] < 0.05 * sn[0], "{rule:?}");
    }
}

#[test]
fn every_method_runs_both_simulations() {
    for sim in [Simulation::HoldTip, Simulation::Track] {
        for m in Method::ALL {
            let r = go(sim, m, |s| s.hold_duration = 2.0);
            assert!(r.summary.tip_max_error.is_finite());
            assert!(r.trace.len() > 10);
            assert_eq!(r.trace.names.len(), r.trace.columns.len());
        }
    }
}
