//! The general spatial backend of the fixed-size loop: the crate's kinematics
//! ([`crate::dynamics::kinematics`]), two-velocity RNEA ([`crate::dynamics::two_velocity::rnea_two_velocity`]) and CRBA
//! ([`crate::dynamics::crba`]), with their results copied into fixed-size matrices.

use super::{Backend, ControlDynamics, PoseError, TaskKinematics, VehiclePose};
use crate::control::redundancy::{euler_rate_matrix_sin_cos, roll_pitch_with};
use crate::control::smc::right_jacobian_inverse;
use crate::control::trajectory::{rotation_vector, rotation_vector_with, TipTarget};
use crate::dynamics;
use crate::dynamics::data::Data;
use crate::dynamics::kinematics;
use crate::dynamics::two_velocity::{rnea_two_velocity, RneaScratch, TwoVelocityTerms};
use crate::model::Model;
use crate::trig::{angle, asin, TrigCache};
use nalgebra::{SVector, Vector3};

/// The joints whose sin/cos the backend caches (the fixed loop's largest arm); roll and
/// pitch take the two slots after them.
const CACHED_JOINTS: usize = 6;
const ROLL: usize = CACHED_JOINTS;
const PITCH: usize = CACHED_JOINTS + 1;

/// Spatial kinematics and dynamics on a model's [`Data`].
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
pub struct Spatial {
    data: Data,
    scratch: RneaScratch,
    /// 1 / M and 1 / V of the model's totals (0 without volume): multiplications instead
    /// of the 6 + 6 per body divisions of the centres and their Jacobians.
    inv_mass: f64,
    inv_volume: f64,
    /// sin/cos of the joint angles and of roll and pitch: the evaluations of one period
    /// lie within milliradians of each other ([`TrigCache`]). Emptied per episode.
    trig: TrigCache<{ CACHED_JOINTS + 2 }>,
}

impl Spatial {
    pub fn new(model: &Model) -> Self {
        Self {
            data: Data::new(model),
            scratch: RneaScratch::new(model),
            inv_mass: 1.0 / model.bodies.iter().map(|b| b.mass).sum::<f64>(),
            inv_volume: {
                let v: f64 = model.bodies.iter().map(|b| b.volume).sum();
                if v > 0.0 {
                    1.0 / v
                } else {
                    0.0
                }
            },
            trig: TrigCache::new(),
        }
    }

    /// [`kinematics::update`] with the joints' sin/cos from the cache.
    fn update(&mut self, model: &Model, pose: VehiclePose<'_>, q: &[f64]) {
        let rot = pose.attitude.to_rotation_matrix().into_inner();
        let trig = &mut self.trig;
        kinematics::update_with(model, &mut self.data, pose.position, &rot, q, |k, x| {
            if k < CACHED_JOINTS {
                trig.sin_cos(k, x)
            } else {
                x.sin_cos()
            }
        });
    }
}

/// The SMC's pose error (Eq. 26) of a vehicle pose against a desired one, body frame,
/// with its exact derivative: e_p = Rᵀ(p_d − p), e_o = log(Rᵀ R_d),
/// ė_p = −ω × e_p + R_e v_d − v, ė_o = J_r⁻¹(e_o)(ω_d − R_eᵀ ω), R_e = Rᵀ R_d.
pub fn pose_error(
    actual: VehiclePose<'_>,
    desired: VehiclePose<'_>,
    (v, w): (&Vector3<f64>, &Vector3<f64>),
    (vd, wd): (&Vector3<f64>, &Vector3<f64>),
) -> PoseError {
    let rot = actual.attitude.to_rotation_matrix().into_inner();
    let rot_d = desired.attitude.to_rotation_matrix().into_inner();
    let re = rot.transpose() * rot_d;
    let ep = rot.transpose() * (desired.position - actual.position);
    let eo = rotation_vector(&re);
    PoseError {
        position: ep,
        orientation: eo,
        position_rate: -w.cross(&ep) + re * vd - v,
        orientation_rate: right_jacobian_inverse(&eo) * (wd - re.transpose() * w),
    }
}

impl<const N: usize> Backend<N> for Spatial {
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
        self.update(model, pose, q);
        let data = &self.data;
        let tip = kinematics::end_effector(model, data);
        let ep = target.position - tip.pos;
        let eo = rotation_vector_with(&(target.rotation * tip.rot.transpose()), |s, w| angle(w, s));
        out.error = [ep.x, ep.y, ep.z, eo.x, eo.y, eo.z];
        // Tool and centre Jacobians (as `kinematics::jacobian` and
        // `redundancy::center_jacobians`).
        let base = data.world[0];
        let (inv_m, inv_v) = (self.inv_mass, self.inv_volume);
        let buoyant = inv_v > 0.0;
        // Each body's centres of gravity and buoyancy in the earth frame, transformed once
        // for both sums below (N = 6 + joints > bodies).
        let nb = model.bodies.len();
        debug_assert!(nb <= N);
        let centres: [(Vector3<f64>, Vector3<f64>); N] = std::array::from_fn(|i| {
            if i < nb {
                let (b, w) = (&model.bodies[i], &data.world[i]);
                (w.transform_point(&b.com), w.transform_point(&b.cob))
            } else {
                (Vector3::zeros(), Vector3::zeros())
            }
        });
        let (mut mc, mut vb) = (Vector3::zeros(), Vector3::zeros());
        for (b, (com, cob)) in model.bodies.iter().zip(centres.iter()) {
            mc += com * b.mass;
            vb += cob * b.volume;
        }
        let r_cg = mc * inv_m;
        let r_cb = if buoyant { vb * inv_v } else { base.pos };
        let r = tip.pos - base.pos;
        for (k, &i) in model.free_vehicle.iter().enumerate() {
            let (lin, ang, d) = if i < 3 {
                (
                    base.rot.column(i).into_owned(),
                    Vector3::zeros(),
                    Vector3::zeros(),
                )
            } else {
                let e = base.rot.column(i - 3).into_owned();
                (e.cross(&r), e, e.cross(&(r_cg - r_cb)))
            };
            out.jac.fixed_view_mut::<3, 1>(0, k).copy_from(&lin);
            out.jac.fixed_view_mut::<3, 1>(3, k).copy_from(&ang);
            out.jd.fixed_view_mut::<3, 1>(0, k).copy_from(&d);
        }
        let nf = model.nfree_vehicle();
        let (mut sm, mut sv) = (Vector3::zeros(), Vector3::zeros());
        let (mut m_sub, mut v_sub) = (0.0, 0.0);
        for i in (1..nb).rev() {
            let b = &model.bodies[i];
            let w = &data.world[i];
            let (com, cob) = &centres[i];
            sm += com * b.mass;
            sv += cob * b.volume;
            m_sub += b.mass;
            v_sub += b.volume;
            let axis = w.rot * model.joints[i - 1].axis;
            let cg = axis.cross(&(sm - w.pos * m_sub)) * inv_m;
            let cb = if buoyant {
                axis.cross(&(sv - w.pos * v_sub)) * inv_v
            } else {
                Vector3::zeros()
            };
            let col = nf + i - 1;
            out.jac
                .fixed_view_mut::<3, 1>(0, col)
                .copy_from(&axis.cross(&(tip.pos - w.pos)));
            out.jac.fixed_view_mut::<3, 1>(3, col).copy_from(&axis);
            out.jd.fixed_view_mut::<3, 1>(0, col).copy_from(&(cg - cb));
        }
        out.d = r_cg - r_cb;
        out.lever = (model.free_vehicle == [0, 1, 2, 3, 4, 5]).then_some(r);
        if out.attitude {
            // As `roll_pitch` and `euler_rate_matrix`, with the series of `trig` for the
            // small angles and the cache's sin/cos.
            (out.roll, out.pitch) = roll_pitch_with(&base.rot, |y, x| angle(x, y), asin);
            let t = &mut self.trig;
            out.euler_rate =
                euler_rate_matrix_sin_cos(t.sin_cos(ROLL, out.roll), t.sin_cos(PITCH, out.pitch));
        }
    }

    fn pose_error(
        &self,
        actual: VehiclePose<'_>,
        desired: VehiclePose<'_>,
        twist: (&Vector3<f64>, &Vector3<f64>),
        twist_desired: (&Vector3<f64>, &Vector3<f64>),
    ) -> PoseError {
        pose_error(actual, desired, twist, twist_desired)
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
        self.update(model, pose, q);
        let data = &mut self.data;
        rnea_two_velocity(
            model,
            data,
            &mut self.scratch,
            zeta.as_slice(),
            zeta_r.as_slice(),
            zeta_r_dot.as_slice(),
            TwoVelocityTerms::ALL,
            out.tau.as_mut_slice(),
        );
        let sc = &self.scratch;
        out.unit_mass.copy_from_slice(sc.unit_mass.as_slice());
        out.unit_coriolis
            .copy_from_slice(sc.unit_coriolis.as_slice());
        out.unit_gravity.copy_from_slice(sc.unit_gravity.as_slice());
        dynamics::crba(model, data);
        out.mass.copy_from(&data.mass);
    }
}
