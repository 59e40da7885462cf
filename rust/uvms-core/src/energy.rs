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

use crate::lanes::{F64s, LANES};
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

/// One lane's part in [`accumulate_lanes`]: its meter, thrusts (k, N), applied τ (ndof;
/// the last njoints are the joints', N·m) and q̇ (njoints, rad/s) at the step's start and
/// end.
pub(crate) type LaneMeter<'a> = (
    &'a mut EnergyMeter,
    &'a [f64],
    &'a [f64],
    &'a [f64],
    &'a [f64],
);

/// [`EnergyMeter::accumulate`] of an interval of `dt` s for a lane group at once, lane l
/// (`None`: not metered) of plant `plants[l]` with the thrusts and the joints' part of τ
/// of its [`LaneMeter`]. Bit for bit the scalar accumulation lane by lane. Returns false,
/// metering nothing, unless every metered lane has the first one's sizes and its plant
/// shares the first plant's thrusters (the `Arc`, as the clones of one model do): the
/// caller then meters lane by lane.
pub(crate) fn accumulate_lanes(
    plants: [&Model; LANES],
    lanes: [Option<LaneMeter<'_>>; LANES],
    dt: f64,
) -> bool {
    let Some(first) = lanes.iter().position(Option::is_some) else {
        return true;
    };
    let th = &plants[first].thrusters;
    let nf = plants[first].nfree_vehicle();
    let nj = lanes[first].as_ref().map_or(0, |m| m.3.len());
    let k = th.len();
    let alike = lanes.iter().zip(plants).all(|(m, p)| {
        m.as_ref().is_none_or(|(_, thrust, tau, q0, q1)| {
            std::sync::Arc::ptr_eq(&p.thrusters, th)
                && p.nfree_vehicle() == nf
                && thrust.len() == k
                && tau.len() == nf + nj
                && q0.len() == nj
                && q1.len() == nj
        })
    });
    if !alike {
        return false;
    }
    /// Entry i of each metered lane's `part` (0 elsewhere).
    fn entry<'a>(
        lanes: &[Option<LaneMeter<'a>>; LANES],
        part: impl Fn(&LaneMeter<'a>) -> &'a [f64],
        i: usize,
    ) -> F64s {
        F64s::from_fn(|l| lanes[l].as_ref().map_or(0.0, |m| part(m)[i]))
    }
    // The scalar sums' order (`Iterator::sum`, from −0; no term is −0, so its start is
    // immaterial).
    let (mut power, mut thrust_effort) = (F64s::splat(-0.0), F64s::splat(-0.0));
    for (j, t) in th.list.iter().enumerate() {
        let f = entry(&lanes, |m| m.1, j);
        let a = f.abs();
        power += a * a.sqrt() / F64s::splat((2.0 * t.disk_area).sqrt());
        thrust_effort += f * f;
    }
    let rho = F64s::from_fn(|l| plants[l].env.rho);
    let thruster_energy = power / rho.sqrt() * dt;
    let (mut p0, mut p1, mut torque_effort) =
        (F64s::splat(-0.0), F64s::splat(-0.0), F64s::splat(-0.0));
    for i in 0..nj {
        let tau = entry(&lanes, |m| m.2, nf + i);
        p0 += (tau * entry(&lanes, |m| m.3, i)).abs();
        p1 += (tau * entry(&lanes, |m| m.4, i)).abs();
        torque_effort += tau * tau;
    }
    let joint_energy = F64s::splat(0.5) * (p0 + p1) * dt;
    let (thrust_effort, torque_effort) = (thrust_effort * dt, torque_effort * dt);
    for (l, m) in lanes.into_iter().enumerate() {
        if let Some((e, ..)) = m {
            e.time += dt;
            e.thruster_energy += thruster_energy.0[l];
            e.joint_energy += joint_energy.0[l];
            e.thrust_effort += thrust_effort.0[l];
            e.torque_effort += torque_effort.0[l];
        }
    }
    true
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

    /// The lane group's metering is the scalar one bit for bit, lane by lane: ordinary,
    /// ±0, huge, infinite and NaN thrusts and torques, plants of different densities, and
    /// lanes not metered left alone. A plant with other thrusters is refused.
    #[test]
    fn the_lane_groups_metering_is_the_scalar_one_bit_for_bit() {
        let model = Model::preset("paper-planar").unwrap();
        let (k, nf, nj) = (
            model.thrusters.len(),
            model.nfree_vehicle(),
            model.joints.len(),
        );
        let mut rng = 7u64;
        let mut u = || crate::control::fixed::uniform(&mut rng);
        let odd = [0.0, -0.0, 1e300, f64::INFINITY, f64::NAN, -1e-310];
        let mut plants: Vec<Model> = Vec::new();
        let mut thrust = vec![vec![0.0; k]; LANES];
        let mut tau = vec![vec![0.0; nf + nj]; LANES];
        let mut q0 = vec![vec![0.0; nj]; LANES];
        let mut q1 = vec![vec![0.0; nj]; LANES];
        for l in 0..LANES {
            let mut p = model.clone();
            p.env.rho = 1000.0 + 50.0 * u();
            plants.push(p);
            for x in thrust[l].iter_mut().chain(tau[l].iter_mut()) {
                *x = 300.0 * u();
            }
            for (a, b) in q0[l].iter_mut().zip(q1[l].iter_mut()) {
                (*a, *b) = (2.0 * u(), 2.0 * u());
            }
        }
        for (l, o) in odd.iter().enumerate() {
            thrust[l][l % k] = *o;
            tau[l][nf + l % nj] = *o;
            q1[(l + 1) % LANES][l % nj] = *o;
        }
        let start: Vec<EnergyMeter> = (0..LANES)
            .map(|l| EnergyMeter {
                time: l as f64,
                thruster_energy: 10.0 * u().abs(),
                joint_energy: u().abs(),
                thrust_effort: 1e4 * u().abs(),
                torque_effort: 1e3 * u().abs(),
            })
            .collect();
        let skipped = [2, 6];
        let (mut laned, mut scalar) = (start.clone(), start.clone());
        for (l, m) in scalar.iter_mut().enumerate() {
            if !skipped.contains(&l) {
                m.accumulate(&plants[l], &thrust[l], &tau[l][nf..], &q0[l], &q1[l], 0.002);
            }
        }
        let refs: [&Model; LANES] = std::array::from_fn(|l| &plants[l]);
        let mut it = laned.iter_mut().enumerate();
        let lanes = std::array::from_fn(|_| {
            let (l, m) = it.next().unwrap();
            let t = (m, &thrust[l][..], &tau[l][..], &q0[l][..], &q1[l][..]);
            (!skipped.contains(&l)).then_some(t)
        });
        assert!(accumulate_lanes(refs, lanes, 0.002));
        let same = |a: f64, b: f64| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
        let mut nan = 0;
        for (l, (a, b)) in laned.iter().zip(&scalar).enumerate() {
            let (a, b) = (
                [
                    a.time,
                    a.thruster_energy,
                    a.joint_energy,
                    a.thrust_effort,
                    a.torque_effort,
                ],
                [
                    b.time,
                    b.thruster_energy,
                    b.joint_energy,
                    b.thrust_effort,
                    b.torque_effort,
                ],
            );
            for (x, y) in a.iter().zip(&b) {
                assert!(same(*x, *y), "lane {l}: {a:?} against {b:?}");
                nan += usize::from(x.is_nan());
            }
            if skipped.contains(&l) {
                assert_eq!(
                    a,
                    [
                        start[l].time,
                        start[l].thruster_energy,
                        start[l].joint_energy,
                        start[l].thrust_effort,
                        start[l].torque_effort
                    ]
                );
            }
        }
        assert!(nan > 0, "a NaN lane was metered");
        // Another model's thrusters (an equal copy, not the shared one): refused, untouched.
        let mut other = plants[3].clone();
        other.thrusters = std::sync::Arc::new((*other.thrusters).clone());
        let mut refs: [&Model; LANES] = std::array::from_fn(|l| &plants[l]);
        refs[3] = &other;
        let before = laned.clone();
        let mut it = laned.iter_mut().enumerate();
        let lanes = std::array::from_fn(|_| {
            let (l, m) = it.next().unwrap();
            Some((m, &thrust[l][..], &tau[l][..], &q0[l][..], &q1[l][..]))
        });
        assert!(!accumulate_lanes(refs, lanes, 0.002));
        // (As printed: a NaN meter is not equal to itself.)
        assert_eq!(format!("{laned:?}"), format!("{before:?}"));
    }
}
