//! In-plane dynamics for models whose motion stays in the vehicle's x–z plane (the paper's
//! planar UVMS: surge, heave, pitch and pitch joints).
//!
//! When every motion is in the plane, the reduced dynamics over ζ = [u, w, q, q̇] involve
//! only the in-plane components of the spatial quantities: twists [v_x, v_z, ω_y],
//! wrenches [f_x, f_z, n_y] and the matching 3x3 blocks of the 6x6 inertias. This is exact,
//! not an approximation: for an in-plane twist v, the in-plane rows of the spatial
//! transforms, of `v ×` and `v ×*`, and of `I v` depend only on the in-plane components, so
//! the out-of-plane ones (roll and yaw moments, sway forces: constraint forces of the
//! planar model) drop out of Sᵀ(…) exactly. The same algorithms (RNEA, CRBA) then run on
//! 3-vectors and 3x3 matrices instead of 6-vectors and 6x6 matrices, about four times
//! fewer operations, and forward dynamics by a floating-base articulated-body algorithm
//! (no mass matrix, no Cholesky). Results equal the spatial path to rounding (tested).
//!
//! [`applies`] decides, per evaluation, whether a model and configuration are planar in
//! this exact sense (conservatively: it also asks for a pure-pitch vehicle attitude);
//! [`crate::dynamics::forward`], [`crate::dynamics::crba`], [`crate::dynamics::bias`] and
//! the [`crate::Stepper`] dispatch here when they are and use the spatial algorithms
//! otherwise.
//!
//! Ordering: an in-plane 3-vector is `[x, z, θ]`, the components 0, 2 and 4 of a
//! linear-first spatial 6-vector (body frame); θ is the rotation about +y, nose-up.

use crate::dynamics::data::Data;
use crate::dynamics::Terms;
use crate::error::DynamicsError;
use crate::model::hydro::Cylinder;
use crate::model::Model;
use crate::spatial::Pose;
use nalgebra::{Matrix3, Matrix6, Vector3};

/// Indices of [v_x, v_z, ω_y] in a linear-first spatial 6-vector.
pub const PLANE: [usize; 3] = [0, 2, 4];

/// Gauss–Legendre nodes and weights on [−1, 1] (as in [`crate::model::hydro`]).
pub(crate) const GL_X: [f64; 3] = [-0.774_596_669_241_483_4, 0.0, 0.774_596_669_241_483_4];
pub(crate) const GL_W: [f64; 3] = [5.0 / 9.0, 8.0 / 9.0, 5.0 / 9.0];

/// One body's in-plane scratch (see [`PlanarData`]).
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, Default)]
pub(crate) struct BodyScratch {
    /// The body in its parent's frame (unused for the vehicle) and in the earth frame.
    pub local: Pose2,
    pub world: Pose2,
    /// Twist, spatial acceleration and wrench (body frame, at the origin).
    pub vel: Vector3<f64>,
    pub acc: Vector3<f64>,
    pub force: Vector3<f64>,
    /// Composite (CRBA) or articulated (ABA) inertia.
    pub inertia: Matrix3<f64>,
    /// Two-velocity RNEA: the reference twist and the J̇ζ_r part of the acceleration.
    w: Vector3<f64>,
    avel: Vector3<f64>,
    /// ABA: velocity-product acceleration c, U = I^A s, D = sᵀU, u = τ − sᵀp^A.
    c: Vector3<f64>,
    u_vec: Vector3<f64>,
    d: f64,
    u: f64,
}

/// Per-thread scratch for the in-plane algorithms (part of [`Data`]): one record per body,
/// filled by [`update`] or [`sync_from_spatial`] (poses) and by the algorithms.
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
pub(crate) struct PlanarData {
    pub bodies: Vec<BodyScratch>,
}

impl PlanarData {
    pub fn new(nbodies: usize) -> Self {
        Self {
            bodies: vec![BodyScratch::default(); nbodies],
        }
    }
}

/// Whether the rotation `r` is about the y axis: the entries coupling y to x and z are
/// exactly zero and r_yy > 0 (so r_yy = 1 up to rounding; −1 would be a half-turn about an
/// axis in the plane).
pub(crate) fn about_y(r: &Matrix3<f64>) -> bool {
    r[(0, 1)] == 0.0 && r[(1, 0)] == 0.0 && r[(1, 2)] == 0.0 && r[(2, 1)] == 0.0 && r[(1, 1)] > 0.0
}

/// Whether the model's structure keeps every motion in the vehicle's x–z plane: free DOFs
/// exactly surge, heave and pitch; every joint axis ±y with its origin rotated about y;
/// every link cylinder along a direction in the x–z plane; no sway current.
pub fn model_is_planar(model: &Model) -> bool {
    model.free_vehicle == [0, 2, 4]
        && model.env.current.y == 0.0
        && model
            .joints
            .iter()
            .all(|j| j.axis.x == 0.0 && j.axis.z == 0.0 && about_y(&j.origin.rot))
        && model.cylinders.iter().all(|c| c.dir.y == 0.0)
}

/// Whether the in-plane algorithms give this model's dynamics exactly at the configuration
/// in `data` (after [`crate::dynamics::kinematics::update`]): [`model_is_planar`] and the vehicle
/// attitude a pure pitch.
#[inline]
pub fn applies(model: &Model, data: &Data) -> bool {
    model_is_planar(model) && about_y(&data.world[0].rot)
}

/// The in-plane block (rows and columns [`PLANE`]) of a 6x6 linear-first spatial matrix.
#[inline]
pub fn block(m: &Matrix6<f64>) -> Matrix3<f64> {
    // Column-major: entry (r, c) is s[6 c + r].
    let s = m.as_slice();
    Matrix3::new(
        s[0], s[12], s[24], //
        s[2], s[14], s[26], //
        s[4], s[16], s[28],
    )
}

/// Solve A x = b for a symmetric positive definite 3x3 A by LDLᵀ; `None` unless A is
/// positive definite (every pivot > 0).
#[inline]
fn solve_spd3(a: &Matrix3<f64>, b: &Vector3<f64>) -> Option<Vector3<f64>> {
    let d1 = a[(0, 0)];
    if d1.is_nan() || d1 <= 0.0 {
        return None;
    }
    let (l21, l31) = (a[(1, 0)] / d1, a[(2, 0)] / d1);
    let d2 = a[(1, 1)] - l21 * l21 * d1;
    if d2.is_nan() || d2 <= 0.0 {
        return None;
    }
    let l32 = (a[(2, 1)] - l31 * l21 * d1) / d2;
    let d3 = a[(2, 2)] - l31 * l31 * d1 - l32 * l32 * d2;
    if d3.is_nan() || d3 <= 0.0 {
        return None;
    }
    let y2 = b[1] - l21 * b[0];
    let y3 = b[2] - l31 * b[0] - l32 * y2;
    let x3 = y3 / d3;
    let x2 = y2 / d2 - l32 * x3;
    let x1 = b[0] / d1 - l21 * x2 - l31 * x3;
    Some(Vector3::new(x1, x2, x3))
}

/// A planar rigid transform, child relative to parent: the x–z block
/// `[[r00, r02], [r20, r22]]` of a rotation about y (child → parent) and the x, z
/// components of the child origin in the parent, m.
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq)]
pub(crate) struct Pose2 {
    pub r00: f64,
    pub r02: f64,
    pub r20: f64,
    pub r22: f64,
    pub px: f64,
    pub pz: f64,
}

impl Default for Pose2 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Pose2 {
    pub fn identity() -> Self {
        Self {
            r00: 1.0,
            r02: 0.0,
            r20: 0.0,
            r22: 1.0,
            px: 0.0,
            pz: 0.0,
        }
    }

    /// The in-plane part of a spatial pose that rotates about y.
    #[inline]
    pub fn of(p: &Pose) -> Self {
        Self::from_parts(&p.rot, &p.pos)
    }

    /// [`Self::of`] the pose with rotation `rot` and origin `pos`.
    #[inline]
    pub fn from_parts(rot: &Matrix3<f64>, pos: &Vector3<f64>) -> Self {
        Self {
            r00: rot[(0, 0)],
            r02: rot[(0, 2)],
            r20: rot[(2, 0)],
            r22: rot[(2, 2)],
            px: pos.x,
            pz: pos.z,
        }
    }

    /// Composition `self ∘ child` (the grandchild in this pose's parent).
    #[inline]
    pub fn compose(&self, c: &Pose2) -> Pose2 {
        Pose2 {
            r00: self.r00 * c.r00 + self.r02 * c.r20,
            r02: self.r00 * c.r02 + self.r02 * c.r22,
            r20: self.r20 * c.r00 + self.r22 * c.r20,
            r22: self.r20 * c.r02 + self.r22 * c.r22,
            px: self.r00 * c.px + self.r02 * c.pz + self.px,
            pz: self.r20 * c.px + self.r22 * c.pz + self.pz,
        }
    }

    /// An earth-frame vector (x, z components; y is irrelevant for a rotation about y) in
    /// this frame's coordinates: Rᵀ e.
    #[inline]
    pub fn earth_to_body(&self, ex: f64, ez: f64) -> (f64, f64) {
        (self.r00 * ex + self.r20 * ez, self.r02 * ex + self.r22 * ez)
    }

    /// Parent twist → child twist (in-plane rows of `Pose::motion_to_child`).
    #[inline]
    fn motion_to_child(&self, v: &Vector3<f64>) -> Vector3<f64> {
        // Rᵀ (v + ω e_y × p), e_y × p = (p_z, −p_x) in the plane.
        let tx = v[0] + v[2] * self.pz;
        let tz = v[1] - v[2] * self.px;
        Vector3::new(
            self.r00 * tx + self.r20 * tz,
            self.r02 * tx + self.r22 * tz,
            v[2],
        )
    }

    /// Child wrench → parent wrench (in-plane rows of `Pose::force_to_parent`).
    #[inline]
    fn force_to_parent(&self, f: &Vector3<f64>) -> Vector3<f64> {
        let fx = self.r00 * f[0] + self.r02 * f[1];
        let fz = self.r20 * f[0] + self.r22 * f[1];
        // n + (p × f)_y, (p × f)_y = p_z f_x − p_x f_z.
        Vector3::new(fx, fz, f[2] + self.pz * fx - self.px * fz)
    }

    /// `Xᵀ A X` for a symmetric in-plane inertia `A` in child coordinates: the same
    /// inertia in parent coordinates at the parent origin (X = [`Self::motion_matrix`]).
    /// With X = [[R, e], [0, 1]] and A = [[P, q], [qᵀ, s]]: Rᵀ P R, Rᵀ (P e + q) and
    /// eᵀ P e + 2 qᵀ e + s, about half the products of two 3x3 multiplications.
    #[inline]
    fn inertia_to_parent(&self, a: &Matrix3<f64>) -> Matrix3<f64> {
        // R = [[r00, r20], [r02, r22]] (the 2x2 block of X), e = (e1, e2).
        let (r11, r12, r21, r22) = (self.r00, self.r20, self.r02, self.r22);
        let e1 = self.r00 * self.pz - self.r20 * self.px;
        let e2 = self.r02 * self.pz - self.r22 * self.px;
        let (p11, p12, p22) = (a[(0, 0)], a[(0, 1)], a[(1, 1)]);
        let (q1, q2, s) = (a[(0, 2)], a[(1, 2)], a[(2, 2)]);
        // P R.
        let (m11, m12) = (p11 * r11 + p12 * r21, p11 * r12 + p12 * r22);
        let (m21, m22) = (p12 * r11 + p22 * r21, p12 * r12 + p22 * r22);
        // Rᵀ P R (symmetric).
        let b11 = r11 * m11 + r21 * m21;
        let b12 = r11 * m12 + r21 * m22;
        let b22 = r12 * m12 + r22 * m22;
        // t = P e + q; Rᵀ t; eᵀ P e + 2 qᵀ e + s = eᵀ t + qᵀ e + s.
        let t1 = p11 * e1 + p12 * e2 + q1;
        let t2 = p12 * e1 + p22 * e2 + q2;
        let c1 = r11 * t1 + r21 * t2;
        let c2 = r12 * t1 + r22 * t2;
        let c3 = e1 * t1 + e2 * t2 + q1 * e1 + q2 * e2 + s;
        Matrix3::new(b11, b12, c1, b12, b22, c2, c1, c2, c3)
    }

    /// The 3x3 motion transform X (parent → child), `motion_to_child(v) = X v` (the
    /// reference for [`Self::inertia_to_parent`] in the tests).
    #[cfg(test)]
    fn motion_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.r00,
            self.r20,
            self.r00 * self.pz - self.r20 * self.px,
            self.r02,
            self.r22,
            self.r02 * self.pz - self.r22 * self.px,
            0.0,
            0.0,
            1.0,
        )
    }
}

/// Fill `data.planar.local` and `.world` from the spatial poses in `data` (after
/// [`crate::dynamics::kinematics::update`]). Requires [`applies`].
pub fn sync_from_spatial(data: &mut Data) {
    let p = &mut data.planar.bodies;
    for ((b, l), w) in p.iter_mut().zip(data.local.iter()).zip(data.world.iter()) {
        b.local = Pose2::of(l);
        b.world = Pose2::of(w);
    }
}

/// In-plane forward kinematics: fill the poses in `data.planar` for a vehicle at `pos`
/// (earth frame, m) with attitude `rot` (body → earth, a rotation about y) and joint
/// angles `q` (rad, n). The spatial poses `data.local`/`data.world` are not touched.
/// Requires [`model_is_planar`].
pub fn update(model: &Model, data: &mut Data, pos: &Vector3<f64>, rot: &Matrix3<f64>, q: &[f64]) {
    update_with::<true>(model, data, pos, rot, |k| {
        crate::trig::sin_cos(model.joints[k].axis.y * q[k])
    });
}

/// [`update`] with the joint rotations given as (sin, cos) of each joint's angle about +y
/// (a_y q_k, a_y = ±1 the axis) by `trig(k)`; the poses relative to the parents only if
/// `LOCAL` (the world poses always).
#[inline]
pub(crate) fn update_with<const LOCAL: bool>(
    model: &Model,
    data: &mut Data,
    pos: &Vector3<f64>,
    rot: &Matrix3<f64>,
    mut trig: impl FnMut(usize) -> (f64, f64),
) {
    debug_assert!(model_is_planar(model) && about_y(rot));
    let p = &mut data.planar.bodies[..model.bodies.len()];
    p[0].world = Pose2::from_parts(rot, pos);
    for (k, j) in model.joints.iter().enumerate() {
        // Rotation by q about ±y: in (x, z) coordinates [[c, s], [−s, c]] for +y.
        let (s, c) = trig(k);
        let joint = Pose2 {
            r00: c,
            r02: s,
            r20: -s,
            r22: c,
            px: 0.0,
            pz: 0.0,
        };
        let local = match j.origin_offset_xz {
            // A joint origin without rotation (the usual case): the composition with its
            // products by 1 and 0 written out (the same values, up to the sign of a zero).
            Some((px, pz)) => Pose2 { px, pz, ..joint },
            None => Pose2::of(&j.origin).compose(&joint),
        };
        let world = p[k].world.compose(&local);
        if LOCAL {
            p[k + 1].local = local;
        }
        p[k + 1].world = world;
    }
}

/// In-plane motion cross product `v × m`.
#[inline]
fn cross_motion(v: &Vector3<f64>, m: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v[2] * m[1] - v[1] * m[2], -v[2] * m[0] + v[0] * m[2], 0.0)
}

/// In-plane force cross product `v ×* f`.
#[inline]
fn cross_force(v: &Vector3<f64>, f: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v[2] * f[1], -v[2] * f[0], v[1] * f[0] - v[0] * f[1])
}

/// Strip-theory drag wrench (in-plane, link frame at the link origin) of a link cylinder
/// along a direction in the plane, moving with in-plane twist `v` relative to the water:
/// the in-plane case of [`crate::model::hydro::cylinder_drag`]. The normal speed is linear along
/// the link, so 3-point Gauss–Legendre on each side of its zero integrates |v_n| v_n (and
/// its moment) exactly.
fn cylinder_drag(cyl: &Cylinder, v: &Vector3<f64>, rho: f64) -> Vector3<f64> {
    let (dx, dz) = (cyl.dir.x, cyl.dir.z);
    // Unit normal in the plane: e_y × d = (d_z, −d_x). Normal speed a + ω s along the link.
    let (nx, nz) = (dz, -dx);
    let vt = v[0] * dx + v[1] * dz;
    let a = v[0] * nx + v[1] * nz;
    let b = v[2];
    let k_n = 0.5 * rho * cyl.drag_coefficient * cyl.diameter;
    let big_l = cyl.length;
    let (mut fn_, mut m) = (0.0, 0.0);
    let mut segment = |s0: f64, s1: f64| {
        let half = 0.5 * (s1 - s0);
        let mid = 0.5 * (s1 + s0);
        for (xi, wi) in GL_X.iter().zip(GL_W.iter()) {
            let s = mid + half * xi;
            let un = a + b * s;
            let f = -k_n * un.abs() * un * wi * half;
            fn_ += f;
            m += s * f;
        }
    };
    let s_star = if b != 0.0 { -a / b } else { -1.0 };
    if s_star > 0.0 && s_star < big_l {
        segment(0.0, s_star);
        segment(s_star, big_l);
    } else {
        segment(0.0, big_l);
    }
    let k_t = 0.5 * rho * cyl.skin_friction_coefficient * std::f64::consts::PI * cyl.diameter;
    let ft = -k_t * vt.abs() * vt * big_l;
    Vector3::new(fn_ * nx + ft * dx, fn_ * nz + ft * dz, m)
}

/// In-plane inverse dynamics by RNEA: `out` (ndof) = M ζ̇ + (the forces in `terms`) for
/// reduced `zeta` and `zeta_dot` (ndof each, ζ = [u, w, q, q̇]), on the in-plane poses
/// in `data.planar` (after [`update`] or [`sync_from_spatial`]).
pub fn rnea(
    model: &Model,
    data: &mut Data,
    zeta: &[f64],
    zeta_dot: &[f64],
    terms: Terms,
    out: &mut [f64],
) {
    rnea_impl(model, data, zeta, Some(zeta_dot), terms, out);
}

/// In-plane bias forces h = C ζ + D ζ + G (ndof) into `data.bias`, on the in-plane poses
/// in `data.planar`.
pub fn bias(model: &Model, data: &mut Data, zeta: &[f64]) {
    let mut h = std::mem::take(&mut data.bias);
    rnea_impl(model, data, zeta, None, Terms::ALL, h.as_mut_slice());
    data.bias = h;
}

/// The velocity-dependent and restoring wrench on body `i` (its frame, at its origin)
/// with in-plane inertia block `inertia`, moving with in-plane twist `v`, with the forces
/// in `terms`: the non-inertial part of
/// the RNEA body force, `f_i = I_i a_i + body_bias(..)`.
#[inline]
fn body_bias(
    model: &Model,
    world: &Pose2,
    i: usize,
    inertia: &Matrix3<f64>,
    v: &Vector3<f64>,
    terms: Terms,
) -> Vector3<f64> {
    let env = &model.env;
    let body = &model.bodies[i];
    let mut f = Vector3::zeros();
    if terms.motion {
        let vr = if env.current.x == 0.0 && env.current.z == 0.0 {
            f += cross_force(v, &(inertia * v));
            *v
        } else {
            let (cx, cz) = world.earth_to_body(env.current.x, env.current.z);
            let vr = v - Vector3::new(cx, cz, 0.0);
            let added = block(&body.added_mass);
            f += cross_force(v, &(block(&body.inertia_rb) * v));
            f += cross_force(&vr, &(added * vr));
            // Fluid acceleration in the body frame: ω × v_c = ω (c_z, −c_x).
            f += added * Vector3::new(v[2] * cz, -v[2] * cx, 0.0);
            vr
        };
        if i == 0 {
            for (k, &full) in PLANE.iter().enumerate() {
                let d = model.linear_damping[full] + model.quadratic_damping[full] * vr[k].abs();
                f[k] += d * vr[k];
            }
        } else {
            f -= cylinder_drag(&model.cylinders[i - 1], &vr, env.rho);
        }
    }
    if terms.restoring {
        let (gx, gz) = world.earth_to_body(0.0, env.g);
        let wg = body.mass;
        let wb = -env.rho * body.volume;
        // Moments about the origin: (c × f)_y = c_z f_x − c_x f_z at the CG and the CB.
        let n = (body.com.z * gx - body.com.x * gz) * wg + (body.cob.z * gx - body.cob.x * gz) * wb;
        f -= Vector3::new(gx * (wg + wb), gz * (wg + wb), n);
    }
    f
}

/// [`rnea`] with `zeta_dot = None` meaning ζ̇ = 0.
fn rnea_impl(
    model: &Model,
    data: &mut Data,
    zeta: &[f64],
    zeta_dot: Option<&[f64]>,
    terms: Terms,
    out: &mut [f64],
) {
    let qdd = |k: usize| zeta_dot.map_or(0.0, |a| a[k]);
    let nb = model.bodies.len();
    let p = &mut data.planar.bodies[..nb];
    p[0].vel = Vector3::new(zeta[0], zeta[1], zeta[2]);
    p[0].acc = Vector3::new(qdd(0), qdd(1), qdd(2));
    for i in 1..nb {
        let (done, rest) = p.split_at_mut(i);
        let (parent, b) = (&done[i - 1], &mut rest[0]);
        let axis = model.joints[i - 1].axis.y;
        let sqd = Vector3::new(0.0, 0.0, axis * zeta[2 + i]);
        b.vel = b.local.motion_to_child(&parent.vel) + sqd;
        b.acc = b.local.motion_to_child(&parent.acc)
            + Vector3::new(0.0, 0.0, axis * qdd(2 + i))
            + cross_motion(&b.vel, &sqd);
    }
    for (i, (b, body)) in p.iter_mut().zip(model.bodies.iter()).enumerate() {
        let inertia = block(&body.inertia);
        b.force = inertia * b.acc + body_bias(model, &b.world, i, &inertia, &b.vel, terms);
    }
    for i in (1..nb).rev() {
        let (done, rest) = p.split_at_mut(i);
        let (parent, b) = (&mut done[i - 1], &rest[0]);
        let joint = &model.joints[i - 1];
        out[2 + i] = joint.axis.y * b.force[2];
        if terms.motion {
            out[2 + i] += joint.damping * zeta[2 + i];
        }
        parent.force += b.local.force_to_parent(&b.force);
    }
    out[..3].copy_from_slice(p[0].force.as_slice());
}

/// The in-plane two-velocity drag D(v) w of a link cylinder (the in-plane case of
/// [`crate::model::hydro::cylinder_drag_two_velocity`]): per unit length −½ρC_dD |v_n| w_n and
/// axial −½ρC_f πD |v_t| w_t L, quadrature split where v's normal speed changes sign.
fn cylinder_drag_two_velocity(
    cyl: &Cylinder,
    v: &Vector3<f64>,
    w: &Vector3<f64>,
    rho: f64,
) -> Vector3<f64> {
    let (dx, dz) = (cyl.dir.x, cyl.dir.z);
    let (nx, nz) = (dz, -dx);
    let vt = v[0] * dx + v[1] * dz;
    let wt = w[0] * dx + w[1] * dz;
    let (a, b) = (v[0] * nx + v[1] * nz, v[2]);
    let (c, e) = (w[0] * nx + w[1] * nz, w[2]);
    let k_n = 0.5 * rho * cyl.drag_coefficient * cyl.diameter;
    let big_l = cyl.length;
    let (mut fn_, mut m) = (0.0, 0.0);
    let mut segment = |s0: f64, s1: f64| {
        let half = 0.5 * (s1 - s0);
        let mid = 0.5 * (s1 + s0);
        for (xi, wi) in GL_X.iter().zip(GL_W.iter()) {
            let s = mid + half * xi;
            let f = -k_n * (a + b * s).abs() * (c + e * s) * wi * half;
            fn_ += f;
            m += s * f;
        }
    };
    let s_star = if b != 0.0 { -a / b } else { -1.0 };
    if s_star > 0.0 && s_star < big_l {
        segment(0.0, s_star);
        segment(s_star, big_l);
    } else {
        segment(0.0, big_l);
    }
    let k_t = 0.5 * rho * cyl.skin_friction_coefficient * std::f64::consts::PI * cyl.diameter;
    let ft = -k_t * vt.abs() * wt * big_l;
    Vector3::new(fn_ * nx + ft * dx, fn_ * nz + ft * dz, m)
}

/// The skew body Coriolis term K(I, v) w = v ×* (I w) + I (v × w), in the plane.
#[inline]
fn body_coriolis(i: &Matrix3<f64>, v: &Vector3<f64>, w: &Vector3<f64>) -> Vector3<f64> {
    cross_force(v, &(i * w)) + i * cross_motion(v, w)
}

/// Generalised forces (reduced, written to `out`) of body wrenches `f` by the backward
/// pass of the RNEA (consumes `f`).
fn project_planar(model: &Model, data: &Data, f: &mut [Vector3<f64>], out: &mut [f64]) {
    let p = &data.planar.bodies;
    for i in (1..f.len()).rev() {
        out[2 + i] = model.joints[i - 1].axis.y * f[i][2];
        let fp = p[i].local.force_to_parent(&f[i]);
        f[i - 1] += fp;
    }
    out[..3].copy_from_slice(f[0].as_slice());
}

/// Outputs of [`rnea_two_velocity`] (ndof each).
pub(crate) struct TwoVelocityOut<'a> {
    /// M ζ̇_r + C(q, ζ) ζ_r + D(ζ) ζ_r + G (joint friction included).
    pub tau: &'a mut [f64],
    /// A unit point mass at the tool origin: M₁ ζ̇_r, C₁(ζ) ζ_r and G₁.
    pub unit_mass: &'a mut [f64],
    pub unit_coriolis: &'a mut [f64],
    pub unit_gravity: &'a mut [f64],
}

/// The in-plane two-velocity inverse dynamics of the sliding-mode controller: the planar
/// case of [`crate::dynamics::two_velocity::rnea_two_velocity`] with every term, for actual ζ, reference ζ_r
/// and ζ̇_r (ndof each), on the in-plane poses in `data.planar` (after [`update`]).
pub(crate) fn rnea_two_velocity(
    model: &Model,
    data: &mut Data,
    zeta: &[f64],
    zeta_r: &[f64],
    zeta_r_dot: &[f64],
    out: TwoVelocityOut<'_>,
) {
    let env = &model.env;
    let nb = model.bodies.len();
    let p = &mut data.planar.bodies[..nb];
    p[0].vel = Vector3::new(zeta[0], zeta[1], zeta[2]);
    p[0].w = Vector3::new(zeta_r[0], zeta_r[1], zeta_r[2]);
    p[0].acc = Vector3::new(zeta_r_dot[0], zeta_r_dot[1], zeta_r_dot[2]);
    p[0].avel = Vector3::zeros();
    for i in 1..nb {
        let (done, rest) = p.split_at_mut(i);
        let (parent, b) = (&done[i - 1], &mut rest[0]);
        let axis = model.joints[i - 1].axis.y;
        let (qd, qrd, qrdd) = (zeta[2 + i], zeta_r[2 + i], zeta_r_dot[2 + i]);
        let s = Vector3::new(0.0, 0.0, axis);
        b.vel = b.local.motion_to_child(&parent.vel) + s * qd;
        b.w = b.local.motion_to_child(&parent.w) + s * qrd;
        b.acc = b.local.motion_to_child(&parent.acc) + s * qrdd;
        b.avel = b.local.motion_to_child(&parent.avel) + cross_motion(&(b.w - s * qrd), &(s * qd));
    }
    let still_water = env.current.x == 0.0 && env.current.z == 0.0;
    for (i, (b, body)) in p.iter_mut().zip(model.bodies.iter()).enumerate() {
        let (v, w) = (b.vel, b.w);
        let inertia = block(&body.inertia);
        let inertial = inertia * (b.acc + b.avel);
        let (mut f, vr, wr) = if still_water {
            // K is linear in the inertia, and the relative twists are the twists: one K of
            // the whole inertia (rigid body and added mass), as `body_bias` does.
            (inertial + body_coriolis(&inertia, &v, &w), v, w)
        } else {
            let (cx, cz) = b.world.earth_to_body(env.current.x, env.current.z);
            let vc = Vector3::new(cx, cz, 0.0);
            let (vr, wr) = (v - vc, w - vc);
            let added = block(&body.added_mass);
            let f = inertial
                + body_coriolis(&block(&body.inertia_rb), &v, &w)
                + body_coriolis(&added, &vr, &wr)
                + added * Vector3::new(v[2] * cz, -v[2] * cx, 0.0);
            (f, vr, wr)
        };
        if i == 0 {
            for (k, &full) in PLANE.iter().enumerate() {
                let d = model.linear_damping[full] + model.quadratic_damping[full] * vr[k].abs();
                f[k] += d * wr[k];
            }
        } else {
            f -= cylinder_drag_two_velocity(&model.cylinders[i - 1], &vr, &wr, env.rho);
        }
        let (gx, gz) = b.world.earth_to_body(0.0, env.g);
        let (wg, wb) = (body.mass, -env.rho * body.volume);
        let n = (body.com.z * gx - body.com.x * gz) * wg + (body.cob.z * gx - body.cob.x * gz) * wb;
        f -= Vector3::new(gx * (wg + wb), gz * (wg + wb), n);
        b.force = f;
    }
    let mut f: [Vector3<f64>; MAX_BODIES] = [Vector3::zeros(); MAX_BODIES];
    let f = &mut f[..nb];
    for (fi, b) in f.iter_mut().zip(p.iter()) {
        *fi = b.force;
    }
    project_planar(model, data, f, out.tau);
    let nf = 3;
    for (k, j) in model.joints.iter().enumerate() {
        out.tau[nf + k] += j.damping * zeta_r[nf + k];
    }
    // A unit point mass at the tool origin of the last body.
    let last = nb - 1;
    let b = &data.planar.bodies[last];
    let c = model.tip.pos;
    let ip = block(&crate::spatial::rigid_inertia(1.0, &c, &Matrix3::zeros()));
    let (gx, gz) = b.world.earth_to_body(0.0, env.g);
    let wrenches = [
        ip * b.acc,
        ip * b.avel + body_coriolis(&ip, &b.vel, &b.w),
        -Vector3::new(gx, gz, c.z * gx - c.x * gz),
    ];
    project_from_last(
        model,
        data,
        wrenches,
        [out.unit_mass, out.unit_coriolis, out.unit_gravity],
    );
}

/// [`project_planar`] of wrenches `w` that act on the last body alone, all `K` in one pass
/// down the chain (the same values; a zero may differ in sign, as the sum onto zero wrenches
/// is not formed).
fn project_from_last<const K: usize>(
    model: &Model,
    data: &Data,
    mut w: [Vector3<f64>; K],
    mut out: [&mut [f64]; K],
) {
    let p = &data.planar.bodies;
    for i in (1..model.bodies.len()).rev() {
        let axis = model.joints[i - 1].axis.y;
        for (wk, ok) in w.iter_mut().zip(out.iter_mut()) {
            ok[2 + i] = axis * wk[2];
            *wk = p[i].local.force_to_parent(wk);
        }
    }
    for (wk, ok) in w.iter().zip(out) {
        ok[..3].copy_from_slice(wk.as_slice());
    }
}

/// The most bodies (vehicle and links) the in-plane two-velocity RNEA takes.
pub const MAX_BODIES: usize = 16;

/// In-plane forward dynamics by the articulated-body algorithm (Featherstone), floating
/// base: ζ̇ (ndof, into `out`) for reduced `zeta` and `tau` (ndof), on the in-plane poses
/// in `data.planar` (after [`update`] or [`sync_from_spatial`]). O(n), no mass matrix.
pub fn forward(
    model: &Model,
    data: &mut Data,
    zeta: &[f64],
    tau: &[f64],
    out: &mut [f64],
) -> Result<(), DynamicsError> {
    let nb = model.bodies.len();
    let p = &mut data.planar.bodies[..nb];
    // Pass 1: velocities, velocity-product accelerations, bias wrenches.
    p[0].vel = Vector3::new(zeta[0], zeta[1], zeta[2]);
    p[0].c = Vector3::zeros();
    for i in 1..nb {
        let (done, rest) = p.split_at_mut(i);
        let (parent, b) = (&done[i - 1], &mut rest[0]);
        let sqd = Vector3::new(0.0, 0.0, model.joints[i - 1].axis.y * zeta[2 + i]);
        b.vel = b.local.motion_to_child(&parent.vel) + sqd;
        b.c = cross_motion(&b.vel, &sqd);
    }
    for (i, (b, body)) in p.iter_mut().zip(model.bodies.iter()).enumerate() {
        b.inertia = block(&body.inertia);
        b.force = body_bias(model, &b.world, i, &b.inertia, &b.vel, Terms::ALL);
    }
    // Pass 2: articulated inertias and bias wrenches, leaves to root.
    for i in (1..nb).rev() {
        let (done, rest) = p.split_at_mut(i);
        let (parent, b) = (&mut done[i - 1], &mut rest[0]);
        let joint = &model.joints[i - 1];
        let axis = joint.axis.y;
        let ia = b.inertia;
        let u_vec = ia.column(2) * axis;
        let d = ia[(2, 2)];
        if d.is_nan() || d <= 0.0 {
            return Err(DynamicsError::NotPositiveDefinite);
        }
        let u = tau[2 + i] - joint.damping * zeta[2 + i] - axis * b.force[2];
        let ia_a = ia - u_vec * (u_vec.transpose() / d);
        let pa = b.force + ia_a * b.c + u_vec * (u / d);
        parent.inertia += b.local.inertia_to_parent(&ia_a);
        parent.force += b.local.force_to_parent(&pa);
        b.u_vec = u_vec;
        b.d = d;
        b.u = u;
    }
    // Pass 3: the base, then accelerations root to leaves.
    let rhs = Vector3::new(tau[0], tau[1], tau[2]) - p[0].force;
    let a0 = solve_spd3(&p[0].inertia, &rhs).ok_or(DynamicsError::NotPositiveDefinite)?;
    p[0].acc = a0;
    out[..3].copy_from_slice(a0.as_slice());
    for i in 1..nb {
        let (done, rest) = p.split_at_mut(i);
        let (parent, b) = (&done[i - 1], &mut rest[0]);
        let a = b.local.motion_to_child(&parent.acc) + b.c;
        let qdd = (b.u - b.u_vec.dot(&a)) / b.d;
        b.acc = a + Vector3::new(0.0, 0.0, model.joints[i - 1].axis.y * qdd);
        out[2 + i] = qdd;
    }
    if out.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(DynamicsError::NonFinite)
    }
}

/// In-plane composite-rigid-body algorithm: the reduced mass matrix (ndof x ndof) into
/// `data.mass` (`data.mass_full` is not touched), on the in-plane poses in `data.planar`.
pub fn crba(model: &Model, data: &mut Data) {
    let nb = model.bodies.len();
    let p = &mut data.planar.bodies[..nb];
    for (b, body) in p.iter_mut().zip(model.bodies.iter()) {
        b.inertia = block(&body.inertia);
    }
    for i in (1..nb).rev() {
        let (done, rest) = p.split_at_mut(i);
        let ic = rest[0].local.inertia_to_parent(&rest[0].inertia);
        done[i - 1].inertia += ic;
    }
    let m = &mut data.mass;
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&p[0].inertia);
    for i in 1..nb {
        let col = 2 + i;
        let axis = model.joints[i - 1].axis.y;
        let mut f = p[i].inertia.column(2) * axis;
        m[(col, col)] = axis * f[2];
        let mut j = i;
        while j > 0 {
            f = p[j].local.force_to_parent(&f);
            j -= 1;
            if j > 0 {
                let v = model.joints[j - 1].axis.y * f[2];
                m[(2 + j, col)] = v;
                m[(col, 2 + j)] = v;
            } else {
                for r in 0..3 {
                    m[(r, col)] = f[r];
                    m[(col, r)] = f[r];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial;
    use nalgebra::Vector6;

    fn embed(x: &Vector3<f64>) -> Vector6<f64> {
        let mut v = Vector6::zeros();
        for (k, &i) in PLANE.iter().enumerate() {
            v[i] = x[k];
        }
        v
    }

    fn project(x: &Vector6<f64>) -> Vector3<f64> {
        Vector3::new(x[0], x[2], x[4])
    }

    #[test]
    fn planar_operations_are_the_in_plane_rows_of_the_spatial_ones() {
        let pose = Pose::from_xyz_rpy([0.3, -0.2, 0.5], [0.0, -0.7, 0.0]);
        let p2 = Pose2::of(&pose);
        let v = Vector3::new(0.4, -1.1, 0.8);
        let m = Vector3::new(-0.3, 0.6, 1.7);
        let f = Vector3::new(2.0, -3.0, 0.5);
        let close = |a: Vector3<f64>, b: Vector3<f64>| (a - b).norm() < 1e-14;
        assert!(close(
            p2.motion_to_child(&v),
            project(&pose.motion_to_child(&embed(&v)))
        ));
        assert!(close(
            p2.force_to_parent(&f),
            project(&pose.force_to_parent(&embed(&f)))
        ));
        assert!(close(
            cross_motion(&v, &m),
            project(&spatial::cross_motion(&embed(&v), &embed(&m)))
        ));
        assert!(close(
            cross_force(&v, &f),
            project(&spatial::cross_force(&embed(&v), &embed(&f)))
        ));
        assert!((p2.motion_matrix() * v - p2.motion_to_child(&v)).norm() < 1e-14);
        let mut a = Matrix3::new(2.0, 0.3, -0.4, 0.3, 1.5, 0.2, -0.4, 0.2, 0.9);
        a[(1, 0)] = a[(0, 1)];
        let x = p2.motion_matrix();
        let want = x.transpose() * a * x;
        assert!((p2.inertia_to_parent(&a) - want).norm() < 1e-14 * want.norm());
        let spatial = pose.inertia_to_parent(&{
            let mut m = Matrix6::identity();
            for i in 0..3 {
                for j in 0..3 {
                    m[(PLANE[i], PLANE[j])] = a[(i, j)];
                }
            }
            m
        });
        assert!((block(&spatial) - want).norm() < 1e-14 * want.norm());
        let b = Vector3::new(0.7, -1.2, 0.4);
        let x = solve_spd3(&a, &b).unwrap();
        assert!((a * x - b).norm() < 1e-14);
        assert!(solve_spd3(
            &Matrix3::new(1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0),
            &b
        )
        .is_none());
        // A spatial wrench with out-of-plane parts maps to the same in-plane rows.
        let mut fo = embed(&f);
        fo[1] = 4.0;
        fo[3] = -2.0;
        fo[5] = 1.5;
        assert!(close(
            p2.force_to_parent(&f),
            project(&pose.force_to_parent(&fo))
        ));
    }

    #[test]
    fn planar_drag_equals_spatial_drag_for_in_plane_motion() {
        let cyl = Cylinder {
            dir: Vector3::new(0.6, 0.0, 0.8),
            length: 0.5,
            diameter: 0.12,
            drag_coefficient: 1.1,
            skin_friction_coefficient: 0.02,
        };
        for v in [
            Vector3::new(0.3, -0.2, 0.0),
            Vector3::new(0.3, -0.2, 1.4),
            Vector3::new(-0.1, 0.05, -2.0),
            Vector3::new(0.0, 0.0, 0.7),
        ] {
            let got = cylinder_drag(&cyl, &v, 1025.0);
            let want = project(&crate::model::hydro::cylinder_drag(
                &cyl,
                &embed(&v),
                1025.0,
            ));
            assert!(
                (got - want).norm() <= 1e-12 * want.norm(),
                "{got} vs {want}"
            );
        }
    }
}
