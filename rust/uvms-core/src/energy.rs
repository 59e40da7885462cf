//! The one actuator energy model of uvms-gym, used by everything that reports energy
//! (the paper reproduction, the RL environment's reward and info).
//!
//! * Thrusters: ideal (actuator-disk, momentum-theory) shaft power of a thruster at rest in
//!   the water, P_j = |T_j|^{3/2} / √(2 ρ A_j) ([`crate::model::thrusters::Thrusters::ideal_power`]),
//!   summed over the thrusters. It ignores the inflow from the vehicle's own speed
//!   (which lowers the power at a given thrust) and propeller/motor losses (which raise it:
//!   real figures of merit are 0.5–0.8), so it is a lower bound of the electrical power
//!   and a fair, smooth measure to compare methods by.
//! * Joints: mechanical power Σ_i |τ_i q̇_i| (no regeneration: a joint braking a load costs
//!   as much as one lifting it; holding torque at zero speed is free).
//! * Effort integrals: ∫‖F‖² dt (N²·s) and ∫‖τ_m‖² dt (N²·m²·s), as in the paper's Figs.
//!   15–16 comparison.
//!
//! Integration: thrusts and torques are held constant over each interval (zero-order hold),
//! so the thruster energy and both effort integrals are exact; the joint power uses the
//! trapezoid rule on q̇ at the interval ends (call [`EnergyMeter::accumulate`] once per
//! physics substep).

use crate::model::Model;

/// Running energy and effort totals of one episode.
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq, Default)]
pub struct EnergyMeter {
    /// Time accumulated, s.
    pub time: f64,
    /// ∫ Σ_j |T_j|^{3/2}/√(2ρA_j) dt, J.
    pub thruster_energy: f64,
    /// ∫ Σ_i |τ_i q̇_i| dt, J.
    pub joint_energy: f64,
    /// ∫ ‖F‖² dt, N²·s.
    pub thrust_effort: f64,
    /// ∫ ‖τ_m‖² dt, N²·m²·s.
    pub torque_effort: f64,
}

/// Σ_i |τ_i q̇_i|, W.
pub fn joint_power(tau_m: &[f64], qdot: &[f64]) -> f64 {
    tau_m.iter().zip(qdot).map(|(t, w)| (t * w).abs()).sum()
}

/// Ideal thruster power Σ_j |T_j|^{3/2}/√(2ρA_j) of thrusts `thrust` (k), W.
pub fn thruster_power(model: &Model, thrust: &[f64]) -> f64 {
    model.thrusters.ideal_power(thrust, model.env.rho)
}

impl EnergyMeter {
    /// Add an interval of `dt` s with constant thrusts `thrust` (k, N) and joint torques
    /// `tau_m` (n, N·m), the joint rates going from `qdot0` to `qdot1` (rad/s).
    pub fn accumulate(
        &mut self,
        model: &Model,
        thrust: &[f64],
        tau_m: &[f64],
        qdot0: &[f64],
        qdot1: &[f64],
        dt: f64,
    ) {
        self.time += dt;
        self.thruster_energy += thruster_power(model, thrust) * dt;
        self.joint_energy += 0.5 * (joint_power(tau_m, qdot0) + joint_power(tau_m, qdot1)) * dt;
        self.thrust_effort += thrust.iter().map(|f| f * f).sum::<f64>() * dt;
        self.torque_effort += tau_m.iter().map(|t| t * t).sum::<f64>() * dt;
    }

    /// Thruster plus joint energy, J.
    pub fn total_energy(&self) -> f64 {
        self.thruster_energy + self.joint_energy
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_inputs_integrate_exactly() {
        let model = Model::preset("paper-planar").unwrap();
        let mut m = EnergyMeter::default();
        let thrust = [100.0, -50.0, 0.0, 20.0];
        let tau = [10.0, -5.0, 1.0];
        let qd = [0.1, 0.2, -0.3];
        for _ in 0..10 {
            m.accumulate(&model, &thrust, &tau, &qd, &qd, 0.1);
        }
        let p = thruster_power(&model, &thrust);
        assert!((m.thruster_energy - p).abs() < 1e-12 * p);
        assert!((m.joint_energy - (1.0 + 1.0 + 0.3)).abs() < 1e-12);
        assert!((m.thrust_effort - (1e4 + 2500.0 + 400.0)).abs() < 1e-8);
        assert!((m.torque_effort - 126.0).abs() < 1e-10);
        assert!((m.time - 1.0).abs() < 1e-12);
        // Actuator disk: 100 N through one 0.1414 m disk in sea water.
        let a = std::f64::consts::PI * 0.1414f64.powi(2) / 4.0;
        let p100 = 100f64.powf(1.5) / (2.0 * 1025.0 * a).sqrt();
        assert!((thruster_power(&model, &[100.0, 0.0, 0.0, 0.0]) - p100).abs() < 1e-9);
    }
}
