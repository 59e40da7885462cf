//! Time the pieces of one controller period of the batch's controller (fixed-size and
//! general): `cargo run --release --example profile_controller -- [model] [periods]
//! [fixed|general]` (both by default).
use std::time::Instant;
use uvms_core::control::fixed;
use uvms_core::control::trajectory::{TimeScaling, TipTrajectory};
use uvms_core::control::Controller;
use uvms_core::env::controller::general as controller_loop;
use uvms_core::env::{ActionMode, TaskConfig};
use uvms_core::{dynamics::kinematics, Data, Model, State};

fn main() {
    let name = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "paper-planar".into());
    let periods: usize = std::env::args()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(20_000);
    let model = Model::preset(&name).unwrap();
    let nominal = model.with_payload(0.0, 0.0).unwrap();
    let plant = model.with_payload(5.0, 0.001).unwrap();
    let cfg = TaskConfig {
        action_mode: ActionMode::Residual,
        ..TaskConfig::default()
    };
    let mut state = State::zeros(&model);
    for (q, j) in state.q.iter_mut().zip(model.joints.iter()) {
        *q = 0.5 * (j.lower + j.upper) + 0.2;
    }
    let mut data = Data::new(&model);
    let rot = state.attitude.to_rotation_matrix().into_inner();
    kinematics::update(&model, &mut data, &state.position, &rot, state.q.as_slice());
    let start = kinematics::end_effector(&model, &data);
    let line = TipTrajectory::line_by(
        start,
        nalgebra::Vector3::new(1.0, 0.0, 0.5),
        nalgebra::Vector3::new(0.0, 0.2, 0.0),
        0.0,
        6.0,
        TimeScaling::Cubic,
    )
    .unwrap();
    let only = std::env::args().nth(3);
    for general in [false, true] {
        if only.as_deref().is_some_and(|o| (o == "general") != general) {
            continue;
        }
        let cl = controller_loop(&model, &cfg).unwrap();
        let mut c: Box<dyn Controller> = if general {
            Box::new(cl)
        } else {
            fixed::compile(cl, &nominal)
        };
        let mut s = state.clone();
        c.reset(&nominal, &s, &line, 0.0).unwrap();
        let (mut t_ctl, mut t_ref, mut t_plant) = (0.0, 0.0, 0.0);
        let mut stepper = uvms_core::Stepper::new(&plant);
        for _ in 0..periods {
            let t0 = Instant::now();
            c.control(&nominal, &s).unwrap();
            let t1 = Instant::now();
            c.advance_reference(&nominal, &line, 0.002).unwrap();
            let t2 = Instant::now();
            let tau = c.actuators().1.to_vec();
            stepper
                .step(&plant, &mut s, &tau, 0.002, uvms_core::Integrator::Rk4)
                .unwrap();
            let t3 = Instant::now();
            t_ctl += (t1 - t0).as_secs_f64();
            t_ref += (t2 - t1).as_secs_f64();
            t_plant += (t3 - t2).as_secs_f64();
        }
        let us = |t: f64| 1e6 * t / periods as f64;
        println!(
            "{name} {}: per 2 ms period: SMC {:.2} us, reference {:.2} us, plant RK4 step {:.2} us",
            if general { "general" } else { "fixed" },
            us(t_ctl),
            us(t_ref),
            us(t_plant)
        );
    }
}
