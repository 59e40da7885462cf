//! The reward: the paper's index terms, the per-step terms each normalised into [0, 1], their
//! weighted mean (docs/env.md, "Reward").

use super::*;
use crate::model::Model;
use nalgebra::Vector3;

/// The paper's performance-index terms (Eqs. 20–22) with unit weights:
/// (J_p1 = ½‖r_CG − r_CB‖², J_p2 = ½ Σ ((2q − (q_max + q_min)) / (q_max − q_min))²,
///  J_p3 = ½ (φ² + θ²)).
pub(crate) fn index_terms(
    model: &Model,
    rcg_minus_rcb: &Vector3<f64>,
    q: &[f64],
    roll: f64,
    pitch: f64,
) -> (f64, f64, f64) {
    let jp1 = 0.5 * rcg_minus_rcb.norm_squared();
    let jp2 = 0.5
        * model
            .joints
            .iter()
            .zip(q)
            .map(|(j, qi)| ((2.0 * qi - (j.upper + j.lower)) / (j.upper - j.lower)).powi(2))
            .sum::<f64>();
    let jp3 = 0.5 * (roll * roll + pitch * pitch);
    (jp1, jp2, jp3)
}

/// The energy term's default power scale P_s (W) for `model`: twice the mean actuator
/// power of the paper's controller (residual mode, zero action) on the default task for
/// the presets, measured over 256 episodes (`uvms-gym compare --policies smc --episodes
/// 256 --model NAME`: twice the mean energy over `episode_seconds`); for other
/// models a rough guess, the ideal power of every thruster at 10 % of its larger limit.
pub fn default_power_scale(model: &Model) -> f64 {
    match model.spec.name.as_str() {
        "paper-planar" => 900.0,
        "paper-6dof" => 900.0,
        // On its own task (TaskConfig::for_model): 55.5 J in 10 s episodes, 5.5 W.
        "bluerov2-heavy-alpha5" => 11.0,
        _ => {
            let f: Vec<f64> = model
                .thrusters
                .list
                .iter()
                .map(|t| 0.1 * t.max_thrust.max(-t.min_thrust))
                .collect();
            model.thrusters.ideal_power(&f, model.env.rho).max(1e-6)
        }
    }
}

/// What the reward of one control step is computed from.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub(crate) struct RewardInputs {
    /// ‖p_d − p‖² + (`orientation_scale` · ‖e_R‖)², m².
    pub track2: f64,
    /// Actuator energy of the step, J.
    pub energy: f64,
    /// Vehicle roll and pitch, rad.
    pub roll: f64,
    pub pitch: f64,
    /// The largest joint-limit activation over the joints, in [0, 1] ([`joint_activation`]).
    pub joint_activation: f64,
    /// J_p1 = ½‖r_CG − r_CB‖², m².
    pub jp1: f64,
}

/// The joint-limit activation of normalised joint position q_J (−1 and 1 at the limits):
/// 0 while |q_J| ≤ β, ((|q_J| − β)/(1 − β))² up to 1 at a limit, 1 beyond.
pub fn joint_activation(q_j: f64, beta: f64) -> f64 {
    ((q_j.abs() - beta) / (1.0 - beta)).clamp(0.0, 1.0).powi(2)
}

/// The reward terms of one step (`docs/env.md`, "Reward"): each w_i (1 − φ_i) / Σ w, with
/// costs φ_i ∈ [0, 1] normalised by their scales, in the order track, energy, attitude,
/// joint limits, restoring moment. Their sum, the reward, is in [0, 1] (less
/// `termination_cost` on a terminating step): every step of an episode earns something, so
/// ending one early never pays.
///
/// * φ_track = ln(1 + track2/σ_t²) / ln(1 + e_max²/σ_t²) (clipped at 1), e_max the
///   termination distance `max_tip_error`: every halving of the error earns the same.
/// * φ_energy = 1 − exp(−P / P_s), P = energy / control_dt the mean actuator power.
/// * φ_att = 1 − exp(−(roll² + pitch²) / σ_a²).
/// * φ_jl = the largest joint-limit activation.
/// * φ_rm = 1 − exp(−J_p1 / s_rm).
pub(crate) fn reward_terms(cfg: &TaskConfig, power_scale: f64, x: &RewardInputs) -> [f64; 5] {
    let s2 = cfg.track_scale * cfg.track_scale;
    let e2 = cfg.max_tip_error * cfg.max_tip_error;
    let track = ((x.track2 / s2).ln_1p() / (e2 / s2).ln_1p()).min(1.0);
    let energy = 1.0 - (-(x.energy / cfg.control_dt) / power_scale).exp();
    let a2 = cfg.attitude_scale * cfg.attitude_scale;
    let att = 1.0 - (-(x.roll * x.roll + x.pitch * x.pitch) / a2).exp();
    let rm = 1.0 - (-x.jp1 / cfg.rm_scale).exp();
    let costs = [track, energy, att, x.joint_activation, rm];
    let weights = [cfg.w_track, cfg.w_energy, cfg.w_att, cfg.w_jl, cfg.w_rm];
    let total = cfg.weight_sum();
    std::array::from_fn(|k| weights[k] * (1.0 - costs[k].clamp(0.0, 1.0)) / total)
}
