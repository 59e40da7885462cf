//! Forward kinematics: body and end-effector poses in the earth frame, the end-effector
//! Jacobian with respect to ζ, and the whole-system centres of gravity and buoyancy.
//!
//! A configuration is the vehicle position `pos` (earth frame NED, m), its attitude `rot`
//! (body → earth rotation matrix) and the joint angles `q` (rad, length n).

use crate::dynamics::data::Data;
use crate::model::Model;
use crate::spatial::{axis_rotation_sin_cos, Pose};
use nalgebra::{DMatrix, Matrix3, Rotation3, Vector3};

/// Fill `data.local` and `data.world` for a configuration.
pub fn update(model: &Model, data: &mut Data, pos: &Vector3<f64>, rot: &Matrix3<f64>, q: &[f64]) {
    update_with(model, data, pos, rot, q, |_, x| x.sin_cos());
}

/// [`update`] with each joint rotation's (sin q_k, cos q_k) from `sin_cos(k, q_k)` (joint
/// k, rad), e.g. a [`crate::trig::TrigCache`]; with libm's `sin_cos` it is [`update`] bit
/// for bit.
pub fn update_with(
    model: &Model,
    data: &mut Data,
    pos: &Vector3<f64>,
    rot: &Matrix3<f64>,
    q: &[f64],
    mut sin_cos: impl FnMut(usize, f64) -> (f64, f64),
) {
    debug_assert_eq!(q.len(), model.njoints());
    data.world[0] = Pose::new(*rot, *pos);
    for (k, j) in model.joints.iter().enumerate() {
        let i = k + 1;
        let turn = if q[k] != 0.0 {
            axis_rotation_sin_cos(&j.axis, sin_cos(k, q[k]))
        } else {
            Matrix3::identity()
        };
        let local = Pose::new(j.origin.rot * turn, j.origin.pos);
        data.local[i] = local;
        data.world[i] = data.world[i - 1].compose(&local);
    }
}

/// [`update`] from η = [x, y, z, φ, θ, ψ] (m, rad; earth frame, ZYX Euler, as
/// [`crate::State::from_eta`]) and joint angles `q`.
pub fn update_eta(model: &Model, data: &mut Data, eta: &[f64; 6], q: &[f64]) {
    let rot = *Rotation3::from_euler_angles(eta[3], eta[4], eta[5]).matrix();
    update(model, data, &Vector3::new(eta[0], eta[1], eta[2]), &rot, q);
}

/// End-effector frame in the earth frame (after [`update`]).
pub fn end_effector(model: &Model, data: &Data) -> Pose {
    data.world[data.world.len() - 1].compose(&model.tip)
}

/// End-effector Jacobian (after [`update`]): `out` (6 x ndof) maps ζ to the earth-frame
/// tip velocity [ṗ_tip; ω_tip] (m/s; rad/s).
pub fn jacobian(model: &Model, data: &Data, out: &mut DMatrix<f64>) {
    debug_assert_eq!(out.shape(), (6, model.ndof()));
    let tip = end_effector(model, data).pos;
    let base = &data.world[0];
    let r = tip - base.pos;
    for (k, &i) in model.free_vehicle.iter().enumerate() {
        let (lin, ang) = if i < 3 {
            (base.rot.column(i).into_owned(), Vector3::zeros())
        } else {
            let e = base.rot.column(i - 3).into_owned();
            (e.cross(&r), e)
        };
        out.fixed_view_mut::<3, 1>(0, k).copy_from(&lin);
        out.fixed_view_mut::<3, 1>(3, k).copy_from(&ang);
    }
    let nf = model.nfree_vehicle();
    for (k, j) in model.joints.iter().enumerate() {
        let w = &data.world[k + 1];
        let axis = w.rot * j.axis;
        out.fixed_view_mut::<3, 1>(0, nf + k)
            .copy_from(&axis.cross(&(tip - w.pos)));
        out.fixed_view_mut::<3, 1>(3, nf + k).copy_from(&axis);
    }
}

/// Whole-system centre of gravity and centre of buoyancy in the earth frame, m (after
/// [`update`]). With no displaced volume the centre of buoyancy is the vehicle origin.
pub fn centers(model: &Model, data: &Data) -> (Vector3<f64>, Vector3<f64>) {
    let (mut mc, mut vb) = (Vector3::zeros(), Vector3::zeros());
    let (mut m, mut v) = (0.0, 0.0);
    for (b, w) in model.bodies.iter().zip(data.world.iter()) {
        mc += w.transform_point(&b.com) * b.mass;
        vb += w.transform_point(&b.cob) * b.volume;
        m += b.mass;
        v += b.volume;
    }
    let cb = if v > 0.0 { vb / v } else { data.world[0].pos };
    (mc / m, cb)
}

/// Gravity + buoyancy potential energy (J) relative to z = 0 (after [`update`]):
/// V = g Σ (ρ ∇_i z_B,i − m_i z_G,i) with z down.
pub fn potential_energy(model: &Model, data: &Data) -> f64 {
    let (rho, g) = (model.env.rho, model.env.g);
    model
        .bodies
        .iter()
        .zip(data.world.iter())
        .map(|(b, w)| {
            g * (rho * b.volume * w.transform_point(&b.cob).z
                - b.mass * w.transform_point(&b.com).z)
        })
        .sum()
}
