//! The two-velocity inverse dynamics of the sliding-mode controller (Slotine–Li):
//! M ζ̇_r + C(q, ζ) ζ_r + D(ζ) ζ_r + G with the Coriolis factorisation that makes Ṁ − 2C
//! skew-symmetric, and the terms of a unit point mass at the tool (for the payload bound
//! of Eq. 34). With ζ_r = ζ it is the plant's RNEA ([`crate::dynamics::rnea`]). The in-plane
//! form is `crate::dynamics::planar::rnea_two_velocity`.

use crate::dynamics::{self, data::Data};
use crate::model::Model;
use crate::spatial::{ang, cross_force, cross_motion, rigid_inertia, stack};
use nalgebra::{DVector, Matrix3, Vector3, Vector6};

/// Which terms [`rnea_two_velocity`] includes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TwoVelocityTerms {
    /// M ζ̇_r + C(q, ζ) ζ_r (rigid and added mass).
    pub inertial: bool,
    /// D(ζ) ζ_r (vehicle damping, link drag).
    pub damping: bool,
    /// G (gravity and buoyancy).
    pub restoring: bool,
}

impl TwoVelocityTerms {
    pub const ALL: Self = Self {
        inertial: true,
        damping: true,
        restoring: true,
    };
}

/// Scratch of the two-velocity RNEA (allocated once per model).
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
pub struct RneaScratch {
    v: Vec<Vector6<f64>>,
    w: Vec<Vector6<f64>>,
    /// J_i ζ̇_r and J̇_i ζ_r parts of the reference acceleration.
    acc: Vec<Vector6<f64>>,
    avel: Vec<Vector6<f64>>,
    f: Vec<Vector6<f64>>,
    vf: DVector<f64>,
    wf: DVector<f64>,
    af: DVector<f64>,
    tau: DVector<f64>,
    /// Unit point mass at the tool origin: M₁ζ̇_r, C₁(ζ)ζ_r and G₁ (ndof each).
    pub unit_mass: DVector<f64>,
    pub unit_coriolis: DVector<f64>,
    pub unit_gravity: DVector<f64>,
}

impl RneaScratch {
    pub fn new(model: &Model) -> Self {
        let nb = model.bodies.len();
        let nfull = 6 + model.njoints();
        let n = model.ndof();
        Self {
            v: vec![Vector6::zeros(); nb],
            w: vec![Vector6::zeros(); nb],
            acc: vec![Vector6::zeros(); nb],
            avel: vec![Vector6::zeros(); nb],
            f: vec![Vector6::zeros(); nb],
            vf: DVector::zeros(nfull),
            wf: DVector::zeros(nfull),
            af: DVector::zeros(nfull),
            tau: DVector::zeros(nfull),
            unit_mass: DVector::zeros(n),
            unit_coriolis: DVector::zeros(n),
            unit_gravity: DVector::zeros(n),
        }
    }
}

/// The skew body Coriolis term K(I, v) w = v ×* (I w) + I (v × w): K(I, v) v = v ×* I v
/// and wᵀ K(I, v) w = 0.
#[inline]
fn body_coriolis(i: &nalgebra::Matrix6<f64>, v: &Vector6<f64>, w: &Vector6<f64>) -> Vector6<f64> {
    cross_force(v, &(i * w)) + i * cross_motion(v, w)
}

/// Two-velocity strip-theory drag D(v) w: [`crate::model::hydro::cylinder_drag_two_velocity`].
pub use crate::model::hydro::cylinder_drag_two_velocity as drag_two_velocity;

/// Two-velocity inverse dynamics (after [`kinematics::update`](crate::dynamics::kinematics::update)) into `out` (ndof):
/// M ζ̇_r + C(q, ζ) ζ_r + D(ζ) ζ_r + G for reduced ζ (actual), ζ_r and ζ̇_r (ndof each),
/// with the terms in `terms`. With ζ_r = ζ this is [`dynamics::rnea`]. Also fills the
/// unit-payload terms of `scratch` (M₁ζ̇_r, C₁(ζ)ζ_r, G₁ for 1 kg at the tool origin).
#[allow(clippy::too_many_arguments)]
pub fn rnea_two_velocity(
    model: &Model,
    data: &Data,
    sc: &mut RneaScratch,
    zeta: &[f64],
    zeta_r: &[f64],
    zeta_r_dot: &[f64],
    terms: TwoVelocityTerms,
    out: &mut [f64],
) {
    let env = &model.env;
    let nb = model.bodies.len();
    dynamics::expand(model, zeta, sc.vf.as_mut_slice());
    dynamics::expand(model, zeta_r, sc.wf.as_mut_slice());
    dynamics::expand(model, zeta_r_dot, sc.af.as_mut_slice());
    let gravity_earth = Vector3::new(0.0, 0.0, env.g);
    let still_water = env.current == Vector3::zeros();
    for i in 0..nb {
        if i == 0 {
            sc.v[0] = Vector6::from_column_slice(&sc.vf.as_slice()[..6]);
            sc.w[0] = Vector6::from_column_slice(&sc.wf.as_slice()[..6]);
            sc.acc[0] = Vector6::from_column_slice(&sc.af.as_slice()[..6]);
            sc.avel[0] = Vector6::zeros();
        } else {
            let s = stack(&Vector3::zeros(), &model.joints[i - 1].axis);
            let (qd, qrd, qrdd) = (sc.vf[5 + i], sc.wf[5 + i], sc.af[5 + i]);
            let x = &data.local[i];
            sc.v[i] = x.motion_to_child(&sc.v[i - 1]) + s * qd;
            sc.w[i] = x.motion_to_child(&sc.w[i - 1]) + s * qrd;
            sc.acc[i] = x.motion_to_child(&sc.acc[i - 1]) + s * qrdd;
            // d/dt of J_i(q) applied to ζ_r: Ẋ w_λ = (X w_λ) × (S q̇).
            sc.avel[i] =
                x.motion_to_child(&sc.avel[i - 1]) + cross_motion(&(sc.w[i] - s * qrd), &(s * qd));
        }
        let body = &model.bodies[i];
        let rot = data.world[i].rot;
        let (v, w) = (sc.v[i], sc.w[i]);
        let mut f = Vector6::zeros();
        if terms.inertial {
            f += body.inertia * (sc.acc[i] + sc.avel[i]);
        }
        // In still water the relative velocities are the velocities, and the rigid and
        // added-mass Coriolis terms are one term of the total inertia (K is linear in I).
        let (vr, wr) = if still_water {
            if terms.inertial {
                f += body_coriolis(&body.inertia, &v, &w);
            }
            (v, w)
        } else {
            let vc = rot.transpose() * env.current;
            let vc6 = stack(&vc, &Vector3::zeros());
            let (vr, wr) = (v - vc6, w - vc6);
            if terms.inertial {
                f += body_coriolis(&body.inertia_rb, &v, &w);
                f += body_coriolis(&body.added_mass, &vr, &wr);
                f += body.added_mass * stack(&ang(&v).cross(&vc), &Vector3::zeros());
            }
            (vr, wr)
        };
        if terms.damping {
            if i == 0 {
                for k in 0..6 {
                    let d = model.linear_damping[k] + model.quadratic_damping[k] * vr[k].abs();
                    f[k] += d * wr[k];
                }
            } else {
                f -= drag_two_velocity(&model.cylinders[i - 1], &vr, &wr, env.rho);
            }
        }
        if terms.restoring {
            let gb = rot.transpose() * gravity_earth;
            let fg = gb * body.mass;
            let fb = -gb * (env.rho * body.volume);
            f -= stack(&(fg + fb), &(body.com.cross(&fg) + body.cob.cross(&fb)));
        }
        sc.f[i] = f;
    }
    project(model, data, &mut sc.f, &mut sc.tau, out);
    if terms.damping {
        // Viscous joint friction: D(ζ) ζ_r has b q̇_r on the joint rows.
        let nf = model.nfree_vehicle();
        for (k, j) in model.joints.iter().enumerate() {
            out[nf + k] += j.damping * zeta_r[nf + k];
        }
    }

    // Unit point mass at the tool origin of the last body.
    let last = nb - 1;
    let c = model.tip.pos;
    let ip = rigid_inertia(1.0, &c, &Matrix3::zeros());
    let (v, w) = (sc.v[last], sc.w[last]);
    let gb = data.world[last].rot.transpose() * gravity_earth;
    let mut wrenches = [
        ip * sc.acc[last],
        ip * sc.avel[last] + body_coriolis(&ip, &v, &w),
        -stack(&gb, &c.cross(&gb)),
    ];
    // The three wrenches act on the last body alone: one backward pass carries them down
    // the chain together (as `project` would each, with every other body's wrench zero).
    let nf = model.nfree_vehicle();
    let mut dst = [
        sc.unit_mass.as_mut_slice(),
        sc.unit_coriolis.as_mut_slice(),
        sc.unit_gravity.as_mut_slice(),
    ];
    for i in (1..nb).rev() {
        let axis = &model.joints[i - 1].axis;
        for (f, out) in wrenches.iter_mut().zip(dst.iter_mut()) {
            out[nf + i - 1] = axis.dot(&ang(f));
            *f = data.local[i].force_to_parent(f);
        }
    }
    for (f, out) in wrenches.iter().zip(dst.iter_mut()) {
        for (o, &k) in out.iter_mut().zip(model.free_vehicle.iter()) {
            *o = f[k];
        }
    }
}

/// Backward pass: body wrenches → reduced generalised forces (consumes `f`).
fn project(
    model: &Model,
    data: &Data,
    f: &mut [Vector6<f64>],
    tau: &mut DVector<f64>,
    out: &mut [f64],
) {
    for i in (1..f.len()).rev() {
        let fi = f[i];
        tau[5 + i] = model.joints[i - 1].axis.dot(&ang(&fi));
        let fp = data.local[i].force_to_parent(&fi);
        f[i - 1] += fp;
    }
    tau.as_mut_slice()[..6].copy_from_slice(f[0].as_slice());
    for (k, o) in out.iter_mut().enumerate() {
        *o = tau[model.full_index(k)];
    }
}
