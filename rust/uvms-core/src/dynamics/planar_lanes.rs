//! The in-plane kinematics and forward dynamics of [`super::planar`] for [`LANES`]
//! environments at once, one per lane (issue 13; the batch's torque-mode steps run it
//! through [`crate::lanes::stepper`]).
//!
//! Each lane's result is [`planar::update`] followed by [`planar::forward`] on that lane's
//! model and state, bit for bit: the same operations in the same order (nalgebra's order
//! for its matrix-vector products and dot products), with the two branches that depend on
//! the state (the drag quadrature's split at the normal speed's zero, and the failure
//! checks) computed for every lane and selected per lane. Tested in `tests/lanes.rs`.
//!
//! The lanes share one structure: [`LaneModel::pack`] takes eight planar models that
//! differ only in numbers (payload, damping, added mass, drag coefficients: what
//! [`Model::apply_variation`] changes) and returns `None` otherwise, or when a current
//! flows (the still-water branch of the body forces only, for now).

use super::planar::{self, block, Pose2, GL_W, GL_X, PLANE};
use crate::lanes::{F64s, Mask, LANES};
use crate::model::Model;

/// In-plane 3-vector [x, z, θ] per lane.
pub type V3 = [F64s; 3];
/// In-plane 3 x 3 matrix per lane, `m[row][column]`.
pub(crate) type M3 = [[F64s; 3]; 3];

const ZERO: F64s = F64s([0.0; LANES]);

/// [`Pose2`] per lane.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct LPose {
    pub r00: F64s,
    pub r02: F64s,
    pub r20: F64s,
    pub r22: F64s,
    pub px: F64s,
    pub pz: F64s,
}

impl LPose {
    #[inline(always)]
    pub(crate) fn splat(p: &Pose2) -> Self {
        Self {
            r00: F64s::splat(p.r00),
            r02: F64s::splat(p.r02),
            r20: F64s::splat(p.r20),
            r22: F64s::splat(p.r22),
            px: F64s::splat(p.px),
            pz: F64s::splat(p.pz),
        }
    }

    /// A joint's pose in its parent at rotation (sin, cos) = (`s`, `c`) about ±y: its
    /// origin `origin`, or the offset `offset` of an origin without rotation (the
    /// composition with its products by 1 and 0 written out), as `planar::update_with`.
    #[inline(always)]
    pub(crate) fn joint(offset: Option<(f64, f64)>, origin: &Pose2, s: F64s, c: F64s) -> LPose {
        let joint = LPose {
            r00: c,
            r02: s,
            r20: -s,
            r22: c,
            px: ZERO,
            pz: ZERO,
        };
        match offset {
            Some((px, pz)) => LPose {
                px: F64s::splat(px),
                pz: F64s::splat(pz),
                ..joint
            },
            None => LPose::splat(origin).compose(&joint),
        }
    }

    /// [`Pose2::compose`].
    #[inline(always)]
    pub(crate) fn compose(&self, c: &LPose) -> LPose {
        LPose {
            r00: self.r00 * c.r00 + self.r02 * c.r20,
            r02: self.r00 * c.r02 + self.r02 * c.r22,
            r20: self.r20 * c.r00 + self.r22 * c.r20,
            r22: self.r20 * c.r02 + self.r22 * c.r22,
            px: self.r00 * c.px + self.r02 * c.pz + self.px,
            pz: self.r20 * c.px + self.r22 * c.pz + self.pz,
        }
    }

    /// `Pose2::earth_to_body`.
    #[inline(always)]
    pub(crate) fn earth_to_body(&self, ex: F64s, ez: F64s) -> (F64s, F64s) {
        (self.r00 * ex + self.r20 * ez, self.r02 * ex + self.r22 * ez)
    }

    /// `Pose2::motion_to_child`.
    #[inline(always)]
    pub(crate) fn motion_to_child(&self, v: &V3) -> V3 {
        let tx = v[0] + v[2] * self.pz;
        let tz = v[1] - v[2] * self.px;
        [
            self.r00 * tx + self.r20 * tz,
            self.r02 * tx + self.r22 * tz,
            v[2],
        ]
    }

    /// `Pose2::force_to_parent`.
    #[inline(always)]
    pub(crate) fn force_to_parent(&self, f: &V3) -> V3 {
        let fx = self.r00 * f[0] + self.r02 * f[1];
        let fz = self.r20 * f[0] + self.r22 * f[1];
        [fx, fz, f[2] + self.pz * fx - self.px * fz]
    }

    /// `Pose2::inertia_to_parent`.
    #[inline(always)]
    pub(crate) fn inertia_to_parent(&self, a: &M3) -> M3 {
        let (r11, r12, r21, r22) = (self.r00, self.r20, self.r02, self.r22);
        let e1 = self.r00 * self.pz - self.r20 * self.px;
        let e2 = self.r02 * self.pz - self.r22 * self.px;
        let (p11, p12, p22) = (a[0][0], a[0][1], a[1][1]);
        let (q1, q2, s) = (a[0][2], a[1][2], a[2][2]);
        let (m11, m12) = (p11 * r11 + p12 * r21, p11 * r12 + p12 * r22);
        let (m21, m22) = (p12 * r11 + p22 * r21, p12 * r12 + p22 * r22);
        let b11 = r11 * m11 + r21 * m21;
        let b12 = r11 * m12 + r21 * m22;
        let b22 = r12 * m12 + r22 * m22;
        let t1 = p11 * e1 + p12 * e2 + q1;
        let t2 = p12 * e1 + p22 * e2 + q2;
        let c1 = r11 * t1 + r21 * t2;
        let c2 = r12 * t1 + r22 * t2;
        let c3 = e1 * t1 + e2 * t2 + q1 * e1 + q2 * e2 + s;
        [[b11, b12, c1], [b12, b22, c2], [c1, c2, c3]]
    }
}

/// `m v` in nalgebra's order: ((m₀ v₀ + m₁ v₁) + m₂ v₂) over the columns m_c.
#[inline(always)]
pub(crate) fn mat_vec(m: &M3, v: &V3) -> V3 {
    crate::lanes::build(|r| m[r][0] * v[0] + m[r][1] * v[1] + m[r][2] * v[2])
}

/// `a += b`, entry by entry.
#[inline(always)]
pub(crate) fn add_to(a: &mut V3, b: &V3) {
    for (x, y) in a.iter_mut().zip(b) {
        *x += *y;
    }
}

/// `a · b` in nalgebra's order for 3-vectors: (a₀ b₀ + a₁ b₁) + a₂ b₂.
#[inline(always)]
fn dot(a: &V3, b: &V3) -> F64s {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// `planar::cross_motion`.
#[inline(always)]
pub(crate) fn cross_motion(v: &V3, m: &V3) -> V3 {
    [v[2] * m[1] - v[1] * m[2], -v[2] * m[0] + v[0] * m[2], ZERO]
}

/// `planar::cross_force`.
#[inline(always)]
pub(crate) fn cross_force(v: &V3, f: &V3) -> V3 {
    [v[2] * f[1], -v[2] * f[0], v[1] * f[0] - v[0] * f[1]]
}

/// One body's numbers per lane.
#[derive(Clone, Copy, Debug, Default)]
struct LaneBodyParams {
    /// `block(&body.inertia)`.
    inertia: M3,
    mass: F64s,
    volume: F64s,
    com_x: F64s,
    com_z: F64s,
    cob_x: F64s,
    cob_z: F64s,
}

/// One joint: its structure (shared by the lanes) and damping per lane.
#[derive(Clone, Copy, Debug)]
struct LaneJoint {
    axis: f64,
    damping: F64s,
    offset: Option<(f64, f64)>,
    origin: Pose2,
}

/// One link cylinder: its geometry (shared) and drag coefficient per lane.
#[derive(Clone, Copy, Debug)]
struct LaneCylinder {
    dir_x: f64,
    dir_z: f64,
    length: f64,
    diameter: f64,
    skin_friction: f64,
    drag: F64s,
}

/// [`LANES`] planar models of one structure, their numbers packed per lane.
#[derive(Clone, Debug)]
pub struct LaneModel {
    bodies: Vec<LaneBodyParams>,
    joints: Vec<LaneJoint>,
    cylinders: Vec<LaneCylinder>,
    linear_damping: V3,
    quadratic_damping: V3,
    rho: f64,
    g: f64,
}

impl LaneModel {
    /// Pack `models` (one per lane). `None` unless every model is planar
    /// ([`planar::model_is_planar`]), in still water, and equal to the first in structure
    /// (bodies, joint axes and origins, cylinder geometry, ρ and g): the numbers that may
    /// differ per lane are the bodies' inertias, masses, volumes and centres, the joint
    /// damping, the vehicle damping and the cylinders' drag coefficients.
    pub fn pack(models: [&Model; LANES]) -> Option<Self> {
        let m0 = models[0];
        let mut lm = Self {
            bodies: vec![LaneBodyParams::default(); m0.bodies.len()],
            joints: m0
                .joints
                .iter()
                .map(|j| LaneJoint {
                    axis: j.axis.y,
                    damping: ZERO,
                    offset: j.origin_offset_xz,
                    origin: Pose2::of(&j.origin),
                })
                .collect(),
            cylinders: m0
                .cylinders
                .iter()
                .map(|c| LaneCylinder {
                    dir_x: c.dir.x,
                    dir_z: c.dir.z,
                    length: c.length,
                    diameter: c.diameter,
                    skin_friction: c.skin_friction_coefficient,
                    drag: ZERO,
                })
                .collect(),
            linear_damping: [ZERO; 3],
            quadratic_damping: [ZERO; 3],
            rho: m0.env.rho,
            g: m0.env.g,
        };
        lm.refill(models).then_some(lm)
    }

    /// Pack `models` into this group's storage (no allocation): `false` (and this group's
    /// numbers not meaningful) unless each is planar, in still water, and of this group's
    /// structure, as [`Self::pack`] asks.
    pub fn refill(&mut self, models: [&Model; LANES]) -> bool {
        for m in models {
            let joint = |(a, b): (&crate::model::Joint, &LaneJoint)| {
                a.axis.x == 0.0
                    && a.axis.z == 0.0
                    && a.axis.y == b.axis
                    && a.origin_offset_xz == b.offset
                    && Pose2::of(&a.origin) == b.origin
            };
            let cylinder = |(a, b): (&crate::model::hydro::Cylinder, &LaneCylinder)| {
                a.dir.x == b.dir_x
                    && a.dir.z == b.dir_z
                    && a.length == b.length
                    && a.diameter == b.diameter
                    && a.skin_friction_coefficient == b.skin_friction
            };
            let same = m.bodies.len() == self.bodies.len()
                && m.joints.len() == self.joints.len()
                && m.cylinders.len() == self.cylinders.len()
                && m.env.rho == self.rho
                && m.env.g == self.g
                && m.joints.iter().zip(self.joints.iter()).all(joint)
                && m.cylinders.iter().zip(self.cylinders.iter()).all(cylinder);
            let still = m.env.current.x == 0.0 && m.env.current.z == 0.0;
            if !(same && still && planar::model_is_planar(m)) {
                return false;
            }
        }
        for (i, b) in self.bodies.iter_mut().enumerate() {
            for (l, m) in models.iter().enumerate() {
                let body = &m.bodies[i];
                let inertia = block(&body.inertia);
                for (r, row) in b.inertia.iter_mut().enumerate() {
                    for (c, x) in row.iter_mut().enumerate() {
                        x.0[l] = inertia[(r, c)];
                    }
                }
                b.mass.0[l] = body.mass;
                b.volume.0[l] = body.volume;
                b.com_x.0[l] = body.com.x;
                b.com_z.0[l] = body.com.z;
                b.cob_x.0[l] = body.cob.x;
                b.cob_z.0[l] = body.cob.z;
            }
        }
        for (l, m) in models.iter().enumerate() {
            for (j, mj) in self.joints.iter_mut().zip(m.joints.iter()) {
                j.damping.0[l] = mj.damping;
            }
            for (c, mc) in self.cylinders.iter_mut().zip(m.cylinders.iter()) {
                c.drag.0[l] = mc.drag_coefficient;
            }
            for (k, &full) in PLANE.iter().enumerate() {
                self.linear_damping[k].0[l] = m.linear_damping[full];
                self.quadratic_damping[k].0[l] = m.quadratic_damping[full];
            }
        }
        true
    }

    /// Bodies (vehicle and links).
    pub fn nbodies(&self) -> usize {
        self.bodies.len()
    }
}

/// One body's scratch per lane (as `planar::BodyScratch`).
#[derive(Clone, Copy, Debug, Default)]
struct LaneBody {
    local: LPose,
    world: LPose,
    vel: V3,
    acc: V3,
    force: V3,
    inertia: M3,
    c: V3,
    u_vec: V3,
    d: F64s,
    u: F64s,
}

/// Scratch of the lane algorithms for one lane group (allocated once per model size).
#[derive(Clone, Debug)]
pub struct LaneData {
    bodies: Vec<LaneBody>,
}

impl LaneData {
    pub fn new(model: &LaneModel) -> Self {
        Self {
            bodies: vec![LaneBody::default(); model.nbodies()],
        }
    }
}

/// The vehicle pose per lane: origin (x, z; earth frame, m) and the x–z block
/// (r00, r02, r20, r22) of its body → earth rotation about y.
#[derive(Clone, Copy, Debug)]
pub struct LaneVehicle {
    pub px: F64s,
    pub pz: F64s,
    pub r00: F64s,
    pub r02: F64s,
    pub r20: F64s,
    pub r22: F64s,
}

/// [`planar::update`] per lane: the body poses for vehicle pose `vehicle` and joint angles
/// `q` (rad, one per joint).
#[inline(always)]
pub fn update(model: &LaneModel, data: &mut LaneData, vehicle: &LaneVehicle, q: &[F64s]) {
    let p = &mut data.bodies[..model.bodies.len()];
    p[0].world = LPose {
        r00: vehicle.r00,
        r02: vehicle.r02,
        r20: vehicle.r20,
        r22: vehicle.r22,
        px: vehicle.px,
        pz: vehicle.pz,
    };
    for (k, j) in model.joints.iter().enumerate() {
        let (s, c) = crate::trig::sin_cos_lanes(j.axis * q[k]);
        let local = LPose::joint(j.offset, &j.origin, s, c);
        p[k + 1].world = p[k].world.compose(&local);
        p[k + 1].local = local;
    }
}

/// [`update`] then [`forward`] for one lane group, as an operation for
/// [`crate::lanes::dispatch`] (compiled for the machine's instruction set); its output is
/// [`forward`]'s mask of failed lanes.
pub struct Evaluate<'a> {
    pub model: &'a LaneModel,
    pub data: &'a mut LaneData,
    pub vehicle: &'a LaneVehicle,
    pub q: &'a [F64s],
    pub zeta: &'a [F64s],
    pub tau: &'a [F64s],
    pub out: &'a mut [F64s],
}

impl Evaluate<'_> {
    /// The evaluation itself (inlined into the caller's instruction set).
    #[inline(always)]
    pub fn run(self) -> Mask {
        update(self.model, self.data, self.vehicle, self.q);
        forward(self.model, self.data, self.zeta, self.tau, self.out)
    }
}

impl pulp::WithSimd for Evaluate<'_> {
    type Output = Mask;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) -> Mask {
        self.run()
    }
}

/// `planar::cylinder_drag` per lane.
#[inline(always)]
fn cylinder_drag(cyl: &LaneCylinder, v: &V3, rho: f64) -> V3 {
    let (dx, dz) = (cyl.dir_x, cyl.dir_z);
    let (nx, nz) = (dz, -dx);
    let vt = v[0] * dx + v[1] * dz;
    let a = v[0] * nx + v[1] * nz;
    let b = v[2];
    let k_n = 0.5 * rho * cyl.drag * cyl.diameter;
    let big_l = cyl.length;
    let s_star = F64s::select(b.ne(ZERO), -a / b, F64s::splat(-1.0));
    let split = s_star.gt(ZERO) & s_star.lt(F64s::splat(big_l));
    let mut whole = (ZERO, ZERO);
    drag_segment(a, b, k_n, ZERO, F64s::splat(big_l), &mut whole);
    let mut parts = (ZERO, ZERO);
    if split.any() {
        drag_segment(a, b, k_n, ZERO, s_star, &mut parts);
        drag_segment(a, b, k_n, s_star, F64s::splat(big_l), &mut parts);
    }
    let fn_ = F64s::select(split, parts.0, whole.0);
    let m = F64s::select(split, parts.1, whole.1);
    let k_t = 0.5 * rho * cyl.skin_friction * std::f64::consts::PI * cyl.diameter;
    let ft = -k_t * vt.abs() * vt * big_l;
    [fn_ * nx + ft * dx, fn_ * nz + ft * dz, m]
}

/// One Gauss–Legendre segment [s0, s1] of [`cylinder_drag`]'s normal force and moment,
/// added to `fm`. A function, not a closure: a closure may stay out of line, and then runs
/// as baseline code (measured: 13 % of a laned torque step's instructions before this).
#[inline(always)]
fn drag_segment(a: F64s, b: F64s, k_n: F64s, s0: F64s, s1: F64s, fm: &mut (F64s, F64s)) {
    let half = 0.5 * (s1 - s0);
    let mid = 0.5 * (s1 + s0);
    for (xi, wi) in GL_X.iter().zip(GL_W.iter()) {
        let s = mid + half * *xi;
        let un = a + b * s;
        let f = -k_n * un.abs() * un * *wi * half;
        fm.0 += f;
        fm.1 += s * f;
    }
}

/// `planar::body_bias` with every term, in still water.
#[inline(always)]
fn body_bias(model: &LaneModel, world: &LPose, i: usize, inertia: &M3, v: &V3) -> V3 {
    let body = &model.bodies[i];
    let mut f = [ZERO; 3];
    let iv = mat_vec(inertia, v);
    add_to(&mut f, &cross_force(v, &iv));
    let vr = *v;
    if i == 0 {
        for k in 0..3 {
            let d = model.linear_damping[k] + model.quadratic_damping[k] * vr[k].abs();
            f[k] += d * vr[k];
        }
    } else {
        let drag = cylinder_drag(&model.cylinders[i - 1], &vr, model.rho);
        for (x, y) in f.iter_mut().zip(&drag) {
            *x -= *y;
        }
    }
    let (gx, gz) = world.earth_to_body(ZERO, F64s::splat(model.g));
    let wg = body.mass;
    let wb = -model.rho * body.volume;
    let n = (body.com_z * gx - body.com_x * gz) * wg + (body.cob_z * gx - body.cob_x * gz) * wb;
    f[0] -= gx * (wg + wb);
    f[1] -= gz * (wg + wb);
    f[2] -= n;
    f
}

/// [`planar::forward`] per lane: ζ̇ (ndof values, into `out`) for reduced `zeta` and `tau`
/// (ndof each), on the poses of the last [`update`]. Returns the lanes that failed (a
/// pivot that is not positive, or a result that is not finite); their `out` is not
/// meaningful, and the scalar code gives their error.
#[inline(always)]
pub fn forward(
    model: &LaneModel,
    data: &mut LaneData,
    zeta: &[F64s],
    tau: &[F64s],
    out: &mut [F64s],
) -> Mask {
    let nb = model.bodies.len();
    let p = &mut data.bodies[..nb];
    let mut failed = Mask::default();
    p[0].vel = [zeta[0], zeta[1], zeta[2]];
    p[0].c = [ZERO; 3];
    for i in 1..nb {
        let (done, rest) = p.split_at_mut(i);
        let (parent, b) = (&done[i - 1], &mut rest[0]);
        let sqd = [ZERO, ZERO, model.joints[i - 1].axis * zeta[2 + i]];
        let v = b.local.motion_to_child(&parent.vel);
        b.vel = [v[0] + sqd[0], v[1] + sqd[1], v[2] + sqd[2]];
        b.c = cross_motion(&b.vel, &sqd);
    }
    for (i, b) in p.iter_mut().enumerate() {
        b.inertia = model.bodies[i].inertia;
        b.force = body_bias(model, &b.world, i, &b.inertia, &b.vel);
    }
    for i in (1..nb).rev() {
        let (done, rest) = p.split_at_mut(i);
        let (parent, b) = (&mut done[i - 1], &mut rest[0]);
        let joint = &model.joints[i - 1];
        let axis = joint.axis;
        let ia = b.inertia;
        let u_vec = [ia[0][2] * axis, ia[1][2] * axis, ia[2][2] * axis];
        let d = ia[2][2];
        failed = failed | d.not_positive();
        let u = tau[2 + i] - joint.damping * zeta[2 + i] - axis * b.force[2];
        let ia_a: M3 =
            crate::lanes::build(|r| crate::lanes::build(|c| ia[r][c] - u_vec[r] * (u_vec[c] / d)));
        let iac = mat_vec(&ia_a, &b.c);
        let ud = u / d;
        let pa: V3 = crate::lanes::build(|k| b.force[k] + iac[k] + u_vec[k] * ud);
        let it = b.local.inertia_to_parent(&ia_a);
        for (row, add) in parent.inertia.iter_mut().zip(&it) {
            add_to(row, add);
        }
        add_to(&mut parent.force, &b.local.force_to_parent(&pa));
        b.u_vec = u_vec;
        b.d = d;
        b.u = u;
    }
    let rhs = [
        tau[0] - p[0].force[0],
        tau[1] - p[0].force[1],
        tau[2] - p[0].force[2],
    ];
    let (a0, bad) = solve_spd3(&p[0].inertia, &rhs);
    failed = failed | bad;
    p[0].acc = a0;
    out[..3].copy_from_slice(&a0);
    for i in 1..nb {
        let (done, rest) = p.split_at_mut(i);
        let (parent, b) = (&done[i - 1], &mut rest[0]);
        let m = b.local.motion_to_child(&parent.acc);
        let a = [m[0] + b.c[0], m[1] + b.c[1], m[2] + b.c[2]];
        let qdd = (b.u - dot(&b.u_vec, &a)) / b.d;
        b.acc = [
            a[0] + ZERO,
            a[1] + ZERO,
            a[2] + model.joints[i - 1].axis * qdd,
        ];
        out[2 + i] = qdd;
    }
    failed | F64s::any_not_finite(&out[..])
}

/// `planar::solve_spd3` per lane, with the lanes whose matrix is not positive definite.
#[inline(always)]
fn solve_spd3(a: &M3, b: &V3) -> (V3, Mask) {
    let d1 = a[0][0];
    let (l21, l31) = (a[1][0] / d1, a[2][0] / d1);
    let d2 = a[1][1] - l21 * l21 * d1;
    let l32 = (a[2][1] - l31 * l21 * d1) / d2;
    let d3 = a[2][2] - l31 * l31 * d1 - l32 * l32 * d2;
    let bad = d1.not_positive() | d2.not_positive() | d3.not_positive();
    let y2 = b[1] - l21 * b[0];
    let y3 = b[2] - l31 * b[0] - l32 * y2;
    let x3 = y3 / d3;
    let x2 = y2 / d2 - l32 * x3;
    let x1 = b[0] / d1 - l21 * x2 - l31 * x3;
    ([x1, x2, x3], bad)
}
