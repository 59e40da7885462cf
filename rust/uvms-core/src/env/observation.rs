//! The observation layout and bounds, and the per-step info columns.

use super::*;
use crate::model::Model;

/// Named columns of the per-step info matrix (one row per environment).
pub const INFO_FIELDS: [&str; 19] = [
    "tip_error",
    "orientation_error",
    "reward_track",
    "reward_energy",
    "reward_att",
    "reward_jl",
    "reward_rm",
    "energy",
    "thruster_energy",
    "joint_energy",
    "j_p1",
    "j_p2",
    "j_p3",
    "pitch",
    "payload_mass",
    "time",
    "is_success",
    "diverged",
    "speed_exceeded",
];

/// Column of `name` in [`INFO_FIELDS`] (a compile-time lookup).
pub const fn info_index(name: &str) -> usize {
    let mut k = 0;
    while k < INFO_FIELDS.len() {
        let (a, b) = (INFO_FIELDS[k].as_bytes(), name.as_bytes());
        if a.len() == b.len() {
            let mut i = 0;
            while i < a.len() && a[i] == b[i] {
                i += 1;
            }
            if i == a.len() {
                return k;
            }
        }
        k += 1;
    }
    panic!("no such info field")
}

/// Observation layout for a model: (name, start, length) of each block, documented in
/// `docs/env.md`.
pub fn obs_layout(model: &Model, action_dim: usize) -> Vec<(&'static str, usize, usize)> {
    let nf = model.nfree_vehicle();
    let n = model.njoints();
    let blocks = [
        ("eta", nf),
        ("nu", nf),
        ("q", n),
        ("qdot", n),
        ("tip_error", nf),
        ("tip_velocity_desired", nf),
        ("phase", 1),
        ("rcg_minus_rcb", 3),
        ("previous_action", action_dim),
    ];
    let mut out = Vec::new();
    let mut at = 0;
    for (name, len) in blocks {
        out.push((name, at, len));
        at += len;
    }
    out
}

/// Bounds (low, high) of every observation entry, by block (see [`obs_layout`]); every
/// observation is clipped into them. They are set so that clipping is rare: speeds beyond
/// `max_speed` end the episode, joints leave their limits by about one step at
/// `max_speed`, and 10 σ of noise is allowed for. Positions (no physical bound) get ±1000 m.
pub fn obs_bounds(model: &Model, cfg: &TaskConfig, action_dim: usize) -> (Vec<f32>, Vec<f32>) {
    let pi = std::f64::consts::PI;
    let noise = 10.0 * cfg.obs_noise;
    let speed = cfg.max_speed + noise + 1e-3;
    let step = cfg.max_speed * cfg.control_dt;
    let reach = 1000.0;
    let extent = |r: [f64; 2]| r[0].abs().max(r[1].abs());
    let tip_speed = 1.5
        * (extent(cfg.dx_range).powi(2)
            + extent(cfg.dy_range).powi(2)
            + extent(cfg.dz_range).powi(2))
        .sqrt()
        / cfg.duration_range[0]
        + 1.0;
    let tip_rate = 1.5 * extent(cfg.dpitch_range) / cfg.duration_range[0] + 1.0;
    let (mut lo, mut hi) = (Vec::new(), Vec::new());
    let mut push = |l: f64, h: f64| {
        lo.push(l as f32);
        hi.push(h as f32);
    };
    for &i in &model.free_vehicle {
        let b = if i < 3 { reach } else { pi + noise };
        push(-b, b);
    }
    for _ in &model.free_vehicle {
        push(-speed, speed);
    }
    for j in model.joints.iter() {
        push(j.lower - step - noise - 1e-3, j.upper + step + noise + 1e-3);
    }
    for _ in model.joints.iter() {
        push(-speed, speed);
    }
    for &i in &model.free_vehicle {
        let b = if i < 3 { reach } else { pi };
        push(-b, b);
    }
    for &i in &model.free_vehicle {
        let b = if i < 3 { tip_speed } else { tip_rate };
        push(-b, b);
    }
    push(0.0, 1.0);
    for _ in 0..3 {
        push(-reach, reach);
    }
    for _ in 0..action_dim {
        push(-1.0, 1.0);
    }
    (lo, hi)
}

/// Number of info columns per environment (see [`INFO_FIELDS`]).
pub const NINFO: usize = INFO_FIELDS.len();
