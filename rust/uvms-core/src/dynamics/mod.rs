//! Coupled vehicle–manipulator dynamics in body-frame quasi-velocities (paper Eq. 14):
//!
//! M(q) ζ̇ + C(q, ζ) ζ + D(q, ζ) ζ + G(q, η) = τ,   ζ = [ν_free, q̇],  τ = [τ_v,free, τ_m].
//!
//! * [`rnea`]: recursive Newton–Euler (inverse dynamics) over the floating base and arm.
//!   Each body's generalised inertia is rigid + added mass, so the added-mass Coriolis and
//!   centripetal terms (C_A, Eq. 5) come from the same spatial cross product as the rigid
//!   ones (Kirchhoff's equations), evaluated on the velocity relative to the current.
//!   Gravity acts at each centre of gravity, buoyancy at each centre of buoyancy (Eq. 7);
//!   vehicle damping is Eq. 6 on the relative velocity; link drag is strip theory; joints
//!   have viscous friction.
//! * [`crba`]: composite-rigid-body mass matrix.
//! * [`forward`]: ζ̇ = M⁻¹(τ − h) by Cholesky.
//!
//! [`crba`], [`bias`] and so [`forward`] run the in-plane algorithms of [`crate::dynamics::planar`]
//! when the model and configuration are planar (the paper's planar UVMS), with results
//! equal to the spatial ones ([`crba_spatial`], [`bias_spatial`]) to rounding.
//!
//! Call [`crate::dynamics::kinematics::update`] for the configuration first; all functions then work
//! on that configuration in `data`.

pub mod data;
pub mod kinematics;
pub mod planar;
pub mod planar_lanes;
pub mod two_velocity;

use crate::dynamics::data::Data;
use crate::error::DynamicsError;
use crate::model::hydro::cylinder_drag;
use crate::model::Model;

use crate::spatial::{ang, cross_force, cross_motion, stack};
use nalgebra::{Cholesky, DMatrix, SMatrix, SVector, Vector3, Vector6};

/// Which forces [`rnea`] includes besides the inertial M ζ̇ term.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Terms {
    /// Velocity-dependent terms: Coriolis/centripetal (rigid and added mass), damping, drag.
    pub motion: bool,
    /// Gravity and buoyancy.
    pub restoring: bool,
}

impl Terms {
    pub const ALL: Terms = Terms {
        motion: true,
        restoring: true,
    };
    pub const RESTORING: Terms = Terms {
        motion: false,
        restoring: true,
    };
    pub const INERTIA: Terms = Terms {
        motion: false,
        restoring: false,
    };
}

/// Expand reduced ζ-shaped `reduced` (ndof) into the full [ν (6), q̇ (n)] vector `full`.
pub fn expand(model: &Model, reduced: &[f64], full: &mut [f64]) {
    full[..6].iter_mut().for_each(|x| *x = 0.0);
    for (k, r) in reduced.iter().enumerate() {
        full[model.full_index(k)] = *r;
    }
}

/// Inverse dynamics by RNEA over the full [ν, q̇] coordinates: writes into
/// `data.tau_full` (6 + n) the generalised force that produces full acceleration
/// `zeta_dot_full` at full velocity `zeta_full`, with the forces selected by `terms`.
pub(crate) fn rnea_full(model: &Model, data: &mut Data, terms: Terms) {
    let env = &model.env;
    let nb = model.bodies.len();
    let gravity_earth = Vector3::new(0.0, 0.0, env.g);
    let still_water = env.current == Vector3::zeros();
    for i in 0..nb {
        let (v, a) = if i == 0 {
            let v = Vector6::from_column_slice(&data.zeta_full.as_slice()[..6]);
            let a = Vector6::from_column_slice(&data.zeta_dot_full.as_slice()[..6]);
            (v, a)
        } else {
            let axis = model.joints[i - 1].axis;
            let qd = data.zeta_full[5 + i];
            let qdd = data.zeta_dot_full[5 + i];
            let s = stack(&Vector3::zeros(), &axis);
            let x = &data.local[i];
            let v = x.motion_to_child(&data.vel[i - 1]) + s * qd;
            let a = x.motion_to_child(&data.acc[i - 1]) + s * qdd + cross_motion(&v, &(s * qd));
            (v, a)
        };
        data.vel[i] = v;
        data.acc[i] = a;
        let body = &model.bodies[i];
        let mut f = body.inertia * a;
        let rot = data.world[i].rot;
        if terms.motion {
            let vr = if still_water {
                f += cross_force(&v, &(body.inertia * v));
                v
            } else {
                let vc = rot.transpose() * env.current;
                let vr = v - stack(&vc, &Vector3::zeros());
                f += cross_force(&v, &(body.inertia_rb * v));
                f += cross_force(&vr, &(body.added_mass * vr));
                // Fluid acceleration seen in the body frame: ν̇_r = ν̇ + [ω × v_c; 0].
                f += body.added_mass * stack(&ang(&v).cross(&vc), &Vector3::zeros());
                vr
            };
            if i == 0 {
                for k in 0..6 {
                    let d = model.linear_damping[k] + model.quadratic_damping[k] * vr[k].abs();
                    f[k] += d * vr[k];
                }
            } else {
                f -= cylinder_drag(&model.cylinders[i - 1], &vr, env.rho);
            }
        }
        if terms.restoring {
            let gb = rot.transpose() * gravity_earth;
            let fg = gb * body.mass;
            let fb = -gb * (env.rho * body.volume);
            f -= stack(&(fg + fb), &(body.com.cross(&fg) + body.cob.cross(&fb)));
        }
        data.force[i] = f;
    }
    for i in (1..nb).rev() {
        let f = data.force[i];
        let joint = &model.joints[i - 1];
        data.tau_full[5 + i] = joint.axis.dot(&ang(&f));
        if terms.motion {
            data.tau_full[5 + i] += joint.damping * data.zeta_full[5 + i];
        }
        let fp = data.local[i].force_to_parent(&f);
        data.force[i - 1] += fp;
    }
    let f0 = data.force[0];
    data.tau_full.as_mut_slice()[..6].copy_from_slice(f0.as_slice());
}

/// Reduced inverse dynamics: τ (ndof, written to `out`) = M ζ̇ + h for reduced `zeta`,
/// `zeta_dot` (ndof each), with the forces in `terms`.
pub fn rnea(
    model: &Model,
    data: &mut Data,
    zeta: &[f64],
    zeta_dot: &[f64],
    terms: Terms,
    out: &mut [f64],
) {
    expand(model, zeta, data.zeta_full.as_mut_slice());
    expand(model, zeta_dot, data.zeta_dot_full.as_mut_slice());
    rnea_full(model, data, terms);
    for (k, o) in out.iter_mut().enumerate() {
        *o = data.tau_full[model.full_index(k)];
    }
}

/// Bias forces h = C ζ + D ζ + G (ndof) into `data.bias`, for reduced velocity `zeta`.
pub fn bias(model: &Model, data: &mut Data, zeta: &[f64]) {
    if planar::applies(model, data) {
        planar::sync_from_spatial(data);
        planar::bias(model, data, zeta);
    } else {
        bias_spatial(model, data, zeta);
    }
}

/// [`bias`] by the spatial RNEA, whatever the model.
pub fn bias_spatial(model: &Model, data: &mut Data, zeta: &[f64]) {
    expand(model, zeta, data.zeta_full.as_mut_slice());
    data.zeta_dot_full.fill(0.0);
    rnea_full(model, data, Terms::ALL);
    for k in 0..model.ndof() {
        data.bias[k] = data.tau_full[model.full_index(k)];
    }
}

/// Composite-rigid-body algorithm: the reduced mass matrix (rigid + added mass, ndof x ndof,
/// symmetric positive definite) into `data.mass`.
pub fn crba(model: &Model, data: &mut Data) {
    if planar::applies(model, data) {
        planar::sync_from_spatial(data);
        planar::crba(model, data);
    } else {
        crba_spatial(model, data);
    }
}

/// [`crba`] by the spatial algorithm, whatever the model; also fills the full mass matrix
/// over [ν (6), q̇ (n)] into `data.mass_full`.
pub fn crba_spatial(model: &Model, data: &mut Data) {
    let nb = model.bodies.len();
    for i in 0..nb {
        data.composite[i] = model.bodies[i].inertia;
    }
    for i in (1..nb).rev() {
        let ic = data.local[i].inertia_to_parent(&data.composite[i]);
        data.composite[i - 1] += ic;
    }
    let m = &mut data.mass_full;
    m.fixed_view_mut::<6, 6>(0, 0).copy_from(&data.composite[0]);
    for i in 1..nb {
        let col = 5 + i;
        let s = stack(&Vector3::zeros(), &model.joints[i - 1].axis);
        let mut f = data.composite[i] * s;
        m[(col, col)] = s.dot(&f);
        let mut j = i;
        while j > 0 {
            f = data.local[j].force_to_parent(&f);
            j -= 1;
            if j > 0 {
                let v = model.joints[j - 1].axis.dot(&ang(&f));
                m[(5 + j, col)] = v;
                m[(col, 5 + j)] = v;
            } else {
                for r in 0..6 {
                    m[(r, col)] = f[r];
                    m[(col, r)] = f[r];
                }
            }
        }
    }
    let n = model.ndof();
    for a in 0..n {
        for b in 0..n {
            data.mass[(a, b)] = data.mass_full[(model.full_index(a), model.full_index(b))];
        }
    }
}

/// Solve `data.mass · x = data.rhs` in place (x into `data.rhs`) by Cholesky, without
/// allocating. The common sizes (the presets' 6 and 9 DOFs, and small arms) use
/// nalgebra's fixed-size factorisation; others its dynamic one.
pub(crate) fn solve_mass(data: &mut Data) -> Result<(), DynamicsError> {
    match data.mass.nrows() {
        4 => solve_fixed::<4>(data),
        5 => solve_fixed::<5>(data),
        6 => solve_fixed::<6>(data),
        7 => solve_fixed::<7>(data),
        8 => solve_fixed::<8>(data),
        9 => solve_fixed::<9>(data),
        10 => solve_fixed::<10>(data),
        12 => solve_fixed::<12>(data),
        _ => solve_dynamic(data),
    }?;
    if data.rhs.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(DynamicsError::NonFinite)
    }
}

fn solve_fixed<const N: usize>(data: &mut Data) -> Result<(), DynamicsError> {
    let m = SMatrix::<f64, N, N>::from_fn(|i, j| data.mass[(i, j)]);
    let ch = m.cholesky().ok_or(DynamicsError::NotPositiveDefinite)?;
    let mut b = SVector::<f64, N>::from_fn(|i, _| data.rhs[i]);
    ch.solve_mut(&mut b);
    data.rhs.copy_from_slice(b.as_slice());
    Ok(())
}

fn solve_dynamic(data: &mut Data) -> Result<(), DynamicsError> {
    let mut work = std::mem::replace(&mut data.chol, DMatrix::zeros(0, 0));
    work.copy_from(&data.mass);
    match Cholesky::new(work) {
        Some(ch) => {
            ch.solve_mut(&mut data.rhs);
            data.chol = ch.unpack();
            Ok(())
        }
        None => {
            data.chol = DMatrix::zeros(data.mass.nrows(), data.mass.ncols());
            Err(DynamicsError::NotPositiveDefinite)
        }
    }
}

/// Forward dynamics: ζ̇ = M⁻¹(τ − h) for reduced `zeta` and `tau` (ndof each), into `out`.
/// Planar models and configurations use the in-plane articulated-body algorithm
/// ([`planar::forward`]); others [`forward_spatial`]. `data.mass` and `data.bias` are
/// scratch afterwards: call [`crba`] or [`bias`] for them.
pub fn forward(
    model: &Model,
    data: &mut Data,
    zeta: &[f64],
    tau: &[f64],
    out: &mut [f64],
) -> Result<(), DynamicsError> {
    if planar::applies(model, data) {
        planar::sync_from_spatial(data);
        planar::forward(model, data, zeta, tau, out)
    } else {
        forward_spatial(model, data, zeta, tau, out)
    }
}

/// [`forward`] by the spatial CRBA, RNEA and a Cholesky solve, whatever the model; also
/// leaves M in `data.mass` and h in `data.bias`.
pub fn forward_spatial(
    model: &Model,
    data: &mut Data,
    zeta: &[f64],
    tau: &[f64],
    out: &mut [f64],
) -> Result<(), DynamicsError> {
    crba_spatial(model, data);
    bias_spatial(model, data, zeta);
    for ((r, t), b) in data.rhs.iter_mut().zip(tau).zip(data.bias.iter()) {
        *r = t - b;
    }
    solve_mass(data)?;
    out.copy_from_slice(data.rhs.as_slice());
    Ok(())
}

/// Kinetic energy ½ ζᵀ M ζ (J), rigid plus added mass (after [`crba`]).
pub fn kinetic_energy(data: &Data, zeta: &[f64]) -> f64 {
    let n = zeta.len();
    let mut e = 0.0;
    for a in 0..n {
        for b in 0..n {
            e += zeta[a] * data.mass[(a, b)] * zeta[b];
        }
    }
    0.5 * e
}
