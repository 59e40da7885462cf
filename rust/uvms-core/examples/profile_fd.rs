//! Tight loop over forward dynamics for profiling: `cargo run --release --example profile_fd`.
use uvms_core::{dynamics, dynamics::kinematics, Data, Model, State};
fn main() {
    let model = Model::preset("paper-planar").unwrap();
    let s = State::from_eta(&[0.0; 6], &[0.35, 1.22, -1.05], &vec![0.1; model.ndof()]);
    let tau = vec![5.0; model.ndof()];
    let mut out = vec![0.0; model.ndof()];
    let mut data = Data::new(&model);
    let rot = s.attitude.to_rotation_matrix().into_inner();
    let t = std::time::Instant::now();
    let n = 2_000_000;
    for _ in 0..n {
        kinematics::update(&model, &mut data, &s.position, &rot, s.q.as_slice());
        dynamics::forward(&model, &mut data, s.zeta.as_slice(), &tau, &mut out).unwrap();
    }
    println!(
        "{:.3} us per forward dynamics ({})",
        t.elapsed().as_secs_f64() / n as f64 * 1e6,
        out[0]
    );
}
