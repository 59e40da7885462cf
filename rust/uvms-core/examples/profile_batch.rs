//! Batch stepping from Rust alone, for profiling and thread-scaling checks:
//! `cargo run --release --example profile_batch -- [substeps] [threads] [num_envs] [steps]
//! [action_mode] [model] [lanes]` (`steps` batched steps, default about 400,000 env steps
//! in all; `action_mode` torque, residual or nullspace, default torque; `model` a preset
//! name or TOML path, default `paper-planar`; `lanes` on or off, default on: torque-mode
//! lane groups, `Batch::set_lanes`).
use uvms_core::batch::{Autoreset, Batch};
use uvms_core::env::{ActionMode, TaskConfig};
use uvms_core::Model;

fn main() {
    let arg = |i: usize, d: usize| {
        std::env::args()
            .nth(i)
            .and_then(|s| s.parse().ok())
            .unwrap_or(d)
    };
    let (substeps, threads, n) = (arg(1, 2), arg(2, 1), arg(3, 1024));
    let action_mode = std::env::args()
        .nth(5)
        .map_or(Ok(ActionMode::Torque), |s| s.parse())
        .unwrap();
    let cfg = TaskConfig {
        substeps,
        action_mode,
        ..TaskConfig::default()
    };
    let name = std::env::args()
        .nth(6)
        .unwrap_or_else(|| "paper-planar".into());
    let model = Model::preset(&name)
        .or_else(|_| Model::from_toml_file(std::path::Path::new(&name)))
        .unwrap();
    let mut b = Batch::new(model, cfg, n, threads, Autoreset::NextStep).unwrap();
    let lanes = std::env::args().nth(7).is_none_or(|s| s != "off");
    b.set_lanes(lanes);
    let steps = arg(4, (400_000 / n).max(20));
    let secs = b.bench(steps);
    println!(
        "{:.0} env steps/s ({threads} threads, substeps {substeps}, N = {n}, lanes {})",
        n as f64 * steps as f64 / secs,
        if lanes {
            uvms_core::lanes::instruction_set()
        } else {
            "off"
        }
    );
}
