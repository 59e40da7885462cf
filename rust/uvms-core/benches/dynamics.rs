//! Criterion benchmarks of the physics core: one forward-dynamics evaluation and one RK4
//! step (4 evaluations) for each preset, on preallocated scratch (allocation-free: see
//! tests/allocation_free.rs), and for the planar preset the general spatial algorithm as
//! the baseline of its in-plane one. Run: `cargo bench -p uvms-core --bench dynamics`.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use uvms_core::{
    dynamics, dynamics::kinematics, Data, DynamicsError, Integrator, Model, State, Stepper,
};

fn bench(c: &mut Criterion) {
    for name in ["paper-planar", "paper-6dof"] {
        let model = Model::preset(name).unwrap();
        let n = model.ndof();
        let s0 = State::from_eta(&[0.0; 6], &[0.35, 1.22, -1.05], &vec![0.1; n]);
        let tau = vec![5.0; n];

        let mut data = Data::new(&model);
        let mut out = vec![0.0; n];
        let rot = s0.attitude.to_rotation_matrix().into_inner();
        // The dispatching entry point (the planar path for `paper-planar`), and for the
        // planar model the general spatial algorithms beside it.
        type Forward =
            fn(&Model, &mut Data, &[f64], &[f64], &mut [f64]) -> Result<(), DynamicsError>;
        let mut variants: Vec<(&str, Forward)> = vec![("forward_dynamics", dynamics::forward)];
        if name == "paper-planar" {
            variants.push(("forward_dynamics_spatial", dynamics::forward_spatial));
        }
        for (label, forward) in variants {
            c.bench_function(&format!("{name}/{label}"), |b| {
                b.iter(|| {
                    kinematics::update(&model, &mut data, &s0.position, &rot, s0.q.as_slice());
                    forward(
                        &model,
                        &mut data,
                        black_box(s0.zeta.as_slice()),
                        &tau,
                        &mut out,
                    )
                    .unwrap();
                    black_box(&out);
                })
            });
        }

        let mut stepper = Stepper::new(&model);
        let mut s = s0.clone();
        c.bench_function(&format!("{name}/rk4_step"), |b| {
            b.iter(|| {
                s.clone_from(&s0);
                stepper
                    .step(&model, &mut s, black_box(&tau), 0.005, Integrator::Rk4)
                    .unwrap();
                black_box(&s);
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
