//! The in-plane backend of the fixed-size loop, for planar models (the paper's system):
//! kinematics, task error and Jacobians on the in-plane poses of [`crate::dynamics::planar`], the
//! SMC's terms by `crate::dynamics::planar::rnea_two_velocity` and [`crate::dynamics::planar::crba`]. For a
//! planar model at a pure-pitch attitude these equal the spatial ones exactly (up to
//! rounding): every rotation is about y, so the out-of-plane rows are zero and the
//! in-plane rows need only the in-plane components ([`crate::dynamics::planar`]).

use super::{spatial, Backend, ControlDynamics, PoseError, TaskKinematics, VehiclePose};
use crate::control::trajectory::{rotation_vector, TipTarget};
use crate::dynamics::data::Data;
use crate::dynamics::planar::{self, about_y, Pose2, TwoVelocityOut};
use crate::model::Model;
use crate::trig::{angle, asin, TrigCache};
use nalgebra::{Matrix3, SVector, UnitQuaternion, Vector3};

/// In-plane kinematics and dynamics, with the per-model constants precomputed.
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
pub struct Planar {
    pub(super) data: Data,
    pub(super) trig: TrigCache<{ planar::MAX_BODIES }>,
    /// The tool frame in the last link's frame.
    pub(super) tip: Pose2,
    /// The y coordinate of the tool frame relative to the vehicle's (rotations about y do
    /// not change it).
    pub(super) tip_y: f64,
    /// Per body k, with f_k = m_k / M and g_k = V_k / V (M, V the model's totals; V = 0
    /// gives g = 0) and c_k, b_k its in-plane centres of gravity and buoyancy in its frame:
    /// e_k = f_k c_k − g_k b_k (x, z) and w_k = f_k − g_k. Body k's share of
    /// r_CG − r_CB is then R_k e_k + w_k p_k (one point per body, not two).
    pub(super) centre: [(f64, f64); planar::MAX_BODIES],
    pub(super) weight: [f64; planar::MAX_BODIES],
    /// Σ_{k ≥ i} w_k, the weight of the subtree of body i.
    pub(super) subtree_weight: [f64; planar::MAX_BODIES],
    /// The y coordinate of r_CG − r_CB relative to the vehicle (a model constant).
    pub(super) d_y: f64,
    pub(super) buoyant: bool,
}

impl Planar {
    /// Whether `model` is planar in the exact sense of [`planar::model_is_planar`], with
    /// a tool frame rotated about y and at most [`planar::MAX_BODIES`] bodies.
    pub fn applies(model: &Model) -> bool {
        planar::model_is_planar(model)
            && about_y(&model.tip.rot)
            && model.bodies.len() <= planar::MAX_BODIES
    }

    pub fn new(model: &Model) -> Self {
        // The y coordinate of each body frame relative to the vehicle's.
        let mut body_y = vec![0.0; model.bodies.len()];
        for (k, j) in model.joints.iter().enumerate() {
            body_y[k + 1] = body_y[k] + j.origin.pos.y;
        }
        let last = body_y[body_y.len() - 1];
        let m_tot: f64 = model.bodies.iter().map(|b| b.mass).sum();
        let v_tot: f64 = model.bodies.iter().map(|b| b.volume).sum();
        let buoyant = v_tot > 0.0;
        let mut centre = [(0.0, 0.0); planar::MAX_BODIES];
        let mut weight = [0.0; planar::MAX_BODIES];
        let (mut gy, mut by) = (0.0, 0.0);
        for (k, (b, y)) in model.bodies.iter().zip(&body_y).enumerate() {
            let f = b.mass / m_tot;
            let g = if buoyant { b.volume / v_tot } else { 0.0 };
            centre[k] = (f * b.com.x - g * b.cob.x, f * b.com.z - g * b.cob.z);
            weight[k] = f - g;
            gy += (y + b.com.y) * f;
            by += (y + b.cob.y) * g;
        }
        let mut subtree_weight = [0.0; planar::MAX_BODIES];
        let mut sum = 0.0;
        for k in (0..model.bodies.len()).rev() {
            sum += weight[k];
            subtree_weight[k] = sum;
        }
        Self {
            data: Data::new(model),
            trig: TrigCache::new(),
            tip: Pose2::of(&model.tip),
            tip_y: last + model.tip.pos.y,
            centre,
            weight,
            subtree_weight,
            // Without volume r_CB is the vehicle origin (y offset 0).
            d_y: gy - if buoyant { by } else { 0.0 },
            buoyant,
        }
    }

    /// Whether `other` has the same per-model constants (it was built for the same
    /// model), whatever its caches and buffers hold.
    /// (`nb`: the model's body count; the entries past it are unused.)
    pub(super) fn same_constants(&self, other: &Self, nb: usize) -> bool {
        self.tip == other.tip
            && self.tip_y == other.tip_y
            && self.centre[..nb] == other.centre[..nb]
            && self.weight[..nb] == other.weight[..nb]
            && self.subtree_weight[..nb] == other.subtree_weight[..nb]
            && self.d_y == other.d_y
            && self.buoyant == other.buoyant
    }

    /// In-plane poses of every body for (`pose`, `q`) (the attitude must be a pure pitch:
    /// the planar reference and plant keep it one exactly), relative to the parents too if
    /// `LOCAL` (the dynamics need them, the task kinematics do not); returns the attitude
    /// matrix.
    fn update<const LOCAL: bool>(
        &mut self,
        model: &Model,
        pose: VehiclePose<'_>,
        q: &[f64],
    ) -> Matrix3<f64> {
        let rot = pose.attitude.to_rotation_matrix().into_inner();
        debug_assert!(
            about_y(&rot),
            "the planar backend needs a pure-pitch attitude"
        );
        let trig = &mut self.trig;
        planar::update_with::<LOCAL>(model, &mut self.data, pose.position, &rot, |k| {
            trig.sin_cos(k, model.joints[k].axis.y * q[k])
        });
        rot
    }
}

impl<const N: usize> Backend<N> for Planar {
    fn clear_caches(&mut self) {
        self.trig = TrigCache::new();
    }

    fn clear_scratch(&mut self) {
        self.data.clear();
    }

    fn task(
        &mut self,
        model: &Model,
        pose: VehiclePose<'_>,
        q: &[f64],
        target: &TipTarget,
        out: &mut TaskKinematics<N>,
    ) {
        let rot = self.update::<false>(model, pose, q);
        let bodies = &self.data.planar.bodies;
        let nb = model.bodies.len();
        let base = bodies[0].world;
        let y0 = pose.position.y;
        let tip = bodies[nb - 1].world.compose(&self.tip);
        let tip_y = y0 + self.tip_y;
        // Task error: the target rotation is about y in the planar tasks; otherwise the
        // general log map of R_d Rᵀ.
        let eo_y = if about_y(&target.rotation) {
            let (cd, sd) = (target.rotation[(0, 0)], target.rotation[(0, 2)]);
            let (ct, st) = (tip.r00, tip.r02);
            [0.0, angle(cd * ct + sd * st, sd * ct - cd * st), 0.0]
        } else {
            let r = Matrix3::new(tip.r00, 0.0, tip.r02, 0.0, 1.0, 0.0, tip.r20, 0.0, tip.r22);
            rotation_vector(&(target.rotation * r.transpose())).into()
        };
        out.error = [
            target.position.x - tip.px,
            target.position.y - tip_y,
            target.position.z - tip.pz,
            eo_y[0],
            eo_y[1],
            eo_y[2],
        ];
        // r_CG − r_CB as Σ_k (R_k e_k + w_k p_k) (each body's mass and volume as fractions
        // of the totals, so no division), and the centre Jacobian's columns from the sums
        // over each joint's subtree: the same terms as the general `centre_jacobians`, in
        // a different order of rounding.
        // (N ≥ nb: the bodies are the joints and the vehicle; sized N, not MAX_BODIES, so
        // that no large array is zeroed per call.)
        let mut pts = [(0.0, 0.0); N];
        let (mut dx, mut dz) = (0.0, 0.0);
        for (k, (s, p)) in bodies.iter().zip(pts.iter_mut()).enumerate().take(nb) {
            let (ex, ez) = self.centre[k];
            let w = &s.world;
            let wk = self.weight[k];
            let x = w.r00 * ex + w.r02 * ez + wk * w.px;
            let z = w.r20 * ex + w.r22 * ez + wk * w.pz;
            *p = (x, z);
            dx += x;
            dz += z;
        }
        if !self.buoyant {
            dx -= pose.position.x;
            dz -= pose.position.z;
        }
        let d = Vector3::new(dx, self.d_y, dz);
        // Tool Jacobian rows x, z, ω_y and centre Jacobian rows x, z (the others are zero).
        let (rx, rz) = (tip.px - base.px, tip.pz - base.pz);
        out.jac[(0, 0)] = base.r00;
        out.jac[(2, 0)] = base.r20;
        out.jac[(0, 1)] = base.r02;
        out.jac[(2, 1)] = base.r22;
        out.jac[(0, 2)] = rz;
        out.jac[(2, 2)] = -rx;
        out.jac[(4, 2)] = 1.0;
        out.jd[(0, 2)] = d.z;
        out.jd[(2, 2)] = -d.x;
        // Σ over the subtree of (m/M) p_G − (V/V_tot) p_B and of m/M − V/V_tot.
        let (mut sx, mut sz) = (0.0, 0.0);
        for i in (1..nb).rev() {
            let w = &bodies[i].world;
            sx += pts[i].0;
            sz += pts[i].1;
            let sw = self.subtree_weight[i];
            let a = model.joints[i - 1].axis.y;
            let col = 3 + i - 1;
            // axis × (p − p_w) with axis = a e_y: a (Δz, ·, −Δx).
            out.jac[(0, col)] = a * (tip.pz - w.pz);
            out.jac[(2, col)] = -a * (tip.px - w.px);
            out.jac[(4, col)] = a;
            out.jd[(0, col)] = a * (sz - w.pz * sw);
            out.jd[(2, col)] = -a * (sx - w.px * sw);
        }
        out.d = d;
        if !out.attitude {
            return;
        }
        (out.roll, out.pitch, out.euler_rate) = attitude(&rot);
    }

    fn pose_error(
        &self,
        actual: VehiclePose<'_>,
        desired: VehiclePose<'_>,
        (v, w): (&Vector3<f64>, &Vector3<f64>),
        (vd, wd): (&Vector3<f64>, &Vector3<f64>),
    ) -> PoseError {
        let pitch_only = |a: &UnitQuaternion<f64>| a.i == 0.0 && a.k == 0.0;
        if !(pitch_only(actual.attitude) && pitch_only(desired.attitude)) {
            return spatial::pose_error(actual, desired, (v, w), (vd, wd));
        }
        let r = actual.attitude.to_rotation_matrix().into_inner();
        let rd = desired.attitude.to_rotation_matrix().into_inner();
        let (c, s) = (r[(0, 0)], r[(0, 2)]);
        let (cd, sd) = (rd[(0, 0)], rd[(0, 2)]);
        // R_e = Rᵀ R_d, a rotation about y by θ_d − θ.
        let (ce, se) = (c * cd + s * sd, c * sd - s * cd);
        let dp = desired.position - actual.position;
        let ep = Vector3::new(c * dp.x - s * dp.z, dp.y, s * dp.x + c * dp.z);
        let wy = w.y;
        PoseError {
            position: ep,
            orientation: Vector3::new(0.0, angle(ce, se), 0.0),
            // −ω × e_p + R_e v_d − v with ω = ω_y e_y.
            position_rate: Vector3::new(
                -wy * ep.z + ce * vd.x + se * vd.z - v.x,
                vd.y - v.y,
                wy * ep.x - se * vd.x + ce * vd.z - v.z,
            ),
            // J_r⁻¹(e_o) is the identity on the y axis.
            orientation_rate: Vector3::new(0.0, wd.y - wy, 0.0),
        }
    }

    fn dynamics(
        &mut self,
        model: &Model,
        pose: VehiclePose<'_>,
        q: &[f64],
        zeta: &SVector<f64, N>,
        zeta_r: &SVector<f64, N>,
        zeta_r_dot: &SVector<f64, N>,
        out: &mut ControlDynamics<N>,
    ) {
        self.update::<true>(model, pose, q);
        planar::rnea_two_velocity(
            model,
            &mut self.data,
            zeta.as_slice(),
            zeta_r.as_slice(),
            zeta_r_dot.as_slice(),
            TwoVelocityOut {
                tau: out.tau.as_mut_slice(),
                unit_mass: out.unit_mass.as_mut_slice(),
                unit_coriolis: out.unit_coriolis.as_mut_slice(),
                unit_gravity: out.unit_gravity.as_mut_slice(),
            },
        );
        planar::crba(model, &mut self.data);
        out.mass.copy_from(&self.data.mass);
    }
}

/// Roll, pitch and the Euler-rate map of the pure-pitch attitude matrix `rot`, as
/// [`crate::control::redundancy::roll_pitch`] and
/// [`crate::control::redundancy::euler_rate_matrix`] give them.
#[inline]
pub(super) fn attitude(rot: &Matrix3<f64>) -> (f64, f64, Matrix3<f64>) {
    // Roll and pitch as `redundancy::roll_pitch` gives them for a rotation about y by θ:
    // roll 0 (π past ±90°, with the ZYX pitch then π − θ), and the Euler-rate map at
    // them from the matrix entries (sin roll = 0, cos roll = ±1, cos pitch = |R₂₂|).
    // atan2(±0, r22) without the call: ±0 for r22 > 0 (or +0), ±π for r22 < 0 (or −0).
    let (r21, r22) = (rot[(2, 1)], rot[(2, 2)]);
    let roll = if r21 == 0.0 && !r22.is_nan() {
        if r22 > 0.0 || (r22 == 0.0 && r22.is_sign_positive()) {
            r21
        } else {
            std::f64::consts::PI.copysign(r21)
        }
    } else {
        r21.atan2(r22)
    };
    let pitch = -asin(rot[(2, 0)].clamp(-1.0, 1.0));
    let c_roll = if rot[(2, 2)] < 0.0 { -1.0 } else { 1.0 };
    let (c_pitch, s_pitch) = (rot[(2, 2)].abs(), -rot[(2, 0)]);
    let euler_rate = Matrix3::new(
        1.0,
        0.0,
        c_roll * s_pitch / c_pitch,
        0.0,
        c_roll,
        0.0,
        0.0,
        0.0,
        c_roll / c_pitch,
    );
    (roll, pitch, euler_rate)
}
