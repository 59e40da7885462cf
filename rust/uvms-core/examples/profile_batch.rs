//! Batch stepping for profiling: `cargo run --profile profiling --example profile_batch`.
use uvms_core::batch::{Autoreset, Batch};
use uvms_core::task::TaskConfig;
use uvms_core::Model;
fn main() {
    let substeps = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let cfg = TaskConfig {
        substeps,
        ..TaskConfig::default()
    };
    let model = Model::preset("paper-planar").unwrap();
    let mut b = Batch::new(model, cfg, 1024, 1, Autoreset::NextStep).unwrap();
    let steps = 400;
    let secs = b.bench(steps);
    println!(
        "{:.0} env steps/s (1 thread, substeps {substeps})",
        1024.0 * steps as f64 / secs
    );
}
